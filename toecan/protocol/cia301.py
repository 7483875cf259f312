"""Generic CiA 301 tables: standard objects, NMT, SDO aborts, EMCY classes, the error register, COB-IDs.

The values are CiA 301's (canopen's ``sdo/constants.py`` is the model), not
this project's; ``StdObject`` names the subset of standard objects toecan's
devices have.
"""

from __future__ import annotations

import enum
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # imported lazily: loading canopen costs ~0.3 s
    import canopen

__all__ = [
    "STORE_SIGNATURE",
    "RESTORE_SIGNATURE",
    "StdObject",
    "NmtCommand",
    "NmtState",
    "SdoAbortCode",
    "SDO_ABORT_TEXT",
    "sdo_abort_text",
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
]


# ------------------------------------------------------------------ node ids
def _check_node_id(node_id: int) -> int:
    """A CANopen node id (1..127) or ValueError; the other rooms check with this too."""
    if isinstance(node_id, bool) or not isinstance(node_id, int) or not 1 <= node_id <= 127:
        raise ValueError(f"CANopen node id must be an integer 1..127, got {node_id!r}")
    return node_id


# ----------------------------------------------------------- store/restore
STORE_SIGNATURE = 0x65766173  # "save" little-endian, written to 0x1010 sub1
RESTORE_SIGNATURE = 0x64616F6C  # "load" little-endian, written to 0x1011 sub1


# ----------------------------------------------------------- standard objects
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
    TPDO4_COMM = 0x1803  # master only (steering results)
    TPDO1_MAPPING = 0x1A00
    TPDO2_MAPPING = 0x1A01
    TPDO3_MAPPING = 0x1A02  # master only
    TPDO4_MAPPING = 0x1A03  # master only
    NMT_STARTUP = 0x1F80  # master only (CiA 302-2): bit 0 = 1 NMT master, 0 managed device


# ------------------------------------------------------------------- NMT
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


def _default(od: canopen.ObjectDictionary, index: int, sub: int) -> int:
    """The default value of index:sub; a missing entry or one without a default is a KeyError."""
    var = od.get_variable(index, sub)
    if var is None or var.default is None:
        raise KeyError(f"0x{index:04X}:{sub} has no default value in the object dictionary")
    return int(var.default)


def tpdo_cob_id(od: canopen.ObjectDictionary, n: int) -> int:
    """COB-ID of TPDO n (1-based) as configured by default in an object dictionary (bit 31/30 stripped)."""
    return _default(od, StdObject.TPDO1_COMM + n - 1, 1) & 0x1FFFFFFF


def tpdo_mapping(od: canopen.ObjectDictionary, n: int) -> list[tuple[int, int, int]]:
    """Default mapping of TPDO n (1-based): ``[(index, subindex, bits), ...]`` in frame order."""
    index = StdObject.TPDO1_MAPPING + n - 1
    count = _default(od, index, 0)
    entries = []
    for sub in range(1, count + 1):
        value = _default(od, index, sub)
        entries.append((value >> 16, (value >> 8) & 0xFF, value & 0xFF))
    return entries


