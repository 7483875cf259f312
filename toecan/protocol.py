"""The v1 protocol contract, read from the EDS and DBC files (the single source of truth).

The object dictionaries come from ``eds/`` and the frame layouts from
``dbc/toecan.dbc``; this module only names what the rest of toecan uses
(indices, sub-indices, bits, codes) and compiles fast PDO codecs from the DBC.
Tests check every constant here against the files.
"""

from __future__ import annotations

import enum
import functools
import struct
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:  # imported lazily: loading cantools/canopen costs ~0.3 s
    import canopen
    import cantools.database

__all__ = [
    "data_path",
    "SENSOR_EDS",
    "SENSOR_SIM_EDS",
    "MASTER_EDS",
    "DBC_FILE",
    "sensor_od",
    "master_od",
    "dbc",
    "WHEELS",
    "DEFAULT_NODE_IDS",
    "NODE_WHEELS",
    "MASTER_NODE_ID",
    "BITRATE",
    "EULER_DEG_PER_LSB",
    "ACCEL_G_PER_LSB",
    "POSE_DEG_PER_LSB",
    "STATIONARITY_DEG_PER_LSB",
    "RESULT_DEG_PER_LSB",
    "NOT_AVAILABLE",
    "NOT_AVAILABLE_DEG",
    "NUM_POSES",
    "STORE_SIGNATURE",
    "RESTORE_SIGNATURE",
    "StdObject",
    "SensorObject",
    "MasterObject",
    "SimObject",
    "EulerSub",
    "AccelSub",
    "CalibrationSub",
    "PoseSub",
    "CalResultSub",
    "MasterTotalsSub",
    "MASTER_WHEEL_SUB",
    "UncertaintySub",
    "ProcedureSub",
    "PromptSub",
    "BusStatisticsSub",
    "ServiceSub",
    "BusState",
    "PlcState",
    "SimActionSub",
    "WheelTruthSub",
    "TrueMisalignmentSub",
    "PlatformSub",
    "pose_index",
    "StatusFlag",
    "ValidityFlag",
    "WheelStatusFlag",
    "ProcedureCommand",
    "ProcedureState",
    "ProcedureStep",
    "PromptCode",
    "MasterErrorCode",
    "CalibrationCommand",
    "CalibrationState",
    "SimAction",
    "SimActionState",
    "Placement",
    "NmtCommand",
    "NmtState",
    "SdoAbortCode",
    "SDO_ABORT_TEXT",
    "sdo_abort_text",
    "EmcyCode",
    "EMCY_CODE_TEXT",
    "EMCY_CLASSES",
    "emcy_class",
    "ErrorRegister",
    "COB_NMT",
    "COB_SYNC",
    "COB_TIME",
    "FunctionCode",
    "Service",
    "classify_cob_id",
    "cob_id",
    "tpdo_cob_id",
    "tpdo_mapping",
    "PdoCodec",
    "PdoLengthError",
    "sensor_codecs",
    "master_codecs",
]


# --------------------------------------------------------------------- files
def _data_root() -> Path:
    here = Path(__file__).resolve().parent
    packaged = here / "_data"  # an installed wheel carries dbc/ and eds/ here
    if packaged.is_dir():
        return packaged
    return here.parent  # a source checkout or an editable install


def data_path(relative: str) -> Path:
    """Path of a protocol file, e.g. ``data_path("eds/toe_sensor.eds")``.

    Works from a source checkout, an editable install and an installed wheel.
    """
    path = _data_root() / relative
    if not path.exists():
        raise FileNotFoundError(f"toecan protocol file {relative!r} not found (looked in {path.parent})")
    return path


SENSOR_EDS = "eds/toe_sensor.eds"
SENSOR_SIM_EDS = "eds/toe_sensor_sim.eds"
MASTER_EDS = "eds/toe_master.eds"
DBC_FILE = "dbc/toecan.dbc"


def _check_node_id(node_id: int) -> int:
    if isinstance(node_id, bool) or not isinstance(node_id, int) or not 1 <= node_id <= 127:
        raise ValueError(f"CANopen node id must be an integer 1..127, got {node_id!r}")
    return node_id


def sensor_od(node_id: int, simulated: bool = False) -> canopen.ObjectDictionary:
    """A fresh object dictionary of a wheel sensor (the simulated one has 0x5F00–0x5FFF too).

    Fresh on every call: canopen nodes keep state in their dictionary objects.
    """
    import canopen

    return canopen.import_od(str(data_path(SENSOR_SIM_EDS if simulated else SENSOR_EDS)), _check_node_id(node_id))


def master_od(node_id: int = 0x10) -> canopen.ObjectDictionary:
    """A fresh object dictionary of the alignment master."""
    import canopen

    return canopen.import_od(str(data_path(MASTER_EDS)), _check_node_id(node_id))


@functools.lru_cache(maxsize=1)
def dbc() -> cantools.database.can.Database:
    """The project DBC, loaded once in strict mode (treat it as read-only)."""
    import cantools

    return cantools.database.load_file(str(data_path(DBC_FILE)), strict=True)


# --------------------------------------------------------------------- nodes
WHEELS: tuple[str, ...] = ("FL", "FR", "RL", "RR")
DEFAULT_NODE_IDS: dict[str, int] = {"FL": 1, "FR": 2, "RL": 3, "RR": 4}
NODE_WHEELS: dict[int, str] = {v: k for k, v in DEFAULT_NODE_IDS.items()}
MASTER_NODE_ID = 0x10
BITRATE = 500_000  # bit/s on a real bus; irrelevant on vcan

