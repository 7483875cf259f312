"""The intrinsic procedure on the node: ``toecan.intrinsicrun`` without CAN, and object 0x2212 by SDO.

The run is fed a simulated unit's recording the way the node feeds it (raw
blocks, POSE before each still window); its errors each leave a clear state
and lose nothing: 0x2210/0x2211 are written only by a fit that passed.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pytest

from test_node import Rig, ScriptedSource, wait_until
from toecan.intrinsic import IntrinsicCalibration, faces_procedure, find_closures
from toecan.intrinsicrun import MAX_RECORDING_S, ImuFigures, IntrinsicRun
from toecan.intrinsic import still_pose
from toecan.protocol import IntrinsicState
from toecan.sim import ACCEL_LSB_G, EULER_LSB_DEG, SimulatedSensor
from toecan.sim.technician import record_still_poses
from toecan.testing.bus import BusConfig

_SHORT = {"dwell_s": 0.5, "settle_s": 0.3, "turn_s": 0.5, "tip_s": 0.5}


def recording(stop_deg: float = 90.0, seed: int = 3, **sensor: Any) -> tuple[SimulatedSensor, Any, list]:
    s = SimulatedSensor(sensor.pop("grade", "industrial"), seed=seed, **sensor)
    rec = record_still_poses(s, faces_procedure(stop_deg)[0], **_SHORT)
    return s, rec.block, rec.windows


def new_run(sensor: SimulatedSensor) -> IntrinsicRun:
    run = IntrinsicRun(sensor.rate_hz, ImuFigures(sensor.grade.arw_deg_per_rt_h, ACCEL_LSB_G, EULER_LSB_DEG))
    run.start()
    return run


def feed(run: IntrinsicRun, block: Any, a: int, b: int) -> None:
    run.feed(block.t_s[a:b], block.euler_deg[a:b], block.accel_g[a:b], block.fault[a:b])


def drive(run: IntrinsicRun, block: Any, windows: list[tuple[int, int]], rest: bool = True) -> None:
    """As the node does: samples up to a window, POSE (samples after the last one), the window's samples."""
    pos = 0
    for s, f in windows:
        feed(run, block, pos, s)
        run.pose(float(block.t_s[s - 1]) if s else -1.0, f - s, 0.2)
        feed(run, block, s, f)
        pos = f
        assert run.state == IntrinsicState.RECORDING, (run.state, run.last_error)
    if rest:
        feed(run, block, pos, len(block))


def fit(run: IntrinsicRun) -> tuple[IntrinsicCalibration | None, str, int]:
    done = threading.Event()
    out: dict[str, Any] = {}

    def on_result(cal: IntrinsicCalibration | None, gen: int, err: str) -> None:
        out.update(cal=cal, err=err, gen=gen)
        done.set()

    assert run.fit("2026-12-22", on_result), (run.state, run.last_error)
    assert run.state == IntrinsicState.FITTING and run.busy
    assert done.wait(60.0), "the fit's worker did not answer"
    return out["cal"], out["err"], out["gen"]


@pytest.fixture(scope="module")
def quick_recording() -> tuple[SimulatedSensor, Any, list]:
    return recording()


# ------------------------------------------------------------------ the run, no CAN


def test_the_run_finds_the_procedures_closures_and_fits_the_unit(quick_recording: Any) -> None:
    sensor, block, windows = quick_recording
    run = new_run(sensor)
    drive(run, block, windows)
    assert run.poses == 17 and run.closures == faces_procedure(90.0)[1]
    assert run.spread > 0.2  # the six faces: 1/3 would be perfectly even
    cal, err, gen = fit(run)
    assert cal is not None and err == "" and 0.3 < cal.chi2_per_dof < 3.0
    assert run.finish(gen, cal, err, IntrinsicState.DONE) and run.state == IntrinsicState.DONE
    assert cal.date == "2026-12-22" and cal.poses == 17


def test_the_45_degree_procedure_closures_are_found_from_the_orientations_alone() -> None:
    steps, closures = faces_procedure(45.0)
    assert len(steps) + 1 == 29
    sensor = SimulatedSensor("consumer", seed=2)  # 1 % scale errors: the reported loops miss by degrees
    rec = record_still_poses(sensor, steps, **_SHORT)
    Rs = [still_pose(rec.block.t_s[s:f], rec.block.euler_deg[s:f], rec.block.accel_g[s:f]).R for s, f in rec.windows]
    assert find_closures(Rs) == closures


def test_a_pose_that_moved_is_dropped_and_the_recording_goes_on(quick_recording: Any) -> None:
    sensor, block, windows = quick_recording
    run = new_run(sensor)
    s0, f0 = windows[0]
    s1, f1 = windows[1]
    feed(run, block, 0, f0)  # pose 0 missed: nothing asked
    mid = (f0 + s1) // 2  # inside the turn to pose 1
    run.pose(float(block.t_s[mid - 1]), 40, 0.2)
    feed(run, block, f0, mid + 40)
    assert run.state == IntrinsicState.NOT_STILL and "moving" in run.last_error and run.poses == 0
    assert run.recording and not run.busy  # POSE again
    feed(run, block, mid + 40, s1)
    run.pose(float(block.t_s[s1 - 1]), f1 - s1, 0.2)
    feed(run, block, s1, f1)
    assert run.state == IntrinsicState.RECORDING and run.poses == 1 and run.windows == [(s1, f1)]


