"""What can go wrong in the master, each with a message that tells the technician what to do.

Every error carries ``code`` (a short stable identifier for programs, e.g. the
lift controller's prompt), ``wheel`` (or None) and ``hint`` (the action to
take). The message is ``"<wheel>: <what happened> — <hint>"``.
"""

from __future__ import annotations

from toecan.errors import ToecanError

__all__ = [
    "MasterError",
    "ConfigError",
    "NodeNotFoundError",
    "NodeLostError",
    "SdoError",
    "ProcedureError",
    "ProcedureAborted",
    "OperatorError",
    "SettleTimeoutError",
    "CaptureNotStillError",
    "PoseTableFullError",
    "TurnTooSmallError",
    "SensorMovedError",
    "PlatformNotLevelError",
    "NotCalibratedError",
    "StepOrderError",
    "MeasurementError",
    "ImuFaultError",
    "NotCentredError",
]


class MasterError(ToecanError, RuntimeError):
    """Base of the master's errors."""

    code = "master-error"

    def __init__(self, message: str, *, wheel: str | None = None, hint: str = "") -> None:
        self.wheel = wheel
        self.hint = hint
        self.detail = message
        text = f"{wheel}: {message}" if wheel else message
        if hint:
            text += f" — {hint}"
        super().__init__(text)


class ConfigError(MasterError, ValueError):
    """A bad configuration value (raised at construction, before any frame is sent)."""

    code = "config"


class NodeNotFoundError(MasterError):
    """An expected sensor did not answer (no boot-up, no SDO answer) in time."""

    code = "node-not-found"


class NodeLostError(MasterError):
    """A sensor's heartbeat stopped (or it rebooted) during a step."""

    code = "node-lost"


class BusLostError(MasterError):
    """The CAN bus went away (adapter unplugged, interface down, bus closed): nothing can be sent or received."""

    code = "bus-lost"


class LiftControllerLostError(MasterError):
    """The lift controller's heartbeat (0x1016 sub5) stopped while a command ran: the command was ended."""

    code = "plc-lost"


class NmtNotGrantedError(MasterError):
    """A managed master (0x1F80 bit 0 = 0) needed a sensor in an NMT state its NMT master did not set in time."""

    code = "nmt-not-granted"


class SdoError(MasterError):
    """An SDO transfer failed: aborted by the node (``abort_code`` and its CiA 301 text) or timed out."""

    code = "sdo"

    def __init__(
        self,
        message: str,
        *,
        wheel: str | None = None,
        index: int = 0,
        subindex: int = 0,
        abort_code: int | None = None,
        hint: str = "",
    ) -> None:
        self.index = index
        self.subindex = subindex
        self.abort_code = abort_code
        super().__init__(message, wheel=wheel, hint=hint)


class ProcedureError(MasterError):
    """A procedure step could not be completed; nothing of that step was stored."""

    code = "procedure"


class ProcedureAborted(ProcedureError):
    """The technician (or the lift controller) aborted the procedure."""

    code = "aborted"


class OperatorError(ProcedureError):
    """The technician interface could not carry out an instruction (e.g. a simulated action refused)."""

    code = "operator"


class SettleTimeoutError(ProcedureError):
    """A sensor did not come to rest (or its window did not fill) within the step's time limit."""

    code = "not-still"


class CaptureNotStillError(ProcedureError):
    """Every attempt of a pose capture ended with the sensor not still (state 0x81)."""

    code = "capture-not-still"


class PoseTableFullError(ProcedureError):
    """The sensor's pose table (8 poses) is full (state 0x82), or a plan needs more poses than it holds."""

    code = "pose-table-full"


class TurnTooSmallError(ProcedureError):
    """A calibration turn was missing or too small to determine the z-axis."""

    code = "turn-too-small"


class SensorMovedError(ProcedureError):
    """A pose does not fit the common-axis model: the sensor slid, was lifted, or the platform is not flat."""

    code = "sensor-moved"


class PlatformNotLevelError(ProcedureError):
    """The calibration platform's normal is too far from the vertical (accelerometer vs fitted z-axis)."""

    code = "platform-not-level"


class NotCalibratedError(ProcedureError):
    """A sensor has no valid z-axis calibration (0x2200 sub8 = 0) and none was run."""

    code = "not-calibrated"


class StepOrderError(ProcedureError):
    """A step was called before the step it needs (e.g. mount before zero)."""

    code = "step-order"


class MeasurementError(ProcedureError):
    """No valid measurement in time: some wheels stayed invalid (the message names them and why)."""

    code = "measurement"


class ImuFaultError(ProcedureError):
    """A sensor's status says IMU fault (bit 3) during a step: nothing it sends can be used until it clears."""

    code = "imu-fault"


class NotCentredError(ProcedureError):
    """The steering sweep did not come back to its centre pose (the front wheels' heading differs)."""

    code = "not-centred"
