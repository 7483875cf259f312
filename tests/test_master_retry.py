"""A technician's slip does not end the job: the redo offer at the terminal, for the lift controller, in simulation.

The procedure offers a redo after a recoverable slip (a turn too small, a
sensor moved, a capture not still, not at rest in time) through the
operator's ``offer_retry``; these tests check each operator's answer and, on
the virtual bus, that a redone pose or calibration keeps what was done.
"""

from __future__ import annotations

import io
import threading
import time
from pathlib import Path

import pytest

from test_master_rig import Rig
from toecan.alignment import WHEELS
from toecan.geometry import angle_between_deg
from toecan.master import Action, Instruction, SimOperator, TerminalOperator, TurnTooSmallError
from toecan.master.device import CommandRefused
from toecan.master.errors import SensorMovedError, SettleTimeoutError
from toecan.master.liftcontroller import LiftControllerOperator
from toecan.master.operator import RetryOffer
from toecan.protocol import CalibrationSub, CalResultSub, PromptCode, PromptSub, SdoAbortCode, SensorObject

SLIP = TurnTooSmallError("pose 1 is only 0.00° from pose 0; a turn of +90° was expected (at least 30°)", wheel="FL",
                         hint="turn the sensor by +90° and repeat the calibration")


# -- each operator's answer ------------------------------------------------------------------------------


@pytest.mark.parametrize(("typed", "redo"), [("\n", True), ("r\n", True), ("q\n", False), ("quit\n", False),
                                             ("", False)])
def test_the_terminal_asks_enter_redoes_q_aborts(typed: str, redo: bool) -> None:
    out = io.StringIO()
    op = TerminalOperator(input=io.StringIO(typed), output=out)
    assert isinstance(op, RetryOffer)
    assert op.offer_retry(SLIP, "pose 1 of FL") is redo
    text = out.getvalue()
    assert "FL: pose 1 is only 0.00° from pose 0" in text
    assert "Press Enter to redo pose 1 of FL (what is done is kept), q + Enter aborts" in text


def test_the_sim_operator_redoes_as_often_as_it_is_allowed() -> None:
    op = SimOperator(None, retries=2)  # type: ignore[arg-type]  (no SDO needed to answer)
    assert [op.offer_retry(SLIP, f"try {i}") for i in range(3)] == [True, True, False]
    assert op.retried == ["try 0", "try 1"]
    assert SimOperator(None).offer_retry(SLIP, "x") is False  # type: ignore[arg-type]  (default: no redo)
    with pytest.raises(ValueError):
        SimOperator(None, retries=-1)  # type: ignore[arg-type]


class StandIn:
    """The parts of MasterDevice the lift-controller operator uses."""

    def __init__(self, timeout_s: float | None = None) -> None:
        self.prompt_timeout_s = timeout_s
        self._abort = threading.Event()
        self.source: LiftControllerOperator | None = None

    @property
    def abort_requested(self) -> bool:
        return self._abort.is_set()

    def attach_prompts(self, source: LiftControllerOperator) -> None:
        self.source = source

    def request_abort(self) -> None:
        self._abort.set()
        assert self.source is not None
        self.source.abort()


def _offer_in_thread(op: LiftControllerOperator) -> tuple[threading.Thread, list[object]]:
    answers: list[object] = []
    t = threading.Thread(target=lambda: answers.append(op.offer_retry(SLIP, "pose 1 of FL")), daemon=True)
    t.start()
    deadline = time.monotonic() + 10
    while not op.pending:
        assert time.monotonic() < deadline, "the redo offer never opened"
        time.sleep(0.005)
    return t, answers