def test_too_few_poses_or_one_face_only_is_poor_coverage_and_more_poses_fix_it(quick_recording: Any) -> None:
    sensor, block, windows = quick_recording
    run = new_run(sensor)
    drive(run, block, windows[:5], rest=False)  # the base, four turns: all on one face
    assert not run.fit("2026-12-22", lambda *a: None)
    assert run.state == IntrinsicState.POOR_COVERAGE and "at least 9" in run.last_error
    # ten poses, all on the base: enough of them, but gravity along one axis only
    flat = SimulatedSensor("industrial", seed=4)
    rec = record_still_poses(flat, [("turn", 40.0)] * 9, **_SHORT)
    run3 = new_run(flat)
    drive(run3, rec.block, rec.windows)
    assert run3.poses == 10 and run3.spread < 0.01
    assert not run3.fit("2026-12-22", lambda *a: None)
    assert run3.state == IntrinsicState.POOR_COVERAGE and "span" in run3.last_error
    # the first run keeps its poses: the rest of the faces, then FIT
    pos = windows[4][1]
    for s, f in windows[5:]:
        feed(run, block, pos, s)
        run.pose(float(block.t_s[s - 1]), f - s, 0.2)
        feed(run, block, s, f)
        pos = f
    assert run.poses == 17
    cal, err, _ = fit(run)
    assert cal is not None, err


def test_a_fit_that_does_not_converge_is_refused() -> None:
    """A 30 % gyro scale error (a broken unit): the model does not fit; nothing comes back to write."""
    sensor, block, windows = recording(scale_factor_matrix=np.diag([0.3, 0.3, 0.3]))
    run = new_run(sensor)
    drive(run, block, windows)
    cal, err, gen = fit(run)
    assert cal is None and "did not converge" in err
    assert run.finish(gen, None, err, IntrinsicState.FIT_FAILED) and run.state == IntrinsicState.FIT_FAILED
    assert run.recording and run.poses == 17  # kept: more poses, FIT again


def test_an_imu_fault_or_a_full_recording_ends_it(quick_recording: Any) -> None:
    sensor, block, windows = quick_recording
    run = new_run(sensor)
    feed(run, block, 0, 50)
    fault = block.fault[50:60].copy()
    fault[3] = True
    run.feed(block.t_s[50:60], block.euler_deg[50:60], block.accel_g[50:60], fault)
    assert run.state == IntrinsicState.IMU_FAULT and not run.recording
    run = new_run(sensor)
    run.feed(np.array([0.0, MAX_RECORDING_S + 1.0]), np.zeros((2, 3)), np.tile([0.0, 0.0, 1.0], (2, 1)),
             np.zeros(2, bool))
    assert run.state == IntrinsicState.RECORDING_FULL and not run.recording


def test_a_fit_of_a_recording_started_again_is_dropped(quick_recording: Any) -> None:
    sensor, block, windows = quick_recording
    run = new_run(sensor)
    drive(run, block, windows)
    cal, err, gen = fit(run)
    run.start()  # START while the result was on its way
    assert not run.finish(gen, cal, err, IntrinsicState.DONE)
    assert run.state == IntrinsicState.RECORDING and run.poses == 0 and run.last is None


# ------------------------------------------------------------------ 0x2212 by SDO


@pytest.fixture
def rig(can_bus_config: BusConfig, tmp_path: Path) -> Iterator[Rig]:
    r = Rig(can_bus_config, tmp_path)
    try:
        yield r
    finally:
        r.close()


def state(rig: Rig) -> int:
    return int(rig.read(0x2212, 2))


def test_0x2212_commands_states_and_abort_codes(rig: Rig) -> None:
    rig.start()
    node = rig.node
    assert node is not None
    assert state(rig) == 0 and rig.read(0x2212, 4) == 200
    assert rig.abort_code(lambda: rig.write(0x2212, 1, 2)) == 0x08000022  # POSE: no recording
    rig.write(0x2212, 4, 20)
    rig.write(0x2212, 1, 1)  # START
    assert state(rig) == 1 and rig.read(0x2212, 3) == 0
    rig.write(0x2212, 1, 2)  # POSE: 20 samples, 0.2 s
    assert rig.abort_code(lambda: rig.write(0x2212, 1, 2)) == 0x08000022  # busy capturing
    wait_until(lambda: state(rig) == 1, "the pose")
    assert rig.read(0x2212, 3) == 1 and rig.read(0x2212, 1) == 2 and rig.read(0x2212, 6) == pytest.approx(0.0, abs=1e-6)
    rig.nmt(0x01)  # OPERATIONAL: FIT would change 0x2210, which changes only in PRE-OPERATIONAL
    wait_until(lambda: node.nmt_state == 0x05, "OPERATIONAL")
    assert rig.abort_code(lambda: rig.write(0x2212, 1, 3)) == 0x08000022
    rig.nmt(0x80)
    wait_until(lambda: node.nmt_state == 0x7F, "PRE-OPERATIONAL")
    rig.write(0x2212, 1, 3)  # FIT with one pose
    assert state(rig) == 0x82 and rig.read(0x2212, 3) == 1  # too few: nothing written, the pose kept
    assert rig.read(0x2210, 20) == 0
    assert rig.source is not None
    rig.source.fault = True
    wait_until(lambda: state(rig) == 0x84, "the IMU fault ends the recording")
    assert rig.abort_code(lambda: rig.write(0x2212, 1, 1)) == 0x08000022  # START while faulted
    rig.source.fault = False
    wait_until(lambda: "imu" not in node._conditions, "the fault to clear")
    rig.write(0x2212, 1, 1)
    assert state(rig) == 1 and rig.read(0x2212, 3) == 0
    rig.write(0x2212, 1, 4)  # CANCEL
    assert state(rig) == 0
    assert rig.abort_code(lambda: rig.write(0x2212, 1, 5)) == 0x06090030  # no such command


