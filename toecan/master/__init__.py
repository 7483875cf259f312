"""The alignment master: NMT, SYNC, heartbeat, the procedure, live readings — the API integrators embed.

Usage::

    from toecan.master import AlignmentMaster, MasterConfig, SimOperator
    with AlignmentMaster.open("socketcan", "can0", config=MasterConfig()) as master:
        master.operator = TerminalOperator()          # or SimOperator(master), or the lift controller
        result = master.run_procedure()               # calibrate (if needed), zero, mount, runout, measure
        for reading in master.readings():             # live: toe, total toe, thrust, camber …
            print(reading.result.total_toe_deg["front"])

Data flows one way: frames → decoded samples → estimators → readings → output.

Modules (one concept each): ``supervision`` (the remote sensors: boot-up →
configure → start, heartbeat consumer, NMT, SDO per node), ``sync`` (SYNC
producer), ``ingest`` (frames → samples → sample sets per SYNC epoch,
counters), ``readings`` (estimators → ``LiveReading`` stream),
``procedure`` (the steps), ``context`` (the master's services the steps
use), ``operator`` (the technician interface), ``core``
(``AlignmentMaster``), ``config``, ``events``, ``errors``, ``stream``.
The master as a CANopen device of its own (node 0x10, result PDOs, the lift
controller's procedure objects) lives in ``device`` and ``liftcontroller``.

Threads:

- python-can's Notifier thread (shared with canopen: one Notifier per bus)
  runs ``Ingest.on_message_received`` and canopen's SDO/NMT callbacks. It
  decodes, groups and enqueues; it never blocks, never makes SDO requests and
  never lets an exception escape.
- ``toecan-master-readings`` owns every estimator: it consumes sample sets,
  runs the procedure's estimator requests (``ReadingsEngine.call``) and
  publishes live readings to callbacks and iterators.
- ``toecan-master-nodes`` handles boot-ups: it configures and starts nodes by
  SDO; ``toecan-master-heartbeat`` marks a node lost the moment its heartbeat
  has been missing for ``lost_after_periods`` periods.
- SYNC comes from the kernel's broadcast manager on SocketCAN, from
  python-can's sending thread elsewhere.
- Procedure steps run in the caller's thread. SDO transfers to one node are
  serialised by that node's lock (operator, procedure and node manager share
  it); different nodes proceed in parallel.
"""

from .config import CalibrationPlan, MasterConfig
from .core import AlignmentMaster, MasterStats, NodeInfo
from .device import MasterDevice
from .errors import (
    CaptureNotStillError,
    ConfigError,
    ImuFaultError,
    MasterError,
    MeasurementError,
    NodeLostError,
    NodeNotFoundError,
    NotCalibratedError,
    OperatorError,
    PlatformNotLevelError,
    PoseTableFullError,
    ProcedureAborted,
    ProcedureError,
    SdoError,
    SensorMovedError,
    SettleTimeoutError,
    StepOrderError,
    TurnTooSmallError,
)
from .events import EventKind, MasterEvent
from .ingest import IngestStats, Sample, SampleSet
from .liftcontroller import LiftControllerOperator, PromptTimeoutError
from .operator import Action, Instruction, Operator, SimOperator, TerminalOperator
from .intrinsicstep import IntrinsicCoverageError, IntrinsicFitError, IntrinsicPlan, IntrinsicResult
from .procedure import CalibrationResult, PoseRecord, ProcedureResult, RunoutResult, ZeroResult
from .readings import LiveReading, WheelLive
from .stream import Stream, Subscription

__all__ = [
    "AlignmentMaster",
    "MasterDevice",
    "LiftControllerOperator",
    "PromptTimeoutError",
    "MasterConfig",
    "CalibrationPlan",
    "MasterStats",
    "NodeInfo",
    "EventKind",
    "MasterEvent",
    "Sample",
    "SampleSet",
    "IngestStats",
    "LiveReading",
    "WheelLive",
    "Action",
    "Instruction",
    "Operator",
    "SimOperator",
    "TerminalOperator",
    "CalibrationResult",
    "IntrinsicPlan",
    "IntrinsicResult",
    "IntrinsicCoverageError",
    "IntrinsicFitError",
    "PoseRecord",
    "ZeroResult",
    "RunoutResult",
    "ProcedureResult",
    "Stream",
    "Subscription",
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
]