# ------------------------------------------------------------------- scaling
EULER_DEG_PER_LSB = 180 / 32768  # 0x2000: INTEGER16 Euler angles
ACCEL_G_PER_LSB = 16 / 32768  # 0x2001: INTEGER16 acceleration
POSE_DEG_PER_LSB = 1e-4  # 0x2110..0x2117: INTEGER32/UNSIGNED32 pose angles
STATIONARITY_DEG_PER_LSB = 1e-3  # 0x2100 sub5
RESULT_DEG_PER_LSB = 1e-3  # master results 0x2000..0x2002, 0x2010, 0x2011
NOT_AVAILABLE = -32768  # INTEGER16 master result "not available" (0x8000)
NOT_AVAILABLE_DEG = NOT_AVAILABLE * RESULT_DEG_PER_LSB  # what a decoded "not available" result reads: -32.768
NUM_POSES = 8

STORE_SIGNATURE = 0x65766173  # "save" little-endian, written to 0x1010 sub1
RESTORE_SIGNATURE = 0x64616F6C  # "load" little-endian, written to 0x1011 sub1


# ----------------------------------------------------------- object indices
class StdObject(enum.IntEnum):
    """CiA 301 communication-profile objects used by toecan devices."""

    DEVICE_TYPE = 0x1000
    ERROR_REGISTER = 0x1001
    ERROR_FIELD = 0x1003
    COB_ID_SYNC = 0x1005
    COMM_CYCLE_PERIOD = 0x1006  # master only
    DEVICE_NAME = 0x1008
    HARDWARE_VERSION = 0x1009
    SOFTWARE_VERSION = 0x100A
    STORE_PARAMETERS = 0x1010  # sensor only
    RESTORE_DEFAULTS = 0x1011  # sensor only
    COB_ID_EMCY = 0x1014
    CONSUMER_HEARTBEAT = 0x1016  # master only
    PRODUCER_HEARTBEAT = 0x1017
    IDENTITY = 0x1018
    SDO_SERVER = 0x1200
    TPDO1_COMM = 0x1800
    TPDO2_COMM = 0x1801
    TPDO3_COMM = 0x1802  # master only
    TPDO1_MAPPING = 0x1A00
    TPDO2_MAPPING = 0x1A01
    TPDO3_MAPPING = 0x1A02  # master only
    NMT_STARTUP = 0x1F80  # master only (CiA 302-2): bit 0 = 1 NMT master, 0 managed device


class SensorObject(enum.IntEnum):
    """Manufacturer objects of the wheel sensor (eds/toe_sensor.eds)."""

    EULER = 0x2000
    ACCEL = 0x2001
    STATUS = 0x2002
    COUNTER = 0x2003
    CALIBRATION = 0x2100
    POSE_0 = 0x2110  # .. 0x2117, see pose_index()
    CAL_RESULT = 0x2200


class MasterObject(enum.IntEnum):
    """Result and procedure-control objects of the alignment master (eds/toe_master.eds).

    Reserved: 0x2012..0x201F further results, 0x3008..0x30FF further procedure objects.
    """

    TOE = 0x2000
    CAMBER = 0x2001
    TOTALS = 0x2002
    VALIDITY = 0x2003
    RESULT_COUNTER = 0x2004
    UNCERTAINTY = 0x2010
    FRONT_TOE_THRUST = 0x2011
    PROCEDURE = 0x3000
    PROMPT = 0x3001
    WHEEL_STATUS = 0x3002  # sub = MASTER_WHEEL_SUB[wheel], WheelStatusFlag
    WHEEL_NMT_STATE = 0x3003  # sub = MASTER_WHEEL_SUB[wheel]
    WHEEL_LOST_FRAMES = 0x3004  # sub = MASTER_WHEEL_SUB[wheel]
    WHEEL_MALFORMED = 0x3005  # sub = MASTER_WHEEL_SUB[wheel]
    BUS_STATISTICS = 0x3006
    SERVICE = 0x3007  # ServiceSub: bus state, reconnections, lift controller, NMT requests


class SimObject(enum.IntEnum):
    """Simulation-only objects of the simulated sensor (eds/toe_sensor_sim.eds, 0x5F00–0x5FFF)."""

    ACTION = 0x5F00
    WHEEL_TRUTH = 0x5F01
    TRUE_MISALIGNMENT = 0x5F02
    PLATFORM = 0x5F03


class EulerSub(enum.IntEnum):
    YAW = 1
    PITCH = 2
    ROLL = 3


class AccelSub(enum.IntEnum):
    X = 1
    Y = 2
    Z = 3


class CalibrationSub(enum.IntEnum):
    """Sub-indices of 0x2100."""

    COMMAND = 1
    STATE = 2
    POSE_COUNT = 3
    SAMPLES_PER_CAPTURE = 4
    STATIONARITY_LIMIT = 5  # 0.001 deg


class PoseSub(enum.IntEnum):
    """Sub-indices of a captured pose 0x2110 + n."""

    YAW = 1  # 1e-4 deg
    PITCH = 2
    ROLL = 3
    STD_DEV = 4  # 1e-4 deg
    SAMPLES = 5


class CalResultSub(enum.IntEnum):
    """Sub-indices of 0x2200: housing axes k (z) and i_S (x) in gyro coordinates G."""

    Z_X = 1
    Z_Y = 2
    Z_Z = 3
    X_X = 4
    X_Y = 5
    X_Z = 6
    UNCERTAINTY = 7  # deg, 1 sigma
    VALID = 8


class MasterTotalsSub(enum.IntEnum):
    """Sub-indices of the master's 0x2002."""

    TOTAL_TOE_FRONT = 1
    TOTAL_TOE_REAR = 2
    THRUST_ANGLE = 3


# Sub-index of a wheel in the master's 0x2000 (toe) and 0x2001 (camber).
MASTER_WHEEL_SUB: dict[str, int] = {w: i for i, w in enumerate(WHEELS, start=1)}


class UncertaintySub(enum.IntEnum):
    """Sub-indices of the master's 0x2010 (1-sigma, 0.001 deg)."""

    TOE_FL = 1
    TOE_FR = 2
    TOE_RL = 3
    TOE_RR = 4
    CAMBER_FL = 5
    CAMBER_FR = 6
    CAMBER_RL = 7
    CAMBER_RR = 8
    TOTAL_TOE_FRONT = 9
    TOTAL_TOE_REAR = 10
    THRUST_ANGLE = 11