def test_a_pose_while_moving_is_0x81_and_keeps_nothing(rig: Rig) -> None:
    rig.start(ScriptedSource(lambda k: (0.5 * k % 360.0 - 180.0, 0.0, 0.0)))  # turning 50°/s
    rig.write(0x2212, 4, 20)
    rig.write(0x2212, 1, 1)
    rig.write(0x2212, 1, 2)
    wait_until(lambda: state(rig) != 2, "the pose")
    assert state(rig) == 0x81 and rig.read(0x2212, 3) == 0
    assert rig.read(0x2212, 5) >= 0  # still recording: the samples count as motion


def test_toecan_dump_names_the_procedure_objects() -> None:
    from toecan.dump.interpret import ObjectNames

    names = ObjectNames()
    assert names.name(1, 0x2212, 1) == "Intrinsic procedure.Intrinsic command"
    assert names.name(2, 0x2212, 2) == "Intrinsic procedure.Intrinsic state"
    assert names.value(1, 0x2212, 6, bytes.fromhex("0000a03e")) == "0.3125"
    assert names.name(1, 0x5F04, 2) == "Support.Support rotation y"


# ------------------------------------------------------------------ the master's reading of the states


class _FakeLink:
    """A sensor link that answers FIT with a given 0x2212 state (what the master's step reads back)."""

    def __init__(self, final_state: int) -> None:
        self.final = final_state
        self.writes: list[tuple[int, int, int | float]] = []
        self.nmts: list[int] = []
        self.calibration = None
        self._reads = 0

    def nmt(self, command: int) -> None:
        self.nmts.append(int(command))

    def write(self, index: int, sub: int, fmt: str, value: int | float) -> None:
        self.writes.append((index, sub, value))

    def read(self, index: int, sub: int, fmt: str) -> int | float:
        if (index, sub) == (0x2212, 2):
            self._reads += 1
            return 3 if self._reads == 1 else self.final  # fitting, then the answer
        return {(0x2212, 3): 17, (0x2212, 6): 0.01}.get((index, sub), 0)


class _FakeProc:
    def __init__(self, link: _FakeLink) -> None:
        from types import SimpleNamespace

        self.ctx = SimpleNamespace(links={"FL": link})
        self.events: list[str] = []

    def _progress(self, message: str) -> None:
        self.events.append(message)


@pytest.mark.parametrize(("state", "error", "text"), [
    (0x82, "IntrinsicCoverageError", "0x82: 17 poses, gravity spread 0.010"),
    (0x83, "IntrinsicFitError", "did not converge or is out of range (0x2212 state 0x83)"),
    (0x86, "IntrinsicFitError", "was interrupted"),
    (0x84, "ProcedureError", "unexpected state 0x84"),
])
def test_the_master_names_each_fit_error_stores_nothing_and_starts_the_sensor_again(
        state: int, error: str, text: str) -> None:
    from toecan.master import intrinsicstep

    link = _FakeLink(state)
    with pytest.raises(intrinsicstep.ProcedureError) as info:
        intrinsicstep._fit_and_store(_FakeProc(link), "FL", intrinsicstep.IntrinsicPlan(), lambda: None)  # type: ignore[arg-type]
    assert type(info.value).__name__ == error and text in str(info.value) and info.value.wheel == "FL"
    assert link.nmts == [0x80, 0x01]  # PRE-OPERATIONAL for the fit, started again after the error
    assert (0x2212, 1, 3) in link.writes  # FIT was sent
    assert not any(i in (0x1010, 0x2200) for i, _, _ in link.writes)  # nothing stored, the z-axis left alone


def test_a_fit_out_of_range_is_refused() -> None:
    """An accelerometer with 25 % cross-axis coupling fits well, but no sound unit is that far from I."""
    M_a = np.zeros((3, 3))
    M_a[0, 2] = 0.25
    sensor, block, windows = recording(accel_matrix=M_a)
    run = new_run(sensor)
    drive(run, block, windows)
    cal, err, _ = fit(run)
    assert cal is None and "from the identity" in err and "broken unit" in err
