"""The intrinsic IMU calibration step: the sensors on their faces on the level platform, the fit on each node.

The master drives the node's procedure object 0x2212 (``toecan.intrinsicrun``)
the way ``calibrate`` drives the z-axis captures of 0x2100: the sensors laid
on the platform, START, then for each pose of ``faces_procedure`` the
technician's turn or tip (``Action.TURN``/``Action.TIP``), ``settle_s``,
POSE and its state polled (a
pose "not still", 0x81, is repeated up to ``pose_attempts`` times, then
offered for a redo like a capture). Then, per sensor in PRE-OPERATIONAL,
FIT (the answer is a state to poll, the fit runs on the node), the result
read back from 0x2210/0x2211/0x2212, the z-axis calibration 0x2200 marked not
valid (it was found in the frame the intrinsic calibration now changes),
0x1010 "save", NMT start. Nothing is stored for a sensor whose fit failed:
its old calibration stays.

Errors: ``IntrinsicCoverageError`` (0x82: too few poses, gravity directions
not spanning the axes), ``IntrinsicFitError`` (0x83 no convergence / out of
range, 0x86 interrupted), ``ImuFaultError`` (0x84), ``CaptureNotStillError``
(0x81 after every attempt), ``ProcedureError`` for the rest.
"""

from __future__ import annotations

import datetime
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from toecan.intrinsic import faces_procedure
from toecan.protocol import (
    STORE_SIGNATURE,
    CalResultSub,
    IntrinsicCommand,
    IntrinsicProcedureSub,
    IntrinsicState,
    IntrinsicSub,
    NmtCommand,
    SensorObject,
    StdObject,
)

from .errors import CaptureNotStillError, ImuFaultError, ProcedureError
from .events import EventKind
from .operator import Action, Instruction
from .supervision import StoredCalibration

if TYPE_CHECKING:
    from .procedure import Procedure

__all__ = ["IntrinsicPlan", "IntrinsicResult", "IntrinsicCoverageError", "IntrinsicFitError", "run_intrinsic"]

_POLL_S = 0.05
_SYM = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


class IntrinsicCoverageError(ProcedureError):
    """The node's poses cannot make an intrinsic calibration: too few, or not spanning the axes (0x2212 state 0x82)."""

    code = "intrinsic-coverage"


class IntrinsicFitError(ProcedureError):
    """The node's intrinsic fit failed (no convergence, out of range: 0x83) or was interrupted (0x86)."""

    code = "intrinsic-fit"


@dataclass(frozen=True)
class IntrinsicPlan:
    """The step's settings: ``stop_deg`` 45 (29 poses, the recommended procedure) or 90 (17, quick);
    ``samples_per_pose`` averaged per still pose (0x2212 sub4); ``pose_attempts`` POSE commands before
    "not still" is offered for a redo; ``settle_s`` the wait after the technician let go; ``fit_timeout_s``."""

    stop_deg: float = 45.0
    samples_per_pose: int = 200
    pose_attempts: int = 3
    settle_s: float = 0.5
    fit_timeout_s: float = 120.0

    @classmethod
    def quick(cls) -> IntrinsicPlan:
        """17 poses of 0.5 s at 100 Hz (tests, demos): about 1.5× the σ of the recommended plan."""
        return cls(stop_deg=90.0, samples_per_pose=50)

    def steps(self) -> list[tuple[str, Any]]:
        return faces_procedure(self.stop_deg)[0]