class ProcedureSub(enum.IntEnum):
    """Sub-indices of the master's 0x3000 (procedure control)."""

    COMMAND = 1  # ProcedureCommand, rw
    WHEEL = 2  # wheel selector: 0 all, else MASTER_WHEEL_SUB
    STATE = 3  # ProcedureState
    STEP = 4  # ProcedureStep
    PROGRESS = 5  # percent
    ERROR_CODE = 6  # MasterErrorCode
    ERROR_WHEEL = 7  # 0 none, else MASTER_WHEEL_SUB
    ERROR_DETAIL = 8  # SDO abort code of a sensor for MasterErrorCode.SDO
    ERROR_TEXT = 9  # VISIBLE_STRING
    PROGRESS_TEXT = 10  # VISIBLE_STRING


class PromptSub(enum.IntEnum):
    """Sub-indices of the master's 0x3001 (technician prompt)."""

    CODE = 1  # PromptCode
    WHEELS = 2  # bit (MASTER_WHEEL_SUB - 1) per wheel
    ANGLE = 3  # REAL32, deg
    SEQUENCE = 4  # +1 per prompt
    ACKNOWLEDGE = 5  # write the sequence number completed
    TEXT = 6  # VISIBLE_STRING
    TIMEOUT = 7  # s, 0 = forever


class ServiceSub(enum.IntEnum):
    """Sub-indices of the master's 0x3007 (the master as a service on a lift)."""

    BUS_STATE = 1  # BusState
    RECONNECTIONS = 2  # times the bus was reopened after a loss
    PLC_STATE = 3  # PlcState
    NMT_REQUEST_PRE_OPERATIONAL = 4  # managed: wheel bits the master needs in PRE-OPERATIONAL (set them)
    NMT_REQUEST_OPERATIONAL = 5  # managed: wheel bits the master has configured and would start


class BusState(enum.IntEnum):
    """Master 0x3007 sub1."""

    OK = 0
    RECONNECTING = 1  # the bus is gone and being reopened (over CAN only readable once it is back: see sub2)


class PlcState(enum.IntEnum):
    """Master 0x3007 sub3: the lift controller's heartbeat as the master consumes it (0x1016 sub5)."""

    NOT_SUPERVISED = 0
    NOT_HEARD = 1  # supervised, no heartbeat yet
    ALIVE = 2
    LOST = 3


class BusStatisticsSub(enum.IntEnum):
    """Sub-indices of the master's 0x3006 (frame counters)."""

    FRAMES = 1
    SYNCS = 2
    SAMPLE_SETS = 3
    INCOMPLETE_SETS = 4
    MALFORMED = 5
    UNKNOWN = 6
    LOST = 7
    LISTENER_ERRORS = 8


class SimActionSub(enum.IntEnum):
    """Sub-indices of 0x5F00 (technician action)."""

    ACTION = 1
    ANGLE = 2  # deg
    DURATION = 3  # s
    STATE = 4
    WOBBLE = 5  # deg
    PLACEMENT = 6


class WheelTruthSub(enum.IntEnum):
    """Sub-indices of 0x5F01 (wheel truth used by the MOUNT action)."""

    WHEEL = 1  # 1 FL, 2 FR, 3 RL, 4 RR
    TOE = 2  # deg
    CAMBER = 3  # deg
    RUNOUT = 4  # deg
    VEHICLE_YAW = 5  # deg


class TrueMisalignmentSub(enum.IntEnum):
    """Sub-indices of 0x5F02 (the true housing frame in G, read-only)."""

    Z_X = 1
    Z_Y = 2
    Z_Z = 3
    X_X = 4
    X_Y = 5
    X_Z = 6
    ANGLE = 7  # deg between gyro z and housing z


class PlatformSub(enum.IntEnum):
    """Sub-indices of 0x5F03."""

    TILT = 1  # deg
    TILT_AZIMUTH = 2  # deg, direction the normal tilts towards


def pose_index(pose: int) -> int:
    """Object index of captured pose ``pose`` (0..7)."""
    if isinstance(pose, bool) or not isinstance(pose, int) or not 0 <= pose < NUM_POSES:
        raise ValueError(f"pose number must be 0..{NUM_POSES - 1}, got {pose!r}")
    return SensorObject.POSE_0 + pose


# --------------------------------------------------------- bits and states
class StatusFlag(enum.IntFlag):
    """Sensor status 0x2002 (also the status bits of TPDO1/TPDO2)."""

    STATIONARY = 0x01
    CALIBRATION_VALID = 0x02
    CAPTURE_BUSY = 0x04
    IMU_FAULT = 0x08
    SATURATED = 0x10


class ValidityFlag(enum.IntFlag):
    """Master result validity 0x2003 (TPDO3 byte 6)."""

    FL = 0x01  # toe and camber of the wheel valid
    FR = 0x02
    RL = 0x04
    RR = 0x08
    TOTAL_TOE_FRONT = 0x10
    TOTAL_TOE_REAR = 0x20
    THRUST_ANGLE = 0x40
    MEASURING = 0x80  # the master is in its measuring step: results are live


class WheelStatusFlag(enum.IntFlag):
    """Master wheel status 0x3002 sub1..4."""

    ALIVE = 0x01  # heartbeat present
    CONFIGURED = 0x02  # configured and started after its boot-up
    CALIBRATED = 0x04  # a valid z-axis calibration is stored in the sensor
    ZEROED = 0x08
    MOUNTED = 0x10
    RUNOUT_COMPENSATED = 0x20
    SETTLED = 0x40  # at rest for a whole averaging window
    VALID = 0x80  # its reading is valid


