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
import math
import sys
import time
from dataclasses import dataclass
from typing import IO, Protocol, runtime_checkable

from toecan.intrinsic import support_name
from toecan.protocol import (
    MASTER_WHEEL_SUB,
    SimAction,
    SimActionState,
    SimActionSub,
    SimObject,
    SimSupportSub,
    SteeringSub,
)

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
    # the caster sweep (toecan.master.caster)
    LOCK_BRAKE = "lock-brake"  # the brake pedal depressor: the wheels must not roll while they steer
    LOCK_HEADS = "lock-heads"  # lock the sensor heads to their clamps (the head follows the knuckle)
    STEER = "steer"  # turn the steering until the wheel of ``wheels`` is at angle_deg (+ = left), live-guided
    UNLOCK_HEADS = "unlock-heads"  # the heads free again (pendulum)
    ADJUST_TOE = "adjust-toe"  # turn one wheel's tie rod until its live toe is in the band (angle_deg: the change to go)


_TEXT = {
    Action.PLACE_ON_PLATFORM: "Lay sensor(s) {w} flat on the calibration platform, x-axis forward, and let go",
    Action.TURN: "Turn sensor(s) {w} on the platform by {a:+.0f}° ({d}) about the platform normal, and let go",
    Action.PLACE_IN_FIXTURE: "Put sensor(s) {w} in the zeroing fixture and let go",
    Action.MOUNT: "Clamp sensor(s) {w} on their wheels, pendulum heads hanging free",
    Action.ROLL_WHEEL: "Roll the vehicle so that the wheels turn by {a:.0f}°, then let it rest",
    Action.TIP: "Tip sensor(s) {w} over on the platform onto {s}, and let go",
    Action.LOCK_BRAKE: "Lock the brakes with the pedal depressor",
    Action.LOCK_HEADS: "Lock sensor head(s) {w} to their clamps",
    Action.STEER: "Turn the steering until {w} is at {a:.0f}° to the {d} (stop when told), and let go",
    Action.UNLOCK_HEADS: "Unlock sensor head(s) {w} (pendulum free again)",
    Action.ADJUST_TOE: "Turn {w}'s tie rod until the live toe is in the green band ({band}), about {a:+.2f}° "
                       "to go, then let go",
}