@dataclass(frozen=True)
class IntrinsicResult:
    """One sensor's intrinsic calibration as read back from its objects (the node fitted it).

    ``values``/``sigmas``: 0x2210/0x2211 sub1-18 (C_a row-major, b_a in g, C_g xx yy zz xy xz yz);
    ``chi2_per_dof``, ``rms_norm_g``, ``rms_direction_deg``: the fit's quality (0x2212 sub8-10).
    """

    wheel: str
    date: int
    poses: int
    closures: int
    spread: float
    values: tuple[float, ...]
    sigmas: tuple[float, ...]
    chi2_per_dof: float
    rms_norm_g: float
    rms_direction_deg: float
    stored: bool

    @property
    def accel_matrix(self) -> np.ndarray:
        return np.array(self.values[0:9]).reshape(3, 3)

    @property
    def accel_bias_g(self) -> np.ndarray:
        return np.array(self.values[9:12])

    @property
    def gyro_matrix(self) -> np.ndarray:
        return _sym(self.values[12:18])

    @property
    def accel_matrix_sigma(self) -> np.ndarray:
        return np.array(self.sigmas[0:9]).reshape(3, 3)

    @property
    def accel_bias_sigma_g(self) -> np.ndarray:
        return np.array(self.sigmas[9:12])

    @property
    def gyro_matrix_sigma(self) -> np.ndarray:
        return _sym(self.sigmas[12:18])

    def summary(self) -> str:
        """One line for the event: the largest corrections and their σ."""
        dg = np.abs(self.gyro_matrix - np.eye(3))
        da = np.abs(self.accel_matrix - np.eye(3))
        ig, ia = np.unravel_index(np.argmax(dg), dg.shape), np.unravel_index(np.argmax(da), da.shape)
        ib = int(np.argmax(np.abs(self.accel_bias_g)))
        return (f"intrinsic calibration stored from {self.poses} poses ({self.closures} closures): "
                f"gyro C_g−I up to {dg[ig] * 1e6:.0f} ± {self.gyro_matrix_sigma[ig] * 1e6:.0f} ppm, "
                f"accel C_a−I up to {da[ia] * 1e6:.0f} ± {self.accel_matrix_sigma[ia] * 1e6:.0f} ppm, "
                f"bias up to {self.accel_bias_g[ib] * 1e3:+.2f} ± {self.accel_bias_sigma_g[ib] * 1e3:.2f} mg, "
                f"χ²/dof {self.chi2_per_dof:.2f}")

    def brief(self) -> dict[str, Any]:
        """The report's row: the largest corrections with their 1σ (ppm, mg) and the fit's quality."""
        dg = np.abs(self.gyro_matrix - np.eye(3))
        da = np.abs(self.accel_matrix - np.eye(3))
        ig, ia = np.unravel_index(np.argmax(dg), dg.shape), np.unravel_index(np.argmax(da), da.shape)
        ib = int(np.argmax(np.abs(self.accel_bias_g)))
        return {"poses": self.poses, "closures": self.closures,
                "gyro_ppm": round(float(dg[ig]) * 1e6, 1), "gyro_sigma_ppm": round(float(self.gyro_matrix_sigma[ig]) * 1e6, 1),
                "accel_ppm": round(float(da[ia]) * 1e6, 1),
                "accel_sigma_ppm": round(float(self.accel_matrix_sigma[ia]) * 1e6, 1),
                "bias_mg": round(float(self.accel_bias_g[ib]) * 1e3, 3),
                "bias_sigma_mg": round(float(self.accel_bias_sigma_g[ib]) * 1e3, 3),
                "chi2_per_dof": round(self.chi2_per_dof, 3), "date": self.date}

    def to_dict(self) -> dict[str, Any]:
        return {
            "wheel": self.wheel, "date": self.date, "poses": self.poses, "closures": self.closures,
            "spread": self.spread,
            "accel_matrix": self.accel_matrix.tolist(), "accel_matrix_sigma": self.accel_matrix_sigma.tolist(),
            "accel_bias_g": self.accel_bias_g.tolist(), "accel_bias_sigma_g": self.accel_bias_sigma_g.tolist(),
            "gyro_matrix": self.gyro_matrix.tolist(), "gyro_matrix_sigma": self.gyro_matrix_sigma.tolist(),
            "chi2_per_dof": self.chi2_per_dof, "rms_norm_g": self.rms_norm_g,
            "rms_direction_deg": self.rms_direction_deg, "stored": self.stored,
        }


def _sym(v: tuple[float, ...]) -> np.ndarray:
    D = np.zeros((3, 3))
    for (i, j), x in zip(_SYM, v):
        D[i, j] = D[j, i] = x
    return D


def run_intrinsic(proc: Procedure, wheels: tuple[str, ...], plan: IntrinsicPlan) -> dict[str, IntrinsicResult]:
    """The step (``Procedure.intrinsic_calibrate`` runs it inside its error handling)."""
    t0 = proc._begin("intrinsic", wheels)
    check = proc._guard(wheels)
    links = proc.ctx.links
    proc._perform(Action.PLACE_ON_PLATFORM, wheels, 0.0, 0)
    _wait_still(proc, wheels, "the sensors at rest on the platform", plan, check)
    for w in wheels:
        links[w].write(SensorObject.INTRINSIC_PROCEDURE, IntrinsicProcedureSub.SAMPLES_PER_POSE, "H",
                       plan.samples_per_pose)
        _command(proc, w, IntrinsicCommand.START)
    try:
        steps = plan.steps()
        _pose(proc, wheels, 0, plan, check)
        for i, (kind, arg) in enumerate(steps, start=1):
            if kind == "turn":
                proc._perform(Action.TURN, wheels, float(arg), i)
            else:
                op = proc.ctx.operator()
                if op is None:
                    raise ProcedureError("no operator: the procedure cannot ask the technician for anything")
                ins = Instruction(Action.TIP, wheels, 0.0, proc.step or "", i, tuple(float(x) for x in arg))  # type: ignore[arg-type]
                proc._event(EventKind.PROMPT, ins.text, instruction=ins)
                op.perform(ins)
            _wait_still(proc, wheels, f"pose {i}: the sensors at rest", plan, check)
            _pose(proc, wheels, i, plan, check)
            proc._progress(f"pose {i} of {len(steps)} recorded ({', '.join(wheels)})")
        results = {w: _fit_and_store(proc, w, plan, check) for w in wheels}
    except BaseException:
        for w in wheels:  # the recordings are of no further use; the stored calibrations are untouched
            try:
                _command(proc, w, IntrinsicCommand.CANCEL)
            except Exception:
                pass
        raise
    proc._done("intrinsic", t0, results={w: r.to_dict() for w, r in results.items()})
    return results