class ProcedureCommand(enum.IntEnum):
    """Master 0x3000 sub1: what the lift controller asks for."""

    NONE = 0x00
    CALIBRATE = 0x01  # wheels from sub2
    ZERO = 0x02  # wheels from sub2
    MOUNT = 0x03  # wheels from sub2
    RUNOUT = 0x04  # wheels from sub2
    MEASURE = 0x05  # all four
    FULL = 0x06  # calibrate where no calibration is stored, zero, mount, runout, measure
    FULL_WITH_CALIBRATION = 0x07  # calibrate all four, zero, mount, runout, measure
    ABORT = 0x10
    RESET = 0x11
    RETRY = 0x12  # while a redo is offered (0x3001 sub1 = RETRY_OFFERED): redo that pose/step, keep what is done


class ProcedureState(enum.IntEnum):
    """Master 0x3000 sub3."""

    IDLE = 0x00
    BUSY = 0x01
    WAITING = 0x02  # for the technician: a prompt in 0x3001
    DONE = 0x03
    ERROR = 0x80  # error code in sub6; RESET before the next command


class ProcedureStep(enum.IntEnum):
    """Master 0x3000 sub4."""

    NONE = 0
    CALIBRATE = 1
    ZERO = 2
    MOUNT = 3
    RUNOUT = 4
    MEASURE = 5


class PromptCode(enum.IntEnum):
    """Master 0x3001 sub1: what the technician is asked to do (1-5: the same numbers as SimAction 1-5)."""

    NONE = 0
    PLACE_ON_PLATFORM = 1
    TURN = 2  # by 0x3001 sub3 deg, + = counter-clockwise seen from above
    PLACE_IN_FIXTURE = 3
    MOUNT = 4
    ROLL_WHEEL = 5  # by 0x3001 sub3 deg
    RETRY_OFFERED = 0x80  # not an action: a recoverable slip (text in sub6); RETRY (0x3000 sub1 = 0x12) redoes it


class MasterErrorCode(enum.IntEnum):
    """Master 0x3000 sub6: why the last command failed."""

    NONE = 0x0000
    ABORTED = 0x0001
    PROMPT_TIMEOUT = 0x0002
    OPERATOR = 0x0003
    PROCEDURE = 0x0100
    TURN_TOO_SMALL = 0x0101
    SENSOR_MOVED = 0x0102
    PLATFORM_NOT_LEVEL = 0x0103
    CAPTURE_NOT_STILL = 0x0104
    POSE_TABLE_FULL = 0x0105
    NOT_CALIBRATED = 0x0106
    STEP_ORDER = 0x0107
    NOT_STILL = 0x0108
    MEASUREMENT = 0x0109
    NODE_LOST = 0x0201
    NODE_NOT_FOUND = 0x0202
    BUS_LOST = 0x0203  # the CAN bus went away (the master reconnects by itself)
    PLC_LOST = 0x0204  # the lift controller's heartbeat (0x1016 sub5) stopped during the command
    NMT_NOT_GRANTED = 0x0205  # managed (0x1F80 bit 0 = 0): the NMT master did not set a sensor's state in time
    SDO = 0x0300
    CONFIG = 0x0400
    INTERNAL = 0x0F00


class CalibrationCommand(enum.IntEnum):
    """0x2100 sub1."""

    NONE = 0
    ZERO = 1  # new G0 = gyro frame now, clears the poses
    CAPTURE = 2
    CLEAR = 3


class CalibrationState(enum.IntEnum):
    """0x2100 sub2; values >= 0x80 are errors."""

    IDLE = 0x00
    CAPTURING = 0x01
    CAPTURED = 0x02
    NOT_STATIONARY = 0x81
    POSE_TABLE_FULL = 0x82

    @property
    def is_error(self) -> bool:
        return self >= 0x80


class SimAction(enum.IntEnum):
    """0x5F00 sub1: what the simulated technician does (parameters in sub2, sub3, sub5)."""

    NONE = 0
    PLACE_ON_PLATFORM = 1  # heading = Angle, tilt = 0x5F03
    TURN = 2  # by Angle, + = counter-clockwise seen from above, Wobble
    PLACE_IN_FIXTURE = 3
    MOUNT = 4  # on the wheel of 0x5F01
    ROLL_WHEEL = 5  # by Angle
    BUMP = 6  # magnitude = Angle
    INJECT_FAULT = 7
    CLEAR_FAULT = 8
    POWER_CYCLE = 9


class SimActionState(enum.IntEnum):
    """0x5F00 sub4."""

    IDLE = 0x00
    MOVING = 0x01
    NOT_POSSIBLE = 0x80  # the action makes no sense where the sensor is
    BAD_PARAMETER = 0x81

    @property
    def is_error(self) -> bool:
        return self >= 0x80


class Placement(enum.IntEnum):
    """0x5F00 sub6: where the simulated sensor is."""

    IN_HAND = 0
    PLATFORM = 1
    FIXTURE = 2
    WHEEL = 3


class NmtCommand(enum.IntEnum):
    """NMT command specifiers (byte 0 of COB-ID 0x000)."""

    START = 0x01
    STOP = 0x02
    ENTER_PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


class NmtState(enum.IntEnum):
    """NMT states as sent in heartbeat/boot-up frames."""

    BOOT_UP = 0x00
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F

    @property
    def label(self) -> str:
        """Lower-case name as in the DBC value table (``"pre-operational"``)."""
        return self.name.lower().replace("_", "-")

    @property
    def canopen_name(self) -> str:
        """The state string python-canopen uses (``node.nmt.state``)."""
        return {0x00: "INITIALISING", 0x04: "STOPPED", 0x05: "OPERATIONAL", 0x7F: "PRE-OPERATIONAL"}[self.value]


