"""The intrinsic calibration as the node runs it (0x2212): record the raw samples, mark still poses, fit in a worker.

``IntrinsicRun`` is the node's side of the procedure, free of CAN: the node
(``toecan.node``) feeds it every raw sample (before the intrinsic correction
and before eq. (1)) and forwards the commands of 0x2212 sub1; it answers
with an ``IntrinsicState``. START begins a recording; POSE takes the next
``samples`` samples as a still pose (``toecan.intrinsic.still_pose`` judges
them: a pose that moved is dropped with NOT_STILL and the recording goes
on, its samples then belong to the motion to the next pose); FIT checks the
poses (count, spread of their gravity directions) and runs
``calibrate_recording`` on a copy in a daemon thread, so the SDO server and
the sample loop stay responsive; the answer is a state to poll. The closures
are found from the poses' reported orientations (``find_closures``): the node
needs no description of the procedure. An error loses nothing: 0x2210/0x2211
are written only by a fit that passed (the node does that in ``on_result``),
and the recording survives every error but an IMU fault or a full buffer.

A real node would integrate the increments between poses on the fly; this
one keeps the samples (at most ``MAX_RECORDING_S``), which costs memory, not
accuracy.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from toecan.intrinsic import (
    MIN_DIRECTION_SPREAD,
    MIN_POSES,
    IntrinsicCalibration,
    IntrinsicCalibrationError,
    calibrate_recording,
    direction_spread,
    find_closures,
    still_pose,
)
from toecan.protocol import IntrinsicCommand, IntrinsicState

__all__ = ["IntrinsicRun", "ImuFigures", "MAX_RECORDING_S", "MAX_POSES", "MAX_DEVIATION", "MAX_CHI2_PER_DOF"]

log = logging.getLogger("toecan.intrinsicrun")

Array = NDArray[np.float64]

#: The longest recording the node keeps (s): the faces procedure takes about 3 minutes.
MAX_RECORDING_S = 1200.0
#: The most still poses (0x2212 sub3 is UNSIGNED8; the faces procedure has 29).
MAX_POSES = 64
#: A fitted matrix further than this from the identity is a broken unit, not a calibration (as 0x2210 sub20 checks).
MAX_DEVIATION = 0.2
#: A fit whose χ²/dof exceeds this did not find a model of the poses (it stopped, or the motions wandered):
#: honest fits of the simulated grades give 0.5–1.5.
MAX_CHI2_PER_DOF = 25.0


@dataclass(frozen=True)
class ImuFigures:
    """What the fit needs to know about the IMU: its ARW (weights) and the LSBs of the samples it gets (0: none)."""

    arw_deg_per_rt_h: float = 0.0
    accel_lsb_g: float = 0.0
    euler_lsb_deg: float = 0.0


class _Buffer:
    """Rows (t, yaw, pitch, roll, ax, ay, az, fault) appended block by block; capacity doubles."""

    def __init__(self) -> None:
        self.rows = np.zeros((1024, 8))
        self.n = 0

    def extend(self, block: Array) -> None:
        need = self.n + block.shape[0]
        if need > self.rows.shape[0]:
            grown = np.zeros((max(need, 2 * self.rows.shape[0]), 8))
            grown[: self.n] = self.rows[: self.n]
            self.rows = grown
        self.rows[self.n : need] = block
        self.n = need

    def view(self, start: int = 0, stop: int | None = None) -> Array:
        return self.rows[start : self.n if stop is None else stop]


class IntrinsicRun:
    """One node's intrinsic procedure (see the module docstring). Not thread-safe: the node calls it under its lock.

    ``fit``'s ``on_result(cal, generation, error)`` is called from the worker
    thread without the node's lock (``cal`` None: the fit failed, ``error``
    says why); the node takes its lock, writes 0x2210/0x2211 if it can, and
    calls ``finish`` with the state that results.
    """

    def __init__(self, rate_hz: float, figures: ImuFigures | None = None) -> None:
        self.rate_hz = float(rate_hz)
        self.figures = figures or ImuFigures()
        self.state = IntrinsicState.IDLE
        self.command = IntrinsicCommand.NONE
        self.recording = False
        self._buf = _Buffer()
        self.windows: list[tuple[int, int]] = []
        self._rotations: list[Array] = []
        self._accels: list[Array] = []
        self._capture: tuple[float, int, float] | None = None  # (t of the command, samples, spread limit deg)
        self._generation = 0  # a fit whose generation is gone (START, CANCEL, reset) is dropped
        self.last: IntrinsicCalibration | None = None
        self.last_error = ""
        self.fitting = False

    # ------------------------------------------------------------ status
    @property
    def poses(self) -> int:
        return len(self.windows)

    @property
    def recorded_s(self) -> float:
        if self._buf.n == 0:
            return 0.0
        t = self._buf.view()[:, 0]
        return float(t[-1] - t[0])

    @property
    def spread(self) -> float:
        return direction_spread(np.array(self._accels)) if self._accels else 0.0

    @property
    def closures(self) -> list[tuple[int, int]]:
        return find_closures(self._rotations)

    @property
    def busy(self) -> bool:
        """A pose being captured or a fit running: other commands are refused (CANCEL excepted)."""
        return self.state in (IntrinsicState.CAPTURING, IntrinsicState.FITTING)

    # ------------------------------------------------------------ commands
    def start(self) -> None:
        """A new recording from the next sample: the poses of the last one are gone (0x2210/0x2211 unchanged)."""
        self._generation += 1
        self._buf = _Buffer()
        self.windows, self._rotations, self._accels = [], [], []
        self._capture = None
        self.recording = True
        self.fitting = False
        self.state = IntrinsicState.RECORDING
        log.info("intrinsic: recording started")

    def cancel(self) -> None:
        self._generation += 1
        self._buf = _Buffer()
        self.windows, self._rotations, self._accels = [], [], []
        self._capture = None
        self.recording = False
        self.fitting = False
        self.state = IntrinsicState.IDLE

    def pose(self, t_command_s: float, samples: int, max_spread_deg: float) -> bool:
        """Capture the next ``samples`` samples stamped after ``t_command_s``; False: no recording to add it to."""
        if not self.recording:
            return False
        self._capture = (float(t_command_s), int(samples), float(max_spread_deg))
        self.state = IntrinsicState.CAPTURING
        return True

    def fit(self, date: str, on_result: Callable[[IntrinsicCalibration | None, int, str], None]) -> bool:
        """Check the poses, then fit in a worker thread; False (state says why) when the poses cannot make one."""
        if not self.recording:
            return False
        n = self.poses
        if n < MIN_POSES:
            self._fail(IntrinsicState.POOR_COVERAGE, f"{n} still poses recorded, the fit needs at least {MIN_POSES}")
            return False
        spread = self.spread
        if spread < MIN_DIRECTION_SPREAD:
            self._fail(IntrinsicState.POOR_COVERAGE, f"the poses' gravity directions do not span the axes "
                                                     f"(spread {spread:.3f} < {MIN_DIRECTION_SPREAD})")
            return False
        rows = self._buf.view().copy()
        windows = list(self.windows)
        closures = self.closures
        gen = self._generation
        fig = self.figures
        self.state = IntrinsicState.FITTING
        self.fitting = True

        def work() -> None:
            try:
                cal = calibrate_recording(
                    rows[:, 0], rows[:, 1:4], rows[:, 4:7], windows, closures=closures,
                    accel_lsb_g=fig.accel_lsb_g, euler_lsb_deg=fig.euler_lsb_deg,
                    arw_deg_per_rt_h=fig.arw_deg_per_rt_h, date=date)
                dev = max(float(np.abs(cal.accel_matrix - np.eye(3)).max()),
                          float(np.abs(cal.gyro_matrix - np.eye(3)).max()))
                if not (np.isfinite(cal.values()).all() and np.isfinite(cal.sigmas()).all()):
                    raise IntrinsicCalibrationError("the fit gave values that are not finite")
                if not cal.chi2_per_dof <= MAX_CHI2_PER_DOF:
                    raise IntrinsicCalibrationError(f"the fit does not match the poses (χ²/dof {cal.chi2_per_dof:.3g} > "
                                                    f"{MAX_CHI2_PER_DOF:g}): it did not converge")
                if dev > MAX_DEVIATION:
                    raise IntrinsicCalibrationError(f"the fitted matrices are {dev:.3f} from the identity "
                                                    f"(more than {MAX_DEVIATION}): a broken unit, not a calibration")
            except Exception as exc:  # IntrinsicCalibrationError, and anything numpy raises on bad data
                log.warning("intrinsic: fit failed: %s", exc)
                on_result(None, gen, str(exc))
                return
            on_result(cal, gen, "")

        threading.Thread(target=work, name="toecan-intrinsic-fit", daemon=True).start()
        log.info("intrinsic: fitting %d poses, %d closures, %.0f s of samples", n, len(closures), self.recorded_s)
        return True

    def finish(self, generation: int, cal: IntrinsicCalibration | None, error: str, state: IntrinsicState) -> bool:
        """The worker's answer (the node holds its lock): False when the recording it fitted is gone."""
        if generation != self._generation or not self.fitting:
            return False
        self.fitting = False
        if cal is not None:
            self.last = cal
        self.last_error = error
        self.state = state
        return True

    # ------------------------------------------------------------ samples
    def feed(self, t: Array, euler: Array, accel: Array, fault: NDArray[np.bool_]) -> None:
        """Raw samples of the node (before any correction); called for every block while it records."""
        if not self.recording or t.shape[0] == 0:
            return
        if bool(fault.any()):
            self._fail(IntrinsicState.IMU_FAULT, "the IMU reported a fault during the recording", stop=True)
            return
        block = np.column_stack([t, euler, accel, np.zeros(t.shape[0])])
        self._buf.extend(block)
        if self.recorded_s > MAX_RECORDING_S:
            self._fail(IntrinsicState.RECORDING_FULL, f"the recording is longer than {MAX_RECORDING_S:g} s", stop=True)
            return
        cap = self._capture
        if cap is None:
            return
        t_cmd, needed, limit = cap
        rows = self._buf.view()
        s0 = int(np.searchsorted(rows[:, 0], t_cmd, side="right"))
        if self.windows:
            s0 = max(s0, self.windows[-1][1])  # never overlaps the pose before
        s1 = s0 + needed
        if s1 > self._buf.n:
            return
        self._capture = None
        w = rows[s0:s1]
        try:
            pose = still_pose(w[:, 0], w[:, 1:4], w[:, 4:7], index=self.poses, max_spread_deg=limit,
                              accel_lsb_g=self.figures.accel_lsb_g, euler_lsb_deg=self.figures.euler_lsb_deg)
        except IntrinsicCalibrationError as exc:
            self._fail(IntrinsicState.NOT_STILL, str(exc))
            return
        if self.poses >= MAX_POSES:
            self._fail(IntrinsicState.RECORDING_FULL, f"more than {MAX_POSES} poses", stop=True)
            return
        self.windows.append((s0, s1))
        self._rotations.append(pose.R)
        self._accels.append(pose.accel_g)
        self.state = IntrinsicState.RECORDING
        log.info("intrinsic: pose %d: |a| %.4f g over %d samples", self.poses - 1, float(np.linalg.norm(pose.accel_g)),
                 needed)

    def fail(self, state: IntrinsicState, why: str, stop: bool = True) -> None:
        """End the recording in error ``state`` (an IMU fault the node saw)."""
        self._fail(state, why, stop)

    def _fail(self, state: IntrinsicState, why: str, stop: bool = False) -> None:
        self.state = state
        self.last_error = why
        self._capture = None
        if stop:
            self.recording = False
            self._generation += 1
        log.warning("intrinsic: state 0x%02X: %s", int(state), why)