def test_the_lift_controller_answers_a_redo_offer_with_retry() -> None:
    op = LiftControllerOperator(StandIn())  # type: ignore[arg-type]
    with pytest.raises(CommandRefused) as no_offer:
        op.retry()  # nothing offered: 0x08000022
    assert no_offer.value.abort_code == SdoAbortCode.DEVICE_STATE
    t, answers = _offer_in_thread(op)
    assert op.prompt_value(PromptSub.CODE) == PromptCode.RETRY_OFFERED == 0x80
    assert op.prompt_value(PromptSub.WHEELS) == 0b0001
    text = str(op.prompt_value(PromptSub.TEXT))
    assert text.startswith("FL: pose 1 is only 0.00° from pose 0") and "RETRY (0x3000 sub1 = 0x12)" in text
    seq = int(op.prompt_value(PromptSub.SEQUENCE))
    with pytest.raises(CommandRefused) as ack:
        op.acknowledge(seq)  # a redo offer is answered by RETRY or ABORT, not acknowledged
    assert ack.value.abort_code == SdoAbortCode.DEVICE_STATE and op.pending
    op.retry()
    t.join(timeout=10)
    assert answers == [True] and not op.pending


def test_estimator_work_refused_after_its_wait_is_waited_for_again_until_the_step_timeout() -> None:
    """Not the technician's slip: a stall of the samples between a wait and the estimator work (a loaded
    machine) leaves a window that cannot say still for a moment. The work is done again after a new wait;
    only a refusal that lasts the step timeout is the step's error (the runout step aborted under load)."""
    from types import SimpleNamespace

    from toecan.estimators import EstimatorError
    from toecan.master import MasterConfig
    from toecan.master.procedure import Procedure

    proc = Procedure(SimpleNamespace(config=MasterConfig(step_timeout_s=0.3)))  # type: ignore[arg-type]
    attempts: list[int] = []

    def twice_not_ready() -> str:
        attempts.append(1)
        if len(attempts) < 3:
            raise EstimatorError("FL: no valid reading to capture for runout (not still or no reference)")
        return "captured"

    assert proc._when_ready("the first runout reading", twice_not_ready, hint="let the vehicle rest") == "captured"
    assert len(attempts) == 3

    def never_ready() -> None:
        time.sleep(0.05)
        raise EstimatorError("FL: the sensor is not still; the reference needs a settled sensor")

    with pytest.raises(SettleTimeoutError, match="FL: the sensor is not still") as exc:
        proc._when_ready("the reference", never_ready, hint="keep the sensors still in the fixture")
    assert exc.value.hint == "keep the sensors still in the fixture"


def test_the_lift_controller_ends_a_redo_offer_with_abort_or_its_timeout() -> None:
    dev = StandIn()
    op = LiftControllerOperator(dev)  # type: ignore[arg-type]
    t, answers = _offer_in_thread(op)
    dev.request_abort()
    t.join(timeout=10)
    assert answers == [False] and not op.pending
    op = LiftControllerOperator(StandIn(timeout_s=0.3))  # type: ignore[arg-type]
    t, answers = _offer_in_thread(op)
    t.join(timeout=10)
    assert answers == [False] and not op.pending


# -- on the virtual bus: what is done is kept ------------------------------------------------------------


def patient_config(**changes: object):
    """The rig's fast configuration with a generous SDO timeout: a loaded CI machine answers late, not never."""
    from test_master_rig import fast_config
    from toecan.sim import GRADES

    g = GRADES["navigation"]
    return fast_config(arw_deg_per_rt_h=g.arw_deg_per_rt_h, bias_prior_deg_per_h=g.turn_on_bias_deg_per_h,
                       sdo_timeout_s=5.0, step_timeout_s=60.0, **changes)


@pytest.fixture
def rig(tmp_path: Path):
    r = Rig(tmp_path, config=patient_config())
    yield r
    r.close()


class ShortTurnOnce(SimOperator):
    """Turns the sensor only 2° the first time it is asked for the second turn; right when asked again."""

    def __init__(self, *args: object, **kw: object) -> None:
        super().__init__(*args, **kw)  # type: ignore[arg-type]
        self.slipped = False

    def perform(self, instruction: Instruction) -> None:
        if instruction.action is Action.TURN and instruction.index == 2 and not self.slipped:
            self.slipped = True
            instruction = Instruction(Action.TURN, instruction.wheels, 2.0, instruction.step, instruction.index)
        super().perform(instruction)