# ------------------------------------------------------------- SDO aborts
class SdoAbortCode(enum.IntEnum):
    """CiA 301 SDO abort codes."""

    TOGGLE_BIT = 0x05030000
    TIMEOUT = 0x05040000
    BAD_COMMAND = 0x05040001
    BAD_BLOCK_SIZE = 0x05040002
    BAD_SEQUENCE = 0x05040003
    CRC_ERROR = 0x05040004
    OUT_OF_MEMORY = 0x05040005
    UNSUPPORTED_ACCESS = 0x06010000
    WRITE_ONLY = 0x06010001
    READ_ONLY = 0x06010002
    NO_OBJECT = 0x06020000
    NOT_MAPPABLE = 0x06040041
    PDO_TOO_LONG = 0x06040042
    PARAMETER_INCOMPATIBLE = 0x06040043
    INTERNAL_INCOMPATIBLE = 0x06040047
    HARDWARE_ERROR = 0x06060000
    LENGTH_MISMATCH = 0x06070010
    LENGTH_TOO_HIGH = 0x06070012
    LENGTH_TOO_LOW = 0x06070013
    NO_SUB_INDEX = 0x06090011
    VALUE_RANGE = 0x06090030
    VALUE_TOO_HIGH = 0x06090031
    VALUE_TOO_LOW = 0x06090032
    MAX_BELOW_MIN = 0x06090036
    RESOURCE_NOT_AVAILABLE = 0x060A0023
    GENERAL = 0x08000000
    CANNOT_STORE = 0x08000020
    LOCAL_CONTROL = 0x08000021
    DEVICE_STATE = 0x08000022
    NO_OD = 0x08000023
    NO_DATA = 0x08000024


SDO_ABORT_TEXT: dict[int, str] = {
    0x05030000: "toggle bit not alternated",
    0x05040000: "SDO protocol timed out",
    0x05040001: "client/server command specifier not valid or unknown",
    0x05040002: "invalid block size",
    0x05040003: "invalid sequence number",
    0x05040004: "CRC error",
    0x05040005: "out of memory",
    0x06010000: "unsupported access to an object",
    0x06010001: "attempt to read a write-only object",
    0x06010002: "attempt to write a read-only object",
    0x06020000: "object does not exist in the object dictionary",
    0x06040041: "object cannot be mapped to the PDO",
    0x06040042: "the number and length of the objects to be mapped would exceed the PDO length",
    0x06040043: "general parameter incompatibility",
    0x06040047: "general internal incompatibility in the device",
    0x06060000: "access failed due to a hardware error",
    0x06070010: "data type does not match, length of service parameter does not match",
    0x06070012: "data type does not match, length of service parameter too high",
    0x06070013: "data type does not match, length of service parameter too low",
    0x06090011: "sub-index does not exist",
    0x06090030: "invalid value for parameter (value out of range)",
    0x06090031: "value of parameter written too high",
    0x06090032: "value of parameter written too low",
    0x06090036: "maximum value is less than minimum value",
    0x060A0023: "resource not available: SDO connection",
    0x08000000: "general error",
    0x08000020: "data cannot be transferred or stored to the application",
    0x08000021: "data cannot be transferred or stored to the application because of local control",
    0x08000022: "data cannot be transferred or stored to the application because of the present device state",
    0x08000023: "object dictionary dynamic generation failed or no object dictionary is present",
    0x08000024: "no data available",
}


def sdo_abort_text(code: int) -> str:
    """Meaning of an SDO abort code, also for codes CiA 301 does not list."""
    try:
        return SDO_ABORT_TEXT[code]
    except KeyError:
        return f"unknown abort code 0x{code:08X}"


# ------------------------------------------------------------------ EMCY
class EmcyCode(enum.IntEnum):
    """Emergency error codes toecan devices send (texts as in the DBC value table)."""

    NO_ERROR = 0x0000  # error reset
    GENERIC = 0x1000
    IMU_FAULT = 0x5000
    SOFTWARE = 0x6100
    CAN_OVERRUN = 0x8110
    CAN_ERROR_PASSIVE = 0x8120
    HEARTBEAT = 0x8130  # master: a sensor's heartbeat was lost (manufacturer byte 0 = its node id)
    BUS_OFF_RECOVERED = 0x8140
    PDO_LENGTH = 0x8210
    SATURATED = 0xFF00
    CALIBRATION_LOST = 0xFF01  # stored calibration unreadable at boot


EMCY_CODE_TEXT: dict[int, str] = {
    0x0000: "error reset or no error",
    0x1000: "generic error",
    0x5000: "device hardware: IMU fault",
    0x6100: "internal software",
    0x8110: "CAN overrun, objects lost",
    0x8120: "CAN error passive",
    0x8130: "heartbeat or life guard error",
    0x8140: "recovered from bus off",
    0x8210: "PDO not processed: length error",
    0xFF00: "toecan: IMU value saturated",
    0xFF01: "toecan: stored calibration lost",
}

# CiA 301 error code classes by high byte (specific sub-classes where CiA 301 names them).
EMCY_CLASSES: dict[int, str] = {
    0x00: "error reset or no error",
    0x10: "generic error",
    0x20: "current",
    0x21: "current, device input side",
    0x22: "current inside the device",
    0x23: "current, device output side",
    0x30: "voltage",
    0x31: "mains voltage",
    0x32: "voltage inside the device",
    0x33: "output voltage",
    0x40: "temperature",
    0x41: "ambient temperature",
    0x42: "device temperature",
    0x50: "device hardware",
    0x60: "device software",
    0x61: "internal software",
    0x62: "user software",
    0x63: "data set",
    0x70: "additional modules",
    0x80: "monitoring",
    0x81: "communication",
    0x82: "protocol error",
    0x90: "external error",
    0xF0: "additional functions",
    0xFF: "device specific",
}


def emcy_class(code: int) -> str:
    """CiA 301 class of an EMCY error code, e.g. ``emcy_class(0x8130) == "communication"``."""
    if not 0 <= code <= 0xFFFF:
        raise ValueError(f"EMCY error code must be 0..0xFFFF, got {code!r}")
    high = code >> 8
    if high in EMCY_CLASSES:
        return EMCY_CLASSES[high]
    return EMCY_CLASSES.get(high & 0xF0, "unknown class")


class ErrorRegister(enum.IntFlag):
    """Error register 0x1001 bits (CiA 301)."""

    GENERIC = 0x01
    CURRENT = 0x02
    VOLTAGE = 0x04
    TEMPERATURE = 0x08
    COMMUNICATION = 0x10
    DEVICE_PROFILE = 0x20
    RESERVED = 0x40
    MANUFACTURER = 0x80