def _command(proc: Procedure, wheel: str, command: IntrinsicCommand) -> None:
    proc.ctx.links[wheel].write(SensorObject.INTRINSIC_PROCEDURE, IntrinsicProcedureSub.COMMAND, "B", int(command))


def _state(proc: Procedure, wheel: str) -> int:
    return int(proc.ctx.links[wheel].read(SensorObject.INTRINSIC_PROCEDURE, IntrinsicProcedureSub.STATE, "B"))


def _wait_still(proc: Procedure, wheels: tuple[str, ...], what: str, plan: IntrinsicPlan,
                check: Callable[[], None]) -> None:
    """``settle_s`` after the technician let go, checking for aborts and IMU faults.

    Not the stationary bit: it judges each Euler angle's spread, and yaw and
    roll are undefined on a sensor standing on its front or back (pitch
    ±90°). The node's POSE judges stillness on the orientation itself, and a
    pose not still is repeated.
    """
    end = time.monotonic() + plan.settle_s
    while True:
        check()
        proc._fault_gate(wheels, what, check)
        left = end - time.monotonic()
        if left <= 0:
            return
        time.sleep(min(_POLL_S, left))


def _pose(proc: Procedure, wheels: tuple[str, ...], index: int, plan: IntrinsicPlan, check: Callable[[], None]) -> None:
    """POSE on every sensor, polled; "not still" is repeated, then offered for a redo."""
    attempts = {w: 0 for w in wheels}
    pending = list(wheels)
    while pending:
        for w in pending:
            attempts[w] += 1
            _command(proc, w, IntrinsicCommand.POSE)
        deadline = time.monotonic() + plan.samples_per_pose / 100.0 * 3 + 5.0
        states: dict[str, int] = {}
        left = list(pending)
        while left:
            check()
            for w in list(left):
                s = _state(proc, w)
                if s != IntrinsicState.CAPTURING:
                    states[w] = s
                    left.remove(w)
            if left:
                if time.monotonic() > deadline:
                    raise ProcedureError(f"intrinsic pose {index} still being captured after the time it takes",
                                         wheel=left[0], hint="check the sensor (0x2212 state stuck at 2)")
                time.sleep(_POLL_S)
        retry = []
        for w in pending:
            s = states[w]
            if s == IntrinsicState.RECORDING:
                continue
            if s == IntrinsicState.NOT_STILL:
                if attempts[w] >= plan.pose_attempts:
                    error = CaptureNotStillError(
                        f"intrinsic pose {index}: the sensor was not still during {attempts[w]} attempts "
                        "(0x2212 state 0x81)", wheel=w,
                        hint="let the sensor rest on its face, untouched, while the pose is recorded")
                    if not proc._offer_retry(error, f"pose {index} of {w}", check):
                        raise error
                    attempts[w] = 0
                else:
                    proc._event(EventKind.WARNING, f"intrinsic pose {index}: not still, repeating", wheel=w)
                retry.append(w)
            elif s == IntrinsicState.IMU_FAULT:
                raise ImuFaultError(f"IMU fault during the intrinsic recording (pose {index}): the recording "
                                    "is lost (0x2212 state 0x84)", wheel=w,
                                    hint="check the sensor, then repeat the intrinsic calibration")
            else:
                raise ProcedureError(f"intrinsic pose {index}: unexpected state 0x{s:02X} of 0x2212", wheel=w,
                                     hint="repeat the intrinsic calibration")
        if retry:
            _wait_still(proc, tuple(retry), f"pose {index}: the sensors at rest", plan, check)
        pending = retry


