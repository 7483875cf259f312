"""The technician as an interface: the procedure says what to do, an operator gets it done.

The same procedure runs against three kinds of operator:

- ``TerminalOperator``: prints the instruction for a person and waits for
  Enter ('q' + Enter aborts);
- the lift controller over CANopen (``toecan.master.liftcontroller``, built on
  the master's own object dictionary);
- ``SimOperator``: plays the technician in simulation by writing the
  simulated sensors' 0x5F00 objects by SDO and waiting until the motion is
  done.

An instruction names an action, the wheels (sensors) it applies to and its
angle; ``perform`` returns when it is done and raises ``ProcedureAborted``
when the technician gives up. ``inform`` passes progress text.

A technician's slip need not end the job: after a recoverable error (a turn
too small, a sensor moved, a capture not still, not at rest in time) the
procedure calls the operator's optional ``offer_retry(error, what)``; True
redoes ``what`` (that pose, that wait, that sensor's calibration) and keeps
what is done, False ends the step with the error as before. An operator
without the method never retries. Aborting stays one answer away.
"""

from __future__ import annotations

import enum
import sys
import time
from dataclasses import dataclass
from typing import IO, Protocol, runtime_checkable

from toecan.intrinsic import support_name
from toecan.protocol import SimAction, SimActionState, SimActionSub, SimObject, SimSupportSub

from .errors import OperatorError, ProcedureAborted, ProcedureError

__all__ = ["Action", "Instruction", "Operator", "RetryOffer", "SdoAccess", "TerminalOperator", "SimOperator"]


class Action(str, enum.Enum):
    """What the technician is asked to do with the named sensors."""

    PLACE_ON_PLATFORM = "place-on-platform"  # lay the sensor flat on the calibration platform, x forward
    TURN = "turn"  # turn it on the platform by angle_deg (+ = counter-clockwise seen from above)
    PLACE_IN_FIXTURE = "place-in-fixture"  # put it in the zeroing fixture (x parallel to the runway)
    MOUNT = "mount"  # clamp it on its wheel, pendulum head hanging free
    ROLL_WHEEL = "roll-wheel"  # roll the vehicle so the wheels turn by angle_deg (runout)
    TIP = "tip"  # intrinsic calibration: tip it over on the platform onto support_deg (a face or a 45° wedge)


_TEXT = {
    Action.PLACE_ON_PLATFORM: "Lay sensor(s) {w} flat on the calibration platform, x-axis forward, and let go",
    Action.TURN: "Turn sensor(s) {w} on the platform by {a:+.0f}° ({d}) about the platform normal, and let go",
    Action.PLACE_IN_FIXTURE: "Put sensor(s) {w} in the zeroing fixture and let go",
    Action.MOUNT: "Clamp sensor(s) {w} on their wheels, pendulum heads hanging free",
    Action.ROLL_WHEEL: "Roll the vehicle so that the wheels turn by {a:.0f}°, then let it rest",
    Action.TIP: "Tip sensor(s) {w} over on the platform onto {s}, and let go",
}


@dataclass(frozen=True)
class Instruction:
    """One thing to do: ``action`` on the sensors of ``wheels``, with ``angle_deg`` where it applies.

    ``step`` names the procedure step ("calibrate", "zero", …) and ``index``
    counts instructions within it, so scripted operators (tests) can act on
    a particular one. ``support_deg`` (TIP): what the housing is to rest on,
    its rotation vector in degrees from lying on its base
    (``toecan.sim.motion.PlatformPlace.support_rotvec_deg``); the text names the face.
    """

    action: Action
    wheels: tuple[str, ...]
    angle_deg: float = 0.0
    step: str = ""
    index: int = 0
    support_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def text(self) -> str:
        direction = "counter-clockwise" if self.angle_deg > 0 else "clockwise"
        face = support_name(self.support_deg) if self.action is Action.TIP else ""
        return _TEXT[self.action].format(w=", ".join(self.wheels), a=self.angle_deg, d=direction, s=face)


@runtime_checkable
class Operator(Protocol):
    """The technician interface every procedure step talks to."""

    def perform(self, instruction: Instruction) -> None:
        """Get ``instruction`` done; return when the sensors have been let go. ``ProcedureAborted`` to give up."""
        ...

    def inform(self, message: str) -> None:
        """Progress text for the technician (no answer expected)."""
        ...


@runtime_checkable
class RetryOffer(Protocol):
    """An operator that can redo after a recoverable slip (see the module docstring)."""

    def offer_retry(self, error: ProcedureError, what: str) -> bool:
        """True: redo ``what`` (what is done is kept); False: end the step with ``error``."""
        ...


class SdoAccess(Protocol):
    """What ``SimOperator`` needs from the master: SDO to a wheel's node, serialised per node."""

    def sdo_read(self, wheel: str, index: int, subindex: int, fmt: str) -> int | float: ...

    def sdo_write(self, wheel: str, index: int, subindex: int, fmt: str, value: int | float) -> None: ...


class TerminalOperator:
    """A person at a terminal: each instruction is printed, Enter confirms, 'q' aborts."""

    def __init__(self, input: IO[str] | None = None, output: IO[str] | None = None) -> None:
        self.input = input if input is not None else sys.stdin
        self.output = output if output is not None else sys.stdout

    def perform(self, instruction: Instruction) -> None:
        self.output.write(f"\n>>> {instruction.text}.\n    Press Enter when done (q + Enter aborts): ")
        self.output.flush()
        answer = self.input.readline()
        if answer == "":
            raise ProcedureAborted("the terminal closed (end of input)", hint="run the procedure again")
        if answer.strip().lower() in ("q", "quit", "abort"):
            raise ProcedureAborted("aborted by the technician")

    def inform(self, message: str) -> None:
        self.output.write(f"    {message}\n")
        self.output.flush()

    def offer_retry(self, error: ProcedureError, what: str) -> bool:
        """Ask at the terminal: Enter redoes ``what``, q + Enter (or end of input) ends the step with ``error``."""
        self.output.write(f"\n!!! {error}\n    Press Enter to redo {what} (what is done is kept), q + Enter aborts: ")
        self.output.flush()
        answer = self.input.readline()
        return answer != "" and answer.strip().lower() not in ("q", "quit", "abort")