# --------------------------------------------------------------- COB-IDs
COB_NMT = 0x000
COB_SYNC = 0x080
COB_TIME = 0x100


class FunctionCode(enum.IntEnum):
    """Base COB-IDs of the per-node services of the CiA 301 predefined connection set."""

    EMCY = 0x080
    TPDO1 = 0x180
    RPDO1 = 0x200
    TPDO2 = 0x280
    RPDO2 = 0x300
    TPDO3 = 0x380
    RPDO3 = 0x400
    TPDO4 = 0x480
    RPDO4 = 0x500
    SDO_TX = 0x580  # server -> client (response)
    SDO_RX = 0x600  # client -> server (request)
    HEARTBEAT = 0x700  # also boot-up and node guarding


class Service(str, enum.Enum):
    """What a COB-ID carries in the predefined connection set."""

    NMT = "NMT"
    SYNC = "SYNC"
    EMCY = "EMCY"
    TIME = "TIME"
    TPDO1 = "TPDO1"
    TPDO2 = "TPDO2"
    TPDO3 = "TPDO3"
    TPDO4 = "TPDO4"
    RPDO1 = "RPDO1"
    RPDO2 = "RPDO2"
    RPDO3 = "RPDO3"
    RPDO4 = "RPDO4"
    SDO_TX = "SDO_TX"
    SDO_RX = "SDO_RX"
    HEARTBEAT = "HEARTBEAT"
    LSS_TX = "LSS_TX"  # 0x7E4, slave -> master
    LSS_RX = "LSS_RX"  # 0x7E5, master -> slave
    UNKNOWN = "UNKNOWN"

    def __str__(self) -> str:
        return self.value


def _build_cob_table() -> tuple[tuple[Service, int | None], ...]:
    table: list[tuple[Service, int | None]] = [(Service.UNKNOWN, None)] * 0x800
    table[COB_NMT] = (Service.NMT, None)
    table[COB_SYNC] = (Service.SYNC, None)
    table[COB_TIME] = (Service.TIME, None)
    for fc in FunctionCode:
        service = Service[fc.name]
        for node in range(1, 128):
            table[fc + node] = (service, node)
    table[0x7E4] = (Service.LSS_TX, None)
    table[0x7E5] = (Service.LSS_RX, None)
    return tuple(table)


_COB_TABLE = _build_cob_table()


def classify_cob_id(cob_id: int) -> tuple[Service, int | None]:
    """(service, node id or None) of an 11-bit COB-ID in the predefined connection set.

    Identifiers outside the set (e.g. 0x180, node 0) and 29-bit identifiers give
    ``(Service.UNKNOWN, None)``. A table look-up: cheap enough per frame.
    """
    if 0 <= cob_id < 0x800:
        return _COB_TABLE[cob_id]
    if 0x800 <= cob_id <= 0x1FFFFFFF:
        return (Service.UNKNOWN, None)
    raise ValueError(f"not a CAN identifier (0..0x1FFFFFFF): {cob_id!r}")


def cob_id(service: Service | str, node_id: int | None = None) -> int:
    """The COB-ID of a service, e.g. ``cob_id("TPDO1", 1) == 0x181``; inverse of classify_cob_id."""
    service = Service(service)
    fixed = {Service.NMT: COB_NMT, Service.SYNC: COB_SYNC, Service.TIME: COB_TIME,
             Service.LSS_TX: 0x7E4, Service.LSS_RX: 0x7E5}
    if service in fixed:
        if node_id is not None:
            raise ValueError(f"{service} has no node id")
        return fixed[service]
    if service is Service.UNKNOWN:
        raise ValueError("Service.UNKNOWN has no COB-ID")
    if node_id is None:
        raise ValueError(f"{service} needs a node id")
    return FunctionCode[service.name] + _check_node_id(node_id)


def tpdo_cob_id(od: canopen.ObjectDictionary, n: int) -> int:
    """COB-ID of TPDO n (1-based) as configured by default in an object dictionary (bit 31/30 stripped)."""
    return int(od[StdObject.TPDO1_COMM + n - 1][1].default) & 0x1FFFFFFF


def tpdo_mapping(od: canopen.ObjectDictionary, n: int) -> list[tuple[int, int, int]]:
    """Default mapping of TPDO n (1-based): ``[(index, subindex, bits), ...]`` in frame order."""
    record = od[StdObject.TPDO1_MAPPING + n - 1]
    count = int(record[0].default)
    entries = []
    for sub in range(1, count + 1):
        value = int(record[sub].default)
        entries.append((value >> 16, (value >> 8) & 0xFF, value & 0xFF))
    return entries


# ------------------------------------------------------------ PDO codecs
class PdoLengthError(ValueError):
    """A PDO payload of the wrong length."""


_ALIGNED = {8: "b", 16: "h", 32: "i", 64: "q"}
_FLOATS = {32: "f", 64: "d"}
_CHUNK = {1: "B", 2: "H", 4: "I", 8: "Q"}


