"""Each procedure error on the virtual bus: what the technician did wrong, and that nothing was stored."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from test_master_rig import Rig
from toecan.master import (
    Action,
    CalibrationPlan,
    CaptureNotStillError,
    ImuFaultError,
    Instruction,
    MasterEvent,
    NodeLostError,
    NotCalibratedError,
    PlatformNotLevelError,
    ProcedureAborted,
    SdoError,
    SensorMovedError,
    SimOperator,
    StepOrderError,
    TurnTooSmallError,
)
from toecan.protocol import CalResultSub, PlatformSub, SensorObject, SimAction, SimActionSub, SimObject

pytestmark = pytest.mark.slow


@pytest.fixture
def rig(tmp_path: Path):
    r = Rig(tmp_path)
    yield r
    r.close()


def stored(rig: Rig, wheel: str) -> int:
    return int(rig.master.sdo_read(wheel, SensorObject.CAL_RESULT, CalResultSub.VALID, "B"))


def failed(rig: Rig) -> MasterEvent:
    return next(e for e in rig.events if e.kind.value == "step-failed")


class ShortTurn(SimOperator):
    """A technician who turns the sensor only 2° at the second turn."""

    def perform(self, instruction: Instruction) -> None:
        if instruction.action is Action.TURN and instruction.index == 2:
            instruction = Instruction(Action.TURN, instruction.wheels, 2.0, instruction.step, instruction.index)
        super().perform(instruction)


def test_a_turn_too_small(rig: Rig) -> None:
    rig.master.operator = ShortTurn(rig.master, turn_s=0.5, transfer_s=0.5)
    with pytest.raises(TurnTooSmallError, match=r"FL: pose 2 is only 2\.0\d° from pose 1; a turn of \+90° was expected"):
        rig.master.calibrate("FL")
    assert stored(rig, "FL") == 0
    assert failed(rig).data["code"] == "turn-too-small"
    assert rig.master.needs_calibration() == ("FL", "FR", "RL", "RR")


class Wobbly(SimOperator):
    """Leaves the sensor resting 0.5° tilted after the second turn (a lifted edge, a chip under it)."""

    def perform(self, instruction: Instruction) -> None:
        self.wobble_deg = 0.5 if instruction.action is Action.TURN and instruction.index == 2 else 0.0
        super().perform(instruction)


def test_a_sensor_that_moved(rig: Rig) -> None:
    rig.master.operator = Wobbly(rig.master, turn_s=0.5, transfer_s=0.5)
    with pytest.raises(SensorMovedError, match=r"FL: pose \d \(0x211\d\) is 0\.\d+° off the common axis") as err:
        rig.master.calibrate("FL")
    assert "do not lift it while turning" in str(err.value)
    assert stored(rig, "FL") == 0


def test_a_platform_out_of_level(rig: Rig) -> None:
    rig.master.sdo_write("FL", SimObject.PLATFORM, PlatformSub.TILT, "f", 3.0)
    with pytest.raises(PlatformNotLevelError, match=r"FL: the platform is 3\.0\d° out of level \(limit 1°\)"):
        rig.master.calibrate("FL")
    assert stored(rig, "FL") == 0


def test_a_capture_while_moving_is_repeated(rig: Rig) -> None:
    """A knock during the first capture of pose 1: state 0x81, the capture is repeated, the calibration succeeds."""
    m = rig.master
    knocked = []

    def knock(ev: MasterEvent) -> None:  # runs in the procedure's thread, just before the CAPTURE command
        if ev.kind.value == "progress" and ev.message.startswith("pose 1: capturing") and not knocked:
            knocked.append(ev)
            m.sdo_write("FL", SimObject.ACTION, SimActionSub.ANGLE, "f", 0.05)
            m.sdo_write("FL", SimObject.ACTION, SimActionSub.DURATION, "f", 0.5)
            m.sdo_write("FL", SimObject.ACTION, SimActionSub.ACTION, "B", SimAction.BUMP)

    m.on_event(knock)
    result = m.calibrate("FL")["FL"]
    assert knocked
    attempts = [p.attempts for p in result.poses]
    # pose 1 repeated (a third attempt if the knock's tail outlived the sensor's view of it), the others not
    assert attempts[1] >= 2 and attempts[:1] + attempts[2:] == [1, 1, 1, 1], attempts
    assert any(e.kind.value == "warning" and "capture not still, repeating" in e.message for e in rig.events)
    assert stored(rig, "FL") == 1


def test_a_capture_that_never_comes_to_rest_fails(tmp_path: Path) -> None:
    rig = Rig(tmp_path, grade="consumer")  # 0.01° per-sample noise: a 0.01° peak-to-peak limit is never met
    try:
        plan = CalibrationPlan(samples_per_capture=20, stationarity_limit_deg=0.01, capture_attempts=2)
        with pytest.raises(CaptureNotStillError, match=r"FL: pose 0: the sensor was not still during 2 capture attempts"):
            rig.master.calibrate("FL", plan=plan)
        assert stored(rig, "FL") == 0
    finally:
        rig.close()


def test_an_sdo_abort_reaches_the_caller_with_its_text(rig: Rig) -> None:
    m = rig.master
    with pytest.raises(SdoError, match=r"aborted by node 1: 0x08000022 .*present device state") as err:
        m.sdo_write("FL", SensorObject.CAL_RESULT, CalResultSub.Z_X, "f", 0.5)  # 0x2200 only in PRE-OPERATIONAL
    assert err.value.abort_code == 0x08000022 and err.value.index == 0x2200
    with pytest.raises(SdoError, match=r"0x06020000 object does not exist"):
        m.sdo_read("FL", 0x6000, 0, "B")
    # an IMU fault: the master refuses the flagged samples (issue 14), so the calibration step fails at once
    # naming the wheel and the fault (it used to wait out the step timeout, then say "not at rest")
    m.sdo_write("FL", SimObject.ACTION, SimActionSub.ACTION, "B", SimAction.INJECT_FAULT)
    rig.wait_event("emcy", "FL")
    with pytest.raises(ImuFaultError, match=r"FL: IMU fault during the wait for sensors at rest") as fault:
        m.calibrate("FL")
    assert fault.value.wheel == "FL" and "status bit 3" in str(fault.value)
    assert failed(rig).data["code"] == "imu-fault"
    assert next(e for e in rig.events if e.kind.value == "emcy").data["code"] == 0x5000
    assert any(e.kind.value == "input-invalid" and e.wheel == "FL" and e.data["reason"] == "IMU fault"
               for e in rig.events)


def test_a_wheel_lost_during_a_step(rig: Rig) -> None:
    timer = threading.Timer(1.0, rig.kill_sensor, args=("FL",))
    timer.start()
    try:
        with pytest.raises(NodeLostError, match=r"FL: .*(lost|rebooted)"):
            rig.master.calibrate(["FL", "FR"])
    finally:
        timer.join()
    assert rig.wait_event("node-lost", "FL")
    assert stored(rig, "FR") == 0  # the other sensor of the step stored nothing either


class StillTurning(SimOperator):
    """A technician who makes the first turn a slow one (90° over 20 s) and reports back 2 s into it.

    (The simulated turn follows a smooth step: from 2 s on it is well above the stationarity limits.)
    """

    def __init__(self, rig: Rig) -> None:
        super().__init__(rig.master, transfer_s=0.5)
        self.rig = rig

    def perform(self, instruction: Instruction) -> None:
        if instruction.action is not Action.TURN:
            super().perform(instruction)
            return
        for w in instruction.wheels:
            self.sdo.sdo_write(w, SimObject.ACTION, SimActionSub.ANGLE, "f", 90.0)
            self.sdo.sdo_write(w, SimObject.ACTION, SimActionSub.DURATION, "f", 20.0)
            self.sdo.sdo_write(w, SimObject.ACTION, SimActionSub.WOBBLE, "f", 0.0)
            self.sdo.sdo_write(w, SimObject.ACTION, SimActionSub.ACTION, "B", int(SimAction.TURN))
        self.rig.wait_reading(lambda r: not any(r.wheels[w].still for w in instruction.wheels))
        time.sleep(2.0)


def test_abort_ends_a_step_while_it_waits_for_the_sensors(rig: Rig) -> None:
    m = rig.master
    m.operator = StillTurning(rig)
    assert m.abort() is False  # no step running: nothing to abort
    waiting = threading.Event()
    m.on_event(lambda e: waiting.set() if "pose 1: waiting for the sensors to rest" in e.message else None)

    def lift_controller() -> None:  # aborts half a second into the wait for the turning sensor
        waiting.wait(30.0)
        time.sleep(0.5)
        m.abort("stopped by the test")

    thread = threading.Thread(target=lift_controller)
    thread.start()
    try:
        # the sensor turns for another 18 s: without the abort the step would wait, then go on calibrating
        with pytest.raises(ProcedureAborted, match="stopped by the test during the calibrate step"):
            m.calibrate("FL")
    finally:
        thread.join()
    assert waiting.is_set()
    assert failed(rig).data["code"] == "aborted"
    assert stored(rig, "FL") == 0
    assert m.procedure.step is None and m.abort() is False


def test_steps_out_of_order(rig: Rig) -> None:
    m = rig.master
    with pytest.raises(NotCalibratedError, match="no z-axis calibration for FL, FR, RL, RR"):
        m.zero()
    with pytest.raises(StepOrderError, match="FL, FR, RL, RR not zeroed"):
        m.mount()
    with pytest.raises(StepOrderError, match="not mounted"):
        m.measure()
    with pytest.raises(StepOrderError, match="not mounted"):
        m.runout("RR")