@dataclass(frozen=True)
class Instruction:
    """One thing to do: ``action`` on the sensors of ``wheels``, with ``angle_deg`` where it applies.

    ``step`` names the procedure step ("calibrate", "zero", …) and ``index``
    counts instructions within it, so scripted operators (tests) can act on
    a particular one. ``support_deg`` (TIP): what the housing is to rest on,
    its rotation vector in degrees from lying on its base
    (``toecan.sim.motion.PlatformPlace.support_rotvec_deg``); the text names the face.
    ``ADJUST_TOE``: ``angle_deg`` is the toe change (toe-in
    +) from the live reading to ``target_deg``, the middle of the green band
    ``target_deg ± tolerance_deg`` (the technician watches the live toe, a
    simulated one turns by ``angle_deg``).
    """

    action: Action
    wheels: tuple[str, ...]
    angle_deg: float = 0.0
    step: str = ""
    index: int = 0
    support_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    target_deg: float = math.nan
    tolerance_deg: float = math.nan

    @property
    def text(self) -> str:
        if self.action is Action.STEER:
            if self.angle_deg == 0:
                return "Turn the steering back to straight ahead (stop when told), and let go"
            return _TEXT[self.action].format(w=", ".join(self.wheels), a=abs(self.angle_deg),
                                             d="left" if self.angle_deg > 0 else "right")
        direction = "counter-clockwise" if self.angle_deg > 0 else "clockwise"
        face = support_name(self.support_deg) if self.action is Action.TIP else ""
        if math.isfinite(self.target_deg) and math.isfinite(self.tolerance_deg):
            band = f"{self.target_deg:+.2f}° ± {self.tolerance_deg:.2f}°"
        else:
            band = "the specification"
        return _TEXT[self.action].format(w=", ".join(self.wheels), a=self.angle_deg, d=direction, s=face, band=band)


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

    def steer_feedback(self, text: str, at_target: bool) -> None:
        """The caster sweep's live steer angle while the technician turns; "STOP" once at the target."""
        self.output.write(f"    {'STOP: ' if at_target else ''}{text}\n")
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
    Action.STEER: SimAction.STEER,
    Action.LOCK_HEADS: SimAction.LOCK_HEAD,
    Action.UNLOCK_HEADS: SimAction.UNLOCK_HEAD,
    Action.ADJUST_TOE: SimAction.ADJUST_TOE,
}
#: What the simulated technician needs not do: the simulated wheels do not roll (the brakes are "locked").
_SIM_NOTHING = frozenset({Action.LOCK_BRAKE})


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
    ``adjust_deg_per_min``: how fast the simulated technician turns a tie rod
    (``ADJUST_TOE``: the toe changes by the instruction's ``angle_deg`` at this
    steady rate, at least 0.5 s, at most the 60 s 0x5F00 sub3 allows).

    The caster sweep: a steering turn (``Action.STEER``: "until FL is at
    +10°") goes to both front sensors with the named wheel in 0x5F06 sub5
    (the simulator's Ackermann linkage steers the other); ``steer_s`` its
    duration; ``steer_short_deg`` stops each turn that much short of its
    target, ``centre_miss_deg`` the return that far from straight ahead
    (tests make the technician slip with them). Locking the brakes needs
    nothing (simulated wheels do not roll); the heads lock and unlock in
    ``head_s``.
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
        steer_s: float = 1.0,
        head_s: float = 0.5,
        steer_short_deg: float = 0.0,
        centre_miss_deg: float = 0.0,
        adjust_deg_per_min: float = 6.0,
    ) -> None:
        if not (math.isfinite(adjust_deg_per_min) and adjust_deg_per_min > 0):
            raise ValueError(f"adjust_deg_per_min must be positive, got {adjust_deg_per_min!r}")
        self.adjust_deg_per_min = float(adjust_deg_per_min)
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
        self.steer_s = steer_s
        self.head_s = head_s
        self.steer_short_deg = steer_short_deg
        self.centre_miss_deg = centre_miss_deg

    def _duration(self, action: Action, angle_deg: float = 0.0) -> float:
        if action is Action.ADJUST_TOE:
            return min(max(abs(angle_deg) / self.adjust_deg_per_min * 60.0, 0.5), 60.0)
        return {
            Action.TURN: self.turn_s,
            Action.PLACE_ON_PLATFORM: self.transfer_s,
            Action.PLACE_IN_FIXTURE: self.transfer_s,
            Action.MOUNT: self.mount_s,
            Action.ROLL_WHEEL: self.roll_s,
            Action.TIP: self.tip_s,
            Action.STEER: self.steer_s,
            Action.LOCK_HEADS: self.head_s,
            Action.UNLOCK_HEADS: self.head_s,
        }[action]

    def perform(self, instruction: Instruction) -> None:
        if instruction.action in _SIM_NOTHING:
            self._done(instruction)
            return
        duration = self._duration(instruction.action, instruction.angle_deg)
        code = _SIM_ACTION[instruction.action]
        wobble = self.wobble_deg if instruction.action is Action.TURN else 0.0
        wheels, angle = tuple(instruction.wheels), float(instruction.angle_deg)
        if instruction.action is Action.STEER:  # one steering wheel: both front sensors move, the named one leads
            named = wheels[0]
            if angle:
                angle -= self.steer_short_deg if angle > 0 else -self.steer_short_deg
            else:
                angle = self.centre_miss_deg
            wheels = ("FL", "FR")
            for wheel in wheels:
                self.sdo.sdo_write(wheel, SimObject.STEERING, SteeringSub.STEERED_WHEEL, "B",
                                   MASTER_WHEEL_SUB[named])
        for wheel in wheels:
            self.sdo.sdo_write(wheel, SimObject.ACTION, SimActionSub.ANGLE, "f", angle)
            self.sdo.sdo_write(wheel, SimObject.ACTION, SimActionSub.DURATION, "f", float(duration))
            self.sdo.sdo_write(wheel, SimObject.ACTION, SimActionSub.WOBBLE, "f", float(wobble))
            if instruction.action is Action.TIP:
                for sub, v in zip(SimSupportSub, instruction.support_deg):
                    self.sdo.sdo_write(wheel, SimObject.SUPPORT, sub, "f", float(v))
        for wheel in wheels:
            self.sdo.sdo_write(wheel, SimObject.ACTION, SimActionSub.ACTION, "B", int(code))
        deadline = time.monotonic() + duration + self.timeout_margin_s
        pending = list(wheels)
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
        self._done(instruction)

    def _done(self, instruction: Instruction) -> None:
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