class PdoCodec:
    """Decode/encode one DBC message with a precompiled ``struct`` format (no cantools per call).

    Values are in signal order (by start bit, as cantools sorts them), scaled
    like cantools' ``Message.decode(decode_choices=False)``: ``raw * scale + offset``,
    an ``int`` where scale is 1 and offset 0. Little-endian (Intel) signals only:
    CANopen is little-endian.
    """

    def __init__(self, message: cantools.database.can.Message, frame_id: int | None = None) -> None:
        self.name: str = message.name
        self.frame_id: int = message.frame_id if frame_id is None else frame_id
        self.length: int = message.length
        signals = list(message.signals)
        for s in signals:
            if s.byte_order != "little_endian":
                raise ValueError(f"{message.name}.{s.name}: big-endian signals are not supported (CANopen is little-endian)")
            if s.is_multiplexer or s.multiplexer_ids:
                raise ValueError(f"{message.name}.{s.name}: multiplexed signals are not supported")
            if s.start + s.length > 8 * message.length:
                raise ValueError(f"{message.name}.{s.name}: signal beyond the message length")
        self.names: tuple[str, ...] = tuple(s.name for s in signals)
        self.units: tuple[str, ...] = tuple(s.unit or "" for s in signals)
        self.scales: tuple[float, ...] = tuple(s.scale for s in signals)
        self.offsets: tuple[float, ...] = tuple(s.offset for s in signals)
        self._index = {n: i for i, n in enumerate(self.names)}
        self._signals = signals
        self.decode: Callable[[bytes | bytearray | memoryview], tuple[float | int, ...]]
        self.encode: Callable[[Sequence[float | int]], bytes]
        self._compile()
        self._compile_encode()

    def __repr__(self) -> str:
        return f"PdoCodec({self.name!r}, 0x{self.frame_id:03X}, {self.names})"

    def index(self, name: str) -> int:
        """Position of a signal in the decoded tuple."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"{self.name} has no signal {name!r} (signals: {', '.join(self.names)})") from None

    def decode_dict(self, data: bytes | bytearray | memoryview) -> dict[str, float | int]:
        """``{signal: value}``, for convenience (slower than ``decode``)."""
        return dict(zip(self.names, self.decode(data)))

    # The layout: aligned 8/16/32/64-bit signals are struct fields of their own;
    # the other signals are cut with shifts from "chunks", runs of bytes that
    # only such bit-field signals touch.
    def _compile(self) -> None:
        n = len(self._signals)
        owner: list[int | None] = [None] * self.length  # byte -> aligned signal
        aligned: set[int] = set()
        for i, s in enumerate(self._signals):
            if s.start % 8 == 0 and (s.length in (_FLOATS if s.is_float else _ALIGNED)):
                aligned.add(i)
                for b in range(s.start // 8, (s.start + s.length) // 8):
                    owner[b] = i
            elif s.is_float:
                raise ValueError(f"{self.name}.{s.name}: a float signal must be byte-aligned")
        bit_bytes = [False] * self.length
        for i, s in enumerate(self._signals):
            if i not in aligned:
                for b in range(s.start // 8, (s.start + s.length - 1) // 8 + 1):
                    if owner[b] is not None:
                        raise ValueError(f"{self.name}.{s.name}: overlaps signal {self._signals[owner[b]].name}")
                    bit_bytes[b] = True
        fmt = ["<"]
        fields: list[str] = []  # struct field variable names in byte order
        chunk_of_byte: dict[int, tuple[str, int]] = {}  # byte -> (chunk variable, first byte)
        chunk_fixups: list[str] = []
        chunks: list[tuple[str, int, int, str]] = []  # (var, first byte, n bytes, struct code)
        b = 0
        while b < self.length:
            i = owner[b]
            if i is not None:
                s = self._signals[i]
                code = _FLOATS[s.length] if s.is_float else _ALIGNED[s.length]
                fmt.append(code if s.is_signed or s.is_float else code.upper())
                fields.append(f"s{i}")
                b += s.length // 8
            elif bit_bytes[b]:
                first = b
                while b < self.length and bit_bytes[b]:
                    b += 1
                size = b - first
                var = f"c{first}"
                code = _CHUNK.get(size, f"{size}s")
                fmt.append(code)
                fields.append(var)
                if code.endswith("s"):
                    chunk_fixups.append(f"    {var} = _from_bytes({var}, 'little')")
                chunks.append((var, first, size, code))
                for k in range(first, b):
                    chunk_of_byte[k] = (var, first)
            else:
                fmt.append("x")
                b += 1
        self._struct = struct.Struct("".join(fmt))
        self._fields = fields
        self._chunks = chunks
        self._aligned = aligned
        self._chunk_of_byte = chunk_of_byte

        exprs = []
        for i, s in enumerate(self._signals):
            if i in aligned:
                raw = f"s{i}"
            else:
                var, first = chunk_of_byte[s.start // 8]
                shift = s.start - 8 * first
                raw = f"(({var} >> {shift}) & {(1 << s.length) - 1})" if shift else f"({var} & {(1 << s.length) - 1})"
                if s.is_signed:
                    half = 1 << (s.length - 1)
                    raw = f"(({raw} ^ {half}) - {half})"
            if s.is_float or (s.scale == 1 and s.offset == 0):
                exprs.append(raw)
            elif s.offset == 0:
                exprs.append(f"{raw} * _k{i}")
            else:
                exprs.append(f"{raw} * _k{i} + _o{i}")
        names = ", ".join(fields)
        lines = [
            "def decode(data):",
            "    try:",
            f"        {names}{',' if len(fields) == 1 else ''} = _unpack(data)" if fields else "        _unpack(data)",
            "    except _error:",
            "        raise _length_error(data) from None",
            *chunk_fixups,
            f"    return ({', '.join(exprs)}{',' if n == 1 else ''})",
        ]
        env: dict[str, object] = {
            "_unpack": self._struct.unpack,
            "_error": struct.error,
            "_from_bytes": int.from_bytes,
            "_length_error": self._length_error,
        }
        for i, s in enumerate(self._signals):
            env[f"_k{i}"] = s.scale
            env[f"_o{i}"] = s.offset
        exec("\n".join(lines), env)  # generated straight-line code: a few µs per frame
        self.decode = env["decode"]  # type: ignore[assignment]
        self._source = "\n".join(lines)

    def _length_error(self, data: bytes | bytearray | memoryview) -> PdoLengthError:
        return PdoLengthError(f"{self.name} (0x{self.frame_id:03X}) needs {self.length} data bytes, got {len(data)}")

    def _compile_encode(self) -> None:
        """Generate ``encode``: the fast path of ``_encode_checked`` (same results, errors found by the latter)."""
        n = len(self._signals)
        if n == 0:  # e.g. SYNC: nothing to be fast about
            self.encode = self._encode_checked  # type: ignore[method-assign]
            self._encode_source = ""
            return
        lines = ["def encode(values):"]
        lines += ["    try:", f"        {', '.join(f'v{i}' for i in range(n))}{',' if n == 1 else ''} = values"]
        lines += ["    except (TypeError, ValueError):", "        return _checked(values)", "    try:"]
        checks = []
        for i, s in enumerate(self._signals):
            if s.is_float:
                lines.append(f"        r{i} = _float(v{i})")
                continue
            if s.scale == 1 and s.offset == 0:
                lines.append(f"        r{i} = _round(v{i})")
            elif s.offset == 0:
                lines.append(f"        r{i} = _round(v{i} / _k{i})")
            else:
                lines.append(f"        r{i} = _round((v{i} - _o{i}) / _k{i})")
            lo, hi = (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.is_signed else (0, (1 << s.length) - 1)
            checks.append(f"{lo} <= r{i} <= {hi}")
        lines += ["    except (TypeError, ValueError, OverflowError):", "        return _checked(values)"]
        if checks:
            lines += [f"    if not ({' and '.join(checks)}):", "        return _checked(values)"]
        parts: dict[str, list[str]] = {var: [] for var, *_ in self._chunks}
        for i, s in enumerate(self._signals):
            if i not in self._aligned:
                var, first = self._chunk_of_byte[s.start // 8]
                shift = s.start - 8 * first
                parts[var].append(f"((r{i} & {(1 << s.length) - 1}) << {shift})" if shift else f"(r{i} & {(1 << s.length) - 1})")
        sizes = {var: (size, code) for var, _, size, code in self._chunks}
        args = []
        for var in self._fields:
            if var in parts:
                expr = " | ".join(parts[var])
                size, code = sizes[var]
                args.append(f"({expr}).to_bytes({size}, 'little')" if code.endswith("s") else expr)
            else:
                args.append("r" + var[1:])
        lines.append(f"    return _pack({', '.join(args)})")
        env: dict[str, object] = {"_pack": self._struct.pack, "_round": round, "_float": float, "_checked": self._encode_checked}
        for i, s in enumerate(self._signals):
            env[f"_k{i}"] = s.scale
            env[f"_o{i}"] = s.offset
        exec("\n".join(lines), env)
        self.encode = env["encode"]  # type: ignore[assignment]
        self._encode_source = "\n".join(lines)

    def _encode_checked(self, values: Sequence[float | int]) -> bytes:
        """Signal by signal, with a specific error for the first bad value."""
        if not isinstance(values, Sequence) or len(values) != len(self._signals):
            got = len(values) if isinstance(values, Sequence) else type(values).__name__
            raise ValueError(f"{self.name} takes {len(self._signals)} values ({', '.join(self.names)}), got {got}")
        field_values: dict[str, float | int] = {var: 0 for var, *_ in self._chunks}
        for i, (s, v) in enumerate(zip(self._signals, values)):
            if not isinstance(v, (int, float)) and not hasattr(v, "__float__"):
                raise ValueError(f"{self.name}.{s.name}: {v!r} is not a number")
            if s.is_float:
                field_values[f"s{i}"] = float(v)
                continue
            try:
                raw = round(v if s.scale == 1 and s.offset == 0 else (v - s.offset) / s.scale)
            except (ValueError, OverflowError):
                raise ValueError(f"{self.name}.{s.name}: {v!r} is not a finite number") from None
            lo, hi = (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.is_signed else (0, (1 << s.length) - 1)
            if not lo <= raw <= hi:
                raise ValueError(f"{self.name}.{s.name}: {v!r} is out of range (raw {raw} not in {lo}..{hi})")
            if i in self._aligned:
                field_values[f"s{i}"] = raw
            else:
                var, first = self._chunk_of_byte[s.start // 8]
                field_values[var] |= (raw & ((1 << s.length) - 1)) << (s.start - 8 * first)  # type: ignore[operator]
        packed = []
        sizes = {var: (size, code) for var, _, size, code in self._chunks}
        for var in self._fields:
            value = field_values[var]
            if var in sizes and sizes[var][1].endswith("s"):
                value = int(value).to_bytes(sizes[var][0], "little")
            packed.append(value)
        return self._struct.pack(*packed)


def _message(frame_id: int) -> cantools.database.can.Message:
    try:
        return dbc().get_message_by_frame_id(frame_id)
    except KeyError:
        raise KeyError(f"no message with COB-ID 0x{frame_id:03X} in {DBC_FILE}") from None


@functools.lru_cache(maxsize=None)
def sensor_codecs(node_id: int) -> tuple[PdoCodec, PdoCodec]:
    """(TPDO1 Euler codec, TPDO2 acceleration codec) of a wheel sensor.

    Every sensor has the same layout; for a node id the DBC does not list
    (ids other than 1–4) the FL layout is used with that node's COB-IDs.
    """
    _check_node_id(node_id)
    if node_id in NODE_WHEELS:
        return (PdoCodec(_message(FunctionCode.TPDO1 + node_id)), PdoCodec(_message(FunctionCode.TPDO2 + node_id)))
    fl = DEFAULT_NODE_IDS["FL"]
    return (PdoCodec(_message(FunctionCode.TPDO1 + fl), FunctionCode.TPDO1 + node_id),
            PdoCodec(_message(FunctionCode.TPDO2 + fl), FunctionCode.TPDO2 + node_id))


@functools.lru_cache(maxsize=None)
def master_codecs(node_id: int = MASTER_NODE_ID) -> tuple[PdoCodec, PdoCodec, PdoCodec]:
    """(TPDO1 toe, TPDO2 camber, TPDO3 totals/validity/counter) codecs of the master."""
    _check_node_id(node_id)
    base = MASTER_NODE_ID
    return tuple(  # type: ignore[return-value]
        PdoCodec(_message(fc + base), fc + node_id) for fc in (FunctionCode.TPDO1, FunctionCode.TPDO2, FunctionCode.TPDO3)
    )