@pytest.mark.slow
def test_a_turn_too_small_is_redone_and_the_other_poses_kept(rig: Rig) -> None:
    m = rig.master
    op = ShortTurnOnce(m, turn_s=0.5, transfer_s=0.5, retries=1)
    m.operator = op
    result = m.calibrate("FL")["FL"]
    assert op.retried == ["pose 2 of FL"]
    turns = [(i.action, i.index) for i in op.performed if i.action is Action.TURN]
    assert turns == [(Action.TURN, 1), (Action.TURN, 2), (Action.TURN, 2), (Action.TURN, 3), (Action.TURN, 4)]
    assert len(result.poses) == 5 and [p.index for p in result.poses] == [0, 1, 2, 3, 4]
    assert result.stored and int(m.sdo_read("FL", SensorObject.CAL_RESULT, CalResultSub.VALID, "B")) == 1
    assert float(angle_between_deg(result.k, rig.sensor("FL").k_true)) < 0.01
    # the rejected capture stays in the sensor's table: six poses there for five used
    assert int(m.sdo_read("FL", SensorObject.CALIBRATION, CalibrationSub.POSE_COUNT, "B")) == 6
    warnings = [e.message for e in rig.events if e.kind.value == "warning"]
    assert any("offering to redo pose 2 of FL" in w for w in warnings)
    assert "step-failed" not in rig.kinds()


class FLWobblesOnce(SimOperator):
    """Of the sensors turned together, FL alone is left 0.5° tilted after the second turn of the first round."""

    rounds = 0

    def perform(self, instruction: Instruction) -> None:
        if instruction.action is Action.PLACE_ON_PLATFORM:
            self.rounds += 1
        if instruction.action is Action.TURN and instruction.index == 2 and self.rounds == 1:
            for wheel, wobble in (("FR", 0.0), ("FL", 0.5)):
                if wheel in instruction.wheels:
                    self.wobble_deg = wobble
                    super().perform(Instruction(Action.TURN, (wheel,), instruction.angle_deg, instruction.step,
                                                instruction.index))
            self.wobble_deg = 0.0
            return
        super().perform(instruction)


@pytest.mark.slow
def test_a_sensor_that_moved_is_calibrated_again_alone_and_the_others_are_kept(rig: Rig) -> None:
    m = rig.master
    op = FLWobblesOnce(m, turn_s=0.5, transfer_s=0.5, retries=1)
    m.operator = op
    results = m.calibrate(["FL", "FR"])
    assert op.retried == ["the calibration of FL"]
    assert set(results) == {"FL", "FR"} and all(r.stored for r in results.values())
    for w in ("FL", "FR"):
        assert float(angle_between_deg(results[w].k, rig.sensor(w).k_true)) < 0.01
    # the second round placed only FL on the platform again: FR's calibration was kept
    places = [i.wheels for i in op.performed if i.action is Action.PLACE_ON_PLATFORM]
    assert places == [("FL", "FR"), ("FL",)]
    assert [e.wheel for e in rig.events if e.kind.value == "calibration-stored"] == ["FR", "FL"]


@pytest.mark.slow
def test_without_a_redo_a_sensor_that_moved_stores_nothing(rig: Rig) -> None:
    m = rig.master
    m.operator = FLWobblesOnce(m, turn_s=0.5, transfer_s=0.5)  # retries=0: the slip ends the step
    with pytest.raises(SensorMovedError):
        m.calibrate(["FL"])
    assert int(m.sdo_read("FL", SensorObject.CAL_RESULT, CalResultSub.VALID, "B")) == 0


