"""LiftControllerOperator: prompts, acknowledgements, abort and timeout, against a stand-in for the master device.

The device only offers the operator its abort flag and the prompt timeout
(0x3001 sub7) and serves what the operator answers; a small stand-in plays
that part, so every rule is checked without a bus. The whole path over
CANopen is in tests/test_master_device.py.
"""

from __future__ import annotations

import threading
import time

import pytest

from toecan.master import Action, Instruction, Operator, ProcedureAborted
from toecan.master.device import CommandRefused
from toecan.master.liftcontroller import LiftControllerOperator, PromptTimeoutError, wheel_mask
from toecan.protocol import PromptCode, PromptSub, SdoAbortCode


class StandIn:
    """The parts of MasterDevice the operator uses."""

    def __init__(self, timeout_s: float | None = None) -> None:
        self.prompt_timeout_s = timeout_s
        self._abort = threading.Event()
        self.source = None

    @property
    def abort_requested(self) -> bool:
        return self._abort.is_set()

    def attach_prompts(self, source: object) -> None:
        self.source = source

    def request_abort(self) -> None:
        self._abort.set()
        self.source.abort()  # type: ignore[union-attr]


TURN = Instruction(Action.TURN, ("FL", "RR"), -90.0, "calibrate", 2)
MOUNT = Instruction(Action.MOUNT, ("FL", "FR", "RL", "RR"), 0.0, "mount", 0)


def _perform_in_thread(op: LiftControllerOperator, ins: Instruction) -> tuple[threading.Thread, list[BaseException]]:
    errors: list[BaseException] = []

    def run() -> None:
        try:
            op.perform(ins)
        except BaseException as exc:  # handed to the test
            errors.append(exc)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    deadline = time.monotonic() + 5
    while not op.pending and t.is_alive():
        assert time.monotonic() < deadline, "the prompt never opened"
        time.sleep(0.005)
    return t, errors


def test_it_is_an_operator_and_attaches_itself() -> None:
    dev = StandIn()
    op = LiftControllerOperator(dev)  # type: ignore[arg-type]
    assert isinstance(op, Operator) and dev.source is op
    assert not op.pending and op.current is None
    assert [op.prompt_value(s) for s in (1, 2, 3, 4, 5, 6)] == [0, 0, 0.0, 0, 0, "no prompt"]


def test_a_prompt_is_published_and_returns_on_its_acknowledgement() -> None:
    op = LiftControllerOperator(StandIn())  # type: ignore[arg-type]
    t, errors = _perform_in_thread(op, TURN)
    assert op.prompt_value(PromptSub.CODE) == PromptCode.TURN == 2
    assert op.prompt_value(PromptSub.WHEELS) == 0b1001  # FL bit0, RR bit3
    assert op.prompt_value(PromptSub.ANGLE) == -90.0
    assert op.prompt_value(PromptSub.SEQUENCE) == 1
    assert op.prompt_value(PromptSub.TEXT) == TURN.text and "clockwise" in TURN.text
    # a wrong number is refused and changes nothing
    with pytest.raises(CommandRefused) as exc:
        op.acknowledge(2)
    assert exc.value.abort_code == SdoAbortCode.VALUE_RANGE and "open prompt is number 1" in str(exc.value)
    assert t.is_alive() and op.pending
    op.acknowledge(1)
    t.join(timeout=5)
    assert not t.is_alive() and errors == []
    assert not op.pending and op.prompt_value(PromptSub.CODE) == 0 and op.prompt_value(PromptSub.ACKNOWLEDGE) == 1
    assert op.prompt_value(PromptSub.SEQUENCE) == 1  # stays at the last prompt
    # a second acknowledgement of the same prompt: none is open
    with pytest.raises(CommandRefused) as exc:
        op.acknowledge(1)
    assert exc.value.abort_code == SdoAbortCode.DEVICE_STATE
    # the next prompt is number 2
    t, errors = _perform_in_thread(op, MOUNT)
    assert op.prompt_value(PromptSub.SEQUENCE) == 2 and op.prompt_value(PromptSub.WHEELS) == 0x0F
    op.acknowledge(2)
    t.join(timeout=5)
    assert errors == [] and [pr.sequence for pr in op.prompts] == [1, 2]
    assert [pr.code for pr in op.prompts] == [PromptCode.TURN, PromptCode.MOUNT]


def test_abort_ends_the_wait_with_procedure_aborted() -> None:
    dev = StandIn()
    op = LiftControllerOperator(dev)  # type: ignore[arg-type]
    t, errors = _perform_in_thread(op, MOUNT)
    dev.request_abort()
    t.join(timeout=5)
    assert not t.is_alive() and len(errors) == 1 and isinstance(errors[0], ProcedureAborted)
    assert "aborted by the lift controller while waiting for: Clamp sensor(s)" in str(errors[0])
    assert not op.pending
    # while the abort stands, the next prompt and progress messages end the step at once
    with pytest.raises(ProcedureAborted, match="before: Turn"):
        op.perform(TURN)
    with pytest.raises(ProcedureAborted):
        op.inform("waiting for the sensors to rest")
    assert len(op.prompts) == 1


def test_an_unanswered_prompt_times_out() -> None:
    op = LiftControllerOperator(StandIn(timeout_s=0.2))  # type: ignore[arg-type]
    t0 = time.monotonic()
    with pytest.raises(PromptTimeoutError, match=r"prompt 1 \(Turn .*\) not acknowledged within 0.2 s") as exc:
        op.perform(TURN)
    assert time.monotonic() - t0 >= 0.2
    assert exc.value.code == "prompt-timeout" and "0x3001 sub7" in exc.value.hint
    assert not op.pending
    with pytest.raises(CommandRefused):  # too late: nothing to acknowledge any more
        op.acknowledge(1)


def test_sequence_numbers_wrap_to_one_never_zero() -> None:
    op = LiftControllerOperator(StandIn())  # type: ignore[arg-type]
    op._sequence = 0xFFFE  # as after 65534 prompts
    for want in (0xFFFF, 1):
        t, errors = _perform_in_thread(op, MOUNT)
        assert op.prompt_value(PromptSub.SEQUENCE) == want
        op.acknowledge(want)
        t.join(timeout=5)
        assert errors == []


def test_wheel_mask() -> None:
    assert wheel_mask(("FL",)) == 1 and wheel_mask(("FR", "RL")) == 0b0110 and wheel_mask([]) == 0
    with pytest.raises(ValueError, match="unknown wheel 'XX'"):
        wheel_mask(("XX",))


def test_a_tip_of_the_intrinsic_calibration_is_prompt_10_naming_the_face() -> None:
    """Every Action has its prompt code; the intrinsic step's TIP says in sub6 which face to put the sensor on."""
    from toecan.master.liftcontroller import PROMPT_CODES

    assert set(PROMPT_CODES) == set(Action)
    op = LiftControllerOperator(StandIn())  # type: ignore[arg-type]
    tip = Instruction(Action.TIP, ("FL",), 0.0, "intrinsic", 5, (90.0, 0.0, 0.0))
    t, errors = _perform_in_thread(op, tip)
    assert op.prompt_value(PromptSub.CODE) == PromptCode.TIP == 10
    assert op.prompt_value(PromptSub.TEXT) == "Tip sensor(s) FL over on the platform onto its right side, and let go"
    op.acknowledge(1)
    t.join(timeout=5)
    assert errors == []
