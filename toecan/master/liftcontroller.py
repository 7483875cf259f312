"""The technician interface over CANopen: each instruction becomes a prompt the lift controller answers by SDO.

``LiftControllerOperator`` is the ``Operator`` for a lift controller (a PLC
with a CANopen master). For each instruction of the procedure it publishes
a prompt in the master device's 0x3001 — code (``PromptCode``, the same
numbers as ``Action``), the wheels as bits, the angle, a sequence number
(+1 per prompt, 1..65535) and the sentence for an HMI — and the device's
state (0x3000 sub3) reads "waiting for the technician". It returns when the
lift controller writes that sequence number to 0x3001 sub5. It raises
``ProcedureAborted`` when the lift controller aborts (0x3000 sub1 = 0x10,
an NMT reset of the master device, the device stopping) and
``PromptTimeoutError`` when no acknowledgement came within 0x3001 sub7
seconds (0 = wait forever). An acknowledgement with no prompt open aborts
0x08000022, one with another number 0x06090030; neither changes anything.

After a recoverable slip (turn too small, sensor moved, capture not still,
not at rest in time) it offers a redo: a prompt with code RETRY_OFFERED (0x80),
the error in its text (sub6) and the wheel in sub2. The lift controller
writes RETRY (0x3000 sub1 = 0x12) to redo that pose or step with what is
done kept, or ABORT (0x10) to end the command with the slip's error code;
acknowledging that prompt by sub5 aborts 0x08000022, and without an answer
within 0x3001 sub7 seconds the slip's error ends the command.

The integrator's sequence (SDO to node 0x10)::

    write 0x3000 sub2 = wheels (0 all), 0x3000 sub1 = command
    loop: read 0x3000 sub3 (state)
          state 2 (waiting): read 0x3001 sub4 (sequence); if new: read sub1 (code),
                 sub2 (wheels), sub3 (angle), sub6 (text); have it done; write sub4's value to 0x3001 sub5
                 (code 0x80, a redo offered: write 0x3000 sub1 = 0x12 to redo, or 0x10 to end)
          state 3 (done): read the results 0x2000.. (or take TPDO1-3); after CASTER (9) 0x3020.. (TPDO4)
          state 0x80 (error): read 0x3000 sub6 (code), sub7 (wheel), sub9 (text); write 0x3000 sub1 = 0x11
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import IO

from toecan.alignment import WHEELS
from toecan.protocol import MASTER_WHEEL_SUB, FunctionCode, PlcState, PromptCode, PromptSub, SdoAbortCode

from .device import CommandRefused, MasterDevice
from .errors import LiftControllerLostError, OperatorError, ProcedureAborted, ProcedureError
from .events import EventKind
from .operator import Action, Instruction

__all__ = ["Prompt", "PromptTimeoutError", "LiftControllerOperator", "LiftControllerHeartbeat", "PROMPT_CODES",
           "wheel_mask"]

#: ``Action`` → the prompt code in 0x3001 sub1.
PROMPT_CODES: dict[Action, PromptCode] = {
    Action.PLACE_ON_PLATFORM: PromptCode.PLACE_ON_PLATFORM,
    Action.TURN: PromptCode.TURN,
    Action.PLACE_IN_FIXTURE: PromptCode.PLACE_IN_FIXTURE,
    Action.MOUNT: PromptCode.MOUNT,
    Action.ROLL_WHEEL: PromptCode.ROLL_WHEEL,
    Action.TIP: PromptCode.TIP,
    Action.STEER: PromptCode.STEER,
    Action.LOCK_BRAKE: PromptCode.LOCK_BRAKE,
    Action.LOCK_HEADS: PromptCode.LOCK_HEAD,
    Action.UNLOCK_HEADS: PromptCode.UNLOCK_HEAD,
    Action.ADJUST_TOE: PromptCode.ADJUST_TOE,
}
#: The prompt text of a redo offer: the slip, then what RETRY does.
RETRY_TEXT = "{error} -- RETRY (0x3000 sub1 = 0x12) redoes {what}, ABORT (0x10) ends"

_NO_PROMPT = "no prompt"


def wheel_mask(wheels: tuple[str, ...] | list[str]) -> int:
    """0x3001 sub2: bit (MASTER_WHEEL_SUB − 1) per wheel, e.g. FL and RR → 0b1001."""
    mask = 0
    for w in wheels:
        if w not in MASTER_WHEEL_SUB:
            raise ValueError(f"unknown wheel {w!r}; wheels are {', '.join(WHEELS)}")
        mask |= 1 << (MASTER_WHEEL_SUB[w] - 1)
    return mask


@dataclass(frozen=True)
class Prompt:
    """One prompt as the lift controller sees it in 0x3001."""

    sequence: int
    code: PromptCode
    wheels: tuple[str, ...]
    angle_deg: float
    text: str
    instruction: Instruction | None  # None for a redo offer (code RETRY_OFFERED)

    @property
    def wheel_mask(self) -> int:
        return wheel_mask(self.wheels)


class PromptTimeoutError(OperatorError):
    """The lift controller did not acknowledge a prompt within 0x3001 sub7 seconds."""

    code = "prompt-timeout"


class LiftControllerOperator:
    """The technician interface over the master device's 0x3001 (see the module docstring).

    Attaches itself to ``device`` as its prompt source. ``log`` (optional)
    gets one line per prompt and per answer. ``prompts`` lists every prompt
    published, in order.
    """

    def __init__(self, device: MasterDevice, *, log: IO[str] | None = None) -> None:
        self.device = device
        self.log = log
        self._cond = threading.Condition()
        self._sequence = 0
        self._current: Prompt | None = None
        self._acknowledged = 0
        self._retry: bool | None = None  # the answer to the open redo offer
        self.prompts: list[Prompt] = []
        self.last_message = ""
        device.attach_prompts(self)

    # -- Operator (the procedure's thread) ---------------------------------------------

    def perform(self, instruction: Instruction) -> None:
        """Publish the prompt and block until the lift controller acknowledges it (see the module docstring)."""
        self._check_abort(instruction)
        code = PROMPT_CODES.get(instruction.action)
        if code is None:  # a step the lift controller has no prompt code for (0x3001 sub1) yet
            raise OperatorError(f"the lift controller has no prompt for {instruction.action.value}",
                                hint="run that step with another operator")
        timeout_s = self.device.prompt_timeout_s  # read outside our lock: the device has its own
        with self._cond:
            self._sequence = self._sequence % 0xFFFF + 1
            prompt = Prompt(self._sequence, code, tuple(instruction.wheels),
                            float(instruction.angle_deg), instruction.text, instruction)
            self._current = prompt
            self.prompts.append(prompt)
        self._write_log(f"[lift controller] prompt {prompt.sequence}: {prompt.text}")
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        with self._cond:
            try:
                while self._acknowledged != prompt.sequence:
                    if self.device.abort_requested:
                        raise ProcedureAborted(f"aborted by the lift controller while waiting for: {prompt.text}")
                    left = None if deadline is None else deadline - time.monotonic()
                    if left is not None and left <= 0:
                        raise PromptTimeoutError(
                            f"prompt {prompt.sequence} ({prompt.text}) not acknowledged within {timeout_s:g} s",
                            hint="acknowledge with 0x3001 sub5, or set a longer timeout in 0x3001 sub7",
                        )
                    self._cond.wait(timeout=0.25 if left is None else min(left, 0.25))
            finally:
                if self._current is prompt:
                    self._current = None
        self._write_log(f"[lift controller] prompt {prompt.sequence} acknowledged")

    def offer_retry(self, error: ProcedureError, what: str) -> bool:
        """Publish a redo offer and wait for RETRY (True) or ABORT / the prompt timeout (False)."""
        if self.device.abort_requested:
            return False
        timeout_s = self.device.prompt_timeout_s
        with self._cond:
            self._sequence = self._sequence % 0xFFFF + 1
            wheels = (error.wheel,) if error.wheel in MASTER_WHEEL_SUB else ()
            prompt = Prompt(self._sequence, PromptCode.RETRY_OFFERED, wheels, 0.0,
                            RETRY_TEXT.format(error=error, what=what), None)
            self._current = prompt
            self._retry = None
            self.prompts.append(prompt)
        self._write_log(f"[lift controller] prompt {prompt.sequence}: {prompt.text}")
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        with self._cond:
            try:
                while self._retry is None and not self.device.abort_requested:
                    left = None if deadline is None else deadline - time.monotonic()
                    if left is not None and left <= 0:
                        break
                    self._cond.wait(timeout=0.25 if left is None else min(left, 0.25))
                redo = bool(self._retry)
            finally:
                if self._current is prompt:
                    self._current = None
                self._retry = None
        self._write_log(f"[lift controller] prompt {prompt.sequence}: {'RETRY' if redo else 'no retry'}")
        return redo

    def retry(self) -> None:
        """RETRY (0x3000 sub1 = 0x12) from the lift controller (``CommandRefused`` unless a redo is offered)."""
        with self._cond:
            p = self._current
            if p is None or p.code is not PromptCode.RETRY_OFFERED:
                raise CommandRefused("RETRY: no redo is offered (0x3001 sub1 is not 0x80)", SdoAbortCode.DEVICE_STATE)
            self._retry = True
            self._cond.notify_all()

    def inform(self, message: str) -> None:
        """Progress text (the device shows it in 0x3000 sub10); an abort asked for meanwhile ends the step here."""
        self.last_message = message
        if self.device.abort_requested:
            raise ProcedureAborted("aborted by the lift controller (0x3000 sub1 = 0x10)")

    def _check_abort(self, instruction: Instruction) -> None:
        if self.device.abort_requested:
            raise ProcedureAborted(f"aborted by the lift controller before: {instruction.text}")

    # -- PromptSource (the device, on the Notifier thread) ---------------------------------

    @property
    def pending(self) -> bool:
        return self._current is not None

    @property
    def current(self) -> Prompt | None:
        """The open prompt, or None."""
        return self._current

    def prompt_value(self, sub: int) -> int | float | str:
        p = self._current
        if sub == PromptSub.SEQUENCE:
            return self._sequence
        if sub == PromptSub.ACKNOWLEDGE:
            return self._acknowledged
        values: dict[PromptSub, int | float | str]
        if p is None:
            values = {PromptSub.CODE: int(PromptCode.NONE), PromptSub.WHEELS: 0, PromptSub.ANGLE: 0.0,
                      PromptSub.TEXT: _NO_PROMPT}
        else:
            values = {PromptSub.CODE: int(p.code), PromptSub.WHEELS: p.wheel_mask, PromptSub.ANGLE: p.angle_deg,
                      PromptSub.TEXT: p.text}
        return values[PromptSub(sub)]

    def acknowledge(self, sequence: int) -> None:
        """The lift controller completed prompt ``sequence`` (``CommandRefused`` unless it is the open one)."""
        with self._cond:
            p = self._current
            if p is None:
                raise CommandRefused(f"acknowledge {sequence}: no prompt is open", SdoAbortCode.DEVICE_STATE)
            if sequence != p.sequence:
                raise CommandRefused(f"acknowledge {sequence}: the open prompt is number {p.sequence}",
                                     SdoAbortCode.VALUE_RANGE)
            if p.code is PromptCode.RETRY_OFFERED:
                raise CommandRefused(f"acknowledge {sequence}: a redo is offered; answer RETRY (0x3000 sub1 = "
                                     "0x12) or ABORT (0x10)", SdoAbortCode.DEVICE_STATE)
            self._acknowledged = sequence
            self._current = None
            self._cond.notify_all()

    def abort(self) -> None:
        with self._cond:
            self._cond.notify_all()

    def _write_log(self, line: str) -> None:
        if self.log is not None:
            self.log.write(line + "\n")


class LiftControllerHeartbeat:
    """The master device's consumer of the lift controller's heartbeat (0x1016 sub5, CiA 301 semantics).

    Supervision starts with the first heartbeat heard (a PLC that boots later is not "lost"). When none
    came for ``timeout_ms`` the PLC is lost: a running command ends with 0x0204
    (``MasterDevice.fail_command``: at its next abort point, so a calibration is stored whole or not at
    all; the "measuring" bit goes), one log line and a ``plc-lost`` event; the master then waits for
    the next command. Its heartbeat back: ``plc-returned``. ``state`` is 0x3007 sub3. The heartbeat
    frame is taken on the Notifier thread (recorded only); a thread of its own checks the time.
    """

    def __init__(self, device: MasterDevice, node_id: int, timeout_ms: int) -> None:
        if not 1 <= node_id <= 127 or not 0 < timeout_ms <= 0xFFFF:
            raise ValueError(f"lift controller node id 1..127 and timeout 1..65535 ms, got {node_id}, {timeout_ms}")
        self.device = device
        self.node_id = node_id
        self.timeout_s = timeout_ms / 1000.0
        self.state = PlcState.NOT_HEARD
        self.losses = 0
        self._last: float | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="toecan-plc-heartbeat", daemon=True)
        self._cob = FunctionCode.HEARTBEAT + node_id

    def start(self) -> LiftControllerHeartbeat:
        self.device.master.network.subscribe(self._cob, self._on_heartbeat)
        self.device.plc_heartbeat = self
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        try:
            self.device.master.network.unsubscribe(self._cob, self._on_heartbeat)
        except (KeyError, ValueError):
            pass
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=2)

    def __enter__(self) -> LiftControllerHeartbeat:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) == 1:  # a heartbeat is one byte (CiA 301); anything else is no sign of life
            self._last = time.monotonic()

    def _run(self) -> None:
        tick = max(min(self.timeout_s / 10.0, 0.1), 0.01)
        master = self.device.master
        while not self._stop.wait(tick):
            last = self._last
            if last is None:
                continue
            silent = time.monotonic() - last
            if self.state is not PlcState.LOST and silent >= self.timeout_s:
                self.state = PlcState.LOST
                self.losses += 1
                ended = self.device.fail_command(LiftControllerLostError(
                    f"the lift controller (node {self.node_id}) is lost: no heartbeat for {silent:.2f} s",
                    hint="the command was ended safely; give it again once the lift controller is back"))
                master.emit(EventKind.PLC_LOST, f"lift controller (node {self.node_id}) heartbeat missing for "
                            f"{silent:.2f} s" + ("; the running command was ended (0x0204)" if ended else ""),
                            node=self.node_id, command_ended=ended)
            elif self.state is not PlcState.ALIVE and silent < self.timeout_s:
                back = self.state is PlcState.LOST
                self.state = PlcState.ALIVE
                if back:
                    master.emit(EventKind.PLC_RETURNED, f"lift controller (node {self.node_id}) heartbeat back",
                                node=self.node_id)