class Never:
    """An operator that asks for a redo of every wait, for the first two offers."""

    def __init__(self) -> None:
        self.offers: list[str] = []

    def perform(self, instruction: Instruction) -> None:
        pass

    def inform(self, message: str) -> None:
        pass

    def offer_retry(self, error: object, what: str) -> bool:
        self.offers.append(what)
        return len(self.offers) < 3


@pytest.mark.slow
def test_not_at_rest_in_time_offers_the_wait_again(tmp_path: Path) -> None:
    """A wait that times out is offered again (here: twice, then the third offer is declined)."""
    from test_master_rig import fast_config

    rig = Rig(tmp_path, config=fast_config(step_timeout_s=0.5, settle_s=5.0, window_s=5.0, sdo_timeout_s=5.0))
    try:
        op = Never()
        rig.master.operator = op
        with pytest.raises(SettleTimeoutError, match="sensors at rest not reached within 0.5 s"):
            rig.master.calibrate(list(WHEELS))
        assert op.offers == ["the wait for sensors at rest"] * 3
    finally:
        rig.close()


# -- over CANopen: the lift controller's RETRY in 0x3000 sub1 ------------------------------------------------


@pytest.mark.slow
def test_a_lift_controller_redoes_a_short_turn_with_retry_by_sdo() -> None:
    """The PLC turns 1.8° instead of 90° once, sees prompt code 0x80, writes RETRY 0x12, and the command ends done."""
    from test_master_device import (
        CALIBRATE, CMD, DEVICE_STATE, DONE, ERROR, P_CODE, P_SEQ, P_TEXT, P_WHEELS, P_ANGLE, P_ACK, PROC, PROMPT,
        STATE, WAITING, WHEEL_SEL, WSTATUS, Technician, rig,
    )
    from toecan.master import MasterConfig
    from toecan.master.config import CalibrationPlan
    from toecan.protocol import ProcedureCommand

    assert ProcedureCommand.RETRY == 0x12
    config = MasterConfig.quick(calibration=CalibrationPlan(turns_deg=(90.0, 90.0), samples_per_capture=50),
                                sdo_timeout_s=5.0)
    with rig(config, grade="industrial") as r:
        plc = r.plc
        assert plc.abort_code(PROC, CMD, 0x12) == DEVICE_STATE  # RETRY with nothing running
        tech = Technician(plc.network)
        plc.write(PROC, WHEEL_SEL, 3)
        plc.write(PROC, CMD, CALIBRATE)
        handled: set[int] = set()
        codes: list[int] = []
        short_done = False
        deadline = time.monotonic() + 150
        state = None
        while time.monotonic() < deadline:
            state = plc.sdo(PROC, STATE)
            if state in (DONE, ERROR):
                break
            if state == WAITING:
                seq, code = plc.sdo(PROMPT, P_SEQ), plc.sdo(PROMPT, P_CODE)
                if code and seq not in handled:
                    handled.add(seq)
                    codes.append(code)
                    if code == 0x80:
                        text = plc.sdo(PROMPT, P_TEXT)
                        assert text.startswith("RL: pose 1 is only") and "RETRY" in text, text
                        assert plc.sdo(PROMPT, P_WHEELS) == 0b0100
                        assert plc.abort_code(PROMPT, P_ACK, seq) == DEVICE_STATE  # not acknowledged: answered
                        plc.write(PROC, CMD, 0x12)
                        continue
                    mask, angle = plc.sdo(PROMPT, P_WHEELS), plc.sdo(PROMPT, P_ANGLE)
                    if code == 2 and not short_done:  # the first turn: 1.8° instead of 90°
                        short_done = True
                        angle *= 0.02
                    tech.do(code, mask, angle)
                    plc.write(PROMPT, P_ACK, seq)
            time.sleep(0.05)
        assert state == DONE, plc.sdo(PROC, 9)
        # place, the short turn, the offer, the turn again, the second turn
        assert codes == [1, 2, 0x80, 2, 2]
        assert plc.sdo(WSTATUS, 3) & 0x04  # calibrated
        assert "RL" not in r.master.needs_calibration()