def _fit_and_store(proc: Procedure, wheel: str, plan: IntrinsicPlan, check: Callable[[], None]) -> IntrinsicResult:
    """FIT in PRE-OPERATIONAL, poll, read back, 0x2200 not valid, 0x1010 save, NMT start."""
    check()
    link = proc.ctx.links[wheel]
    obj = SensorObject.INTRINSIC_PROCEDURE
    link.nmt(NmtCommand.ENTER_PRE_OPERATIONAL)
    try:
        today = datetime.date.today()
        link.write(obj, IntrinsicProcedureSub.DATE, "I", today.year * 10000 + today.month * 100 + today.day)
        proc._progress(f"{wheel}: fitting the intrinsic calibration on the sensor")
        _command(proc, wheel, IntrinsicCommand.FIT)
        deadline = time.monotonic() + plan.fit_timeout_s
        while (state := _state(proc, wheel)) == IntrinsicState.FITTING:
            check()
            if time.monotonic() > deadline:
                raise IntrinsicFitError(f"the intrinsic fit still runs after {plan.fit_timeout_s:g} s", wheel=wheel,
                                        hint="repeat the intrinsic calibration")
            time.sleep(_POLL_S)
        if state == IntrinsicState.POOR_COVERAGE:
            raise IntrinsicCoverageError(
                f"the sensor's poses cannot make an intrinsic calibration (0x2212 state 0x82: "
                f"{int(link.read(obj, IntrinsicProcedureSub.POSE_COUNT, 'B'))} poses, gravity spread "
                f"{float(link.read(obj, IntrinsicProcedureSub.SPREAD, 'f')):.3f})", wheel=wheel,
                hint="lay the sensor on all its faces (the faces procedure), then repeat")
        if state in (IntrinsicState.FIT_FAILED, IntrinsicState.INTERRUPTED):
            why = "did not converge or is out of range" if state == IntrinsicState.FIT_FAILED else "was interrupted"
            raise IntrinsicFitError(f"the sensor's intrinsic fit {why} (0x2212 state 0x{state:02X}); its stored "
                                    "calibration is unchanged", wheel=wheel,
                                    hint="repeat the intrinsic calibration, the sensor resting still on each face")
        if state != IntrinsicState.DONE:
            raise ProcedureError(f"unexpected state 0x{state:02X} of 0x2212 after FIT", wheel=wheel)
        values = tuple(float(link.read(SensorObject.INTRINSIC, s, "f")) for s in range(1, 19))
        sigmas = tuple(float(link.read(SensorObject.INTRINSIC_SIGMA, s, "f")) for s in range(1, 19))
        result = IntrinsicResult(
            wheel=wheel, date=int(link.read(SensorObject.INTRINSIC, IntrinsicSub.DATE, "I")),
            poses=int(link.read(obj, IntrinsicProcedureSub.POSE_COUNT, "B")),
            closures=int(link.read(obj, IntrinsicProcedureSub.CLOSURES, "B")),
            spread=float(link.read(obj, IntrinsicProcedureSub.SPREAD, "f")),
            values=values, sigmas=sigmas,
            chi2_per_dof=float(link.read(obj, IntrinsicProcedureSub.CHI2, "f")),
            rms_norm_g=float(link.read(obj, IntrinsicProcedureSub.RMS_NORM, "f")),
            rms_direction_deg=float(link.read(obj, IntrinsicProcedureSub.RMS_DIRECTION, "f")),
            stored=True,
        )
        if int(link.read(SensorObject.INTRINSIC, IntrinsicSub.VALID, "B")) != 1:
            raise ProcedureError("the intrinsic calibration did not read back as valid", wheel=wheel)
        # the z-axis calibration was found in the frame the intrinsic calibration changes: it must be repeated
        link.write(SensorObject.CAL_RESULT, CalResultSub.VALID, "B", 0)
        link.write(StdObject.STORE_PARAMETERS, 1, "I", STORE_SIGNATURE)
        old = link.calibration
        if old is not None and old.valid:
            link.calibration = StoredCalibration(old.k, old.x_axis, old.sigma_deg, False)
    finally:
        link.nmt(NmtCommand.START)
    eng = proc.ctx.engine
    eng.notify(wheel, "configured", frame=None, sigma_deg=0.0)  # no z-axis frame until it is calibrated again
    proc.calibrations.pop(wheel, None)
    proc.zeroed.discard(wheel)
    proc.mounted.discard(wheel)
    proc.runout_done.discard(wheel)
    proc._event(EventKind.CALIBRATION_STORED, result.summary(), wheel=wheel, calibration="intrinsic",
                result=result.to_dict())
    return result