_SIM_ACTION = {
    Action.PLACE_ON_PLATFORM: SimAction.PLACE_ON_PLATFORM,
    Action.TURN: SimAction.TURN,
    Action.PLACE_IN_FIXTURE: SimAction.PLACE_IN_FIXTURE,
    Action.MOUNT: SimAction.MOUNT,
    Action.ROLL_WHEEL: SimAction.ROLL_WHEEL,
    Action.TIP: SimAction.TIP,
}


class SimOperator:
    """Plays the technician on simulated sensors (eds/toe_sensor_sim.eds, 0x5F00).

    For each instruction it writes the parameters (angle, motion duration,
    wobble) and then the action code to every named sensor, so their motions
    run together, and polls the action state (sub4) until all are idle. An
    action state ≥ 0x80 (not possible here, bad parameter) raises
    ``OperatorError``. ``wobble_deg`` is left on the sensor after each turn
    (tests set it to make a sensor "move"); durations are simulated motion
    times in seconds. ``retries``: how many redo offers after a recoverable
    slip it accepts in all (default 0: the slip ends the step, as tests of
    each error expect; the demo and ``toecan master --operator sim`` allow
    2); ``retried`` lists the ``what`` of each accepted one.
    """

    def __init__(
        self,
        sdo: SdoAccess,
        *,
        turn_s: float = 1.0,
        transfer_s: float = 1.5,
        mount_s: float = 2.0,
        roll_s: float = 2.0,
        tip_s: float = 1.5,
        wobble_deg: float = 0.0,
        poll_s: float = 0.05,
        timeout_margin_s: float = 10.0,
        log: IO[str] | None = None,
        retries: int = 0,
    ) -> None:
        self.sdo = sdo
        self.turn_s = turn_s
        self.transfer_s = transfer_s
        self.mount_s = mount_s
        self.roll_s = roll_s
        self.tip_s = tip_s
        self.wobble_deg = wobble_deg
        self.poll_s = poll_s
        self.timeout_margin_s = timeout_margin_s
        self.log = log
        self.performed: list[Instruction] = []
        if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
            raise ValueError(f"retries must be a non-negative integer, got {retries!r}")
        self.retries = retries
        self.retried: list[str] = []

    def _duration(self, action: Action) -> float:
        return {
            Action.TURN: self.turn_s,
            Action.PLACE_ON_PLATFORM: self.transfer_s,
            Action.PLACE_IN_FIXTURE: self.transfer_s,
            Action.MOUNT: self.mount_s,
            Action.ROLL_WHEEL: self.roll_s,
            Action.TIP: self.tip_s,
        }[action]

    def perform(self, instruction: Instruction) -> None:
        duration = self._duration(instruction.action)
        code = _SIM_ACTION[instruction.action]
        wobble = self.wobble_deg if instruction.action is Action.TURN else 0.0
        for wheel in instruction.wheels:
            self.sdo.sdo_write(wheel, SimObject.ACTION, SimActionSub.ANGLE, "f", float(instruction.angle_deg))
            self.sdo.sdo_write(wheel, SimObject.ACTION, SimActionSub.DURATION, "f", float(duration))
            self.sdo.sdo_write(wheel, SimObject.ACTION, SimActionSub.WOBBLE, "f", float(wobble))
            if instruction.action is Action.TIP:
                for sub, v in zip(SimSupportSub, instruction.support_deg):
                    self.sdo.sdo_write(wheel, SimObject.SUPPORT, sub, "f", float(v))
        for wheel in instruction.wheels:
            self.sdo.sdo_write(wheel, SimObject.ACTION, SimActionSub.ACTION, "B", int(code))
        deadline = time.monotonic() + duration + self.timeout_margin_s
        pending = list(instruction.wheels)
        while pending:
            for wheel in list(pending):
                state = int(self.sdo.sdo_read(wheel, SimObject.ACTION, SimActionSub.STATE, "B"))
                if state == SimActionState.IDLE:
                    pending.remove(wheel)
                elif state >= 0x80:
                    what = {0x80: "not possible where the sensor is", 0x81: "bad parameter"}.get(state, "error")
                    raise OperatorError(
                        f"simulated action {instruction.action.value} refused: state 0x{state:02X} ({what})",
                        wheel=wheel,
                        hint="check the order of the procedure steps",
                    )
            if not pending:
                break
            if time.monotonic() > deadline:
                raise OperatorError(
                    f"simulated action {instruction.action.value} still running after "
                    f"{duration + self.timeout_margin_s:g} s",
                    wheel=pending[0],
                )
            time.sleep(self.poll_s)
        self.performed.append(instruction)
        if self.log is not None:
            self.log.write(f"    [sim technician] {instruction.text}: done\n")

    def inform(self, message: str) -> None:
        if self.log is not None:
            self.log.write(f"    {message}\n")

    def offer_retry(self, error: ProcedureError, what: str) -> bool:
        """Redo while fewer than ``retries`` redos were accepted (a simulated technician tries again)."""
        if len(self.retried) >= self.retries:
            return False
        self.retried.append(what)
        if self.log is not None:
            self.log.write(f"    [sim technician] {error}: redoing {what}\n")
        return True
