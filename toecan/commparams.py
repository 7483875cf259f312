"""CiA 301 communication parameters: which COB-ID a device may be configured to use.

Both of toecan's devices (sensor node, master device) check every write to a
configurable COB-ID here: the TPDO communication parameters (0x1800+n sub1)
and the SYNC COB-ID (0x1005). A refusal is ``SdoAbortedError`` 0x06090030
(value range exceeded), the usual answer (CANopenNode gives the same).

And the transmission of a synchronous TPDO (``count_sync``): type n
(1..240) sends on every n-th SYNC, counted from entering OPERATIONAL.

Refused:

- the restricted CAN-IDs of CiA 301 (Table 3): 0x000 (NMT), 0x001–0x07F,
  0x101–0x180, 0x581–0x5FF and 0x601–0x67F (default SDO), 0x6E0–0x6FF,
  0x701–0x77F (NMT error control: heartbeat, boot-up), 0x780–0x7FF;
- a CAN-ID the device already uses for another of its objects (its SYNC
  COB-ID, its EMCY COB-ID, another TPDO): a TPDO on 0x080 would look like a
  SYNC to every node;
- 29-bit identifiers (bit 29) and bits 11–28 set: the devices use 11-bit
  identifiers only;
- a new CAN-ID for a TPDO that is valid and stays valid (CiA 301: set bit 31
  first).

As in CANopenNode, a TPDO's CAN-ID is checked when the entry is valid (bit
31 clear): "0x80000000" (not valid, no identifier yet) may be written, and
the CAN-ID is checked once the entry is made valid.
"""

from __future__ import annotations

from collections.abc import Mapping

from canopen.sdo import SdoAbortedError

from toecan.protocol import SdoAbortCode

__all__ = [
    "RESTRICTED_CAN_IDS",
    "COB_INVALID",
    "COB_NO_RTR",
    "COB_EXTENDED",
    "SYNC_PRODUCER",
    "is_restricted",
    "check_tpdo_cob_id",
    "check_sync_cob_id",
    "count_sync",
]

#: CiA 301 Table 3: the 11-bit CAN-IDs no configurable COB-ID may use (inclusive ranges).
RESTRICTED_CAN_IDS: tuple[tuple[int, int], ...] = (
    (0x000, 0x000),
    (0x001, 0x07F),
    (0x101, 0x180),
    (0x581, 0x5FF),
    (0x601, 0x67F),
    (0x6E0, 0x6FF),
    (0x701, 0x77F),
    (0x780, 0x7FF),
)

COB_INVALID = 0x80000000
COB_NO_RTR = 0x40000000
SYNC_PRODUCER = 0x40000000  # 0x1005 bit 30: this device produces SYNC
COB_EXTENDED = 0x20000000
_ID_BITS_29 = 0x1FFFF800  # bits 11..28: only in a 29-bit identifier


def is_restricted(can_id: int) -> bool:
    """True for a CAN-ID of CiA 301 Table 3."""
    return any(lo <= can_id <= hi for lo, hi in RESTRICTED_CAN_IDS)


def _refuse(why: str) -> SdoAbortedError:
    err = SdoAbortedError(int(SdoAbortCode.VALUE_RANGE))
    err.reason = why  # type: ignore[attr-defined]  # for the device's log
    return err


def _check_id(can_id: int, in_use: Mapping[int, str]) -> None:
    if is_restricted(can_id):
        raise _refuse(f"CAN-ID 0x{can_id:03X} is restricted (CiA 301)")
    if can_id in in_use:
        raise _refuse(f"CAN-ID 0x{can_id:03X} is this device's {in_use[can_id]}")


def check_tpdo_cob_id(value: int, current: int, in_use: Mapping[int, str]) -> None:
    """A write of ``value`` to a TPDO's COB-ID (sub1) now holding ``current``; ``in_use``: the device's other
    CAN-IDs (id → what uses it). Raises ``SdoAbortedError`` 0x06090030 to refuse."""
    if value & COB_EXTENDED or value & _ID_BITS_29:
        raise _refuse("11-bit identifiers only")
    if value & COB_INVALID:
        return  # not valid: not on the bus; checked when made valid
    _check_id(value & 0x7FF, in_use)
    if not current & COB_INVALID and (value & 0x7FF) != (current & 0x7FF):
        raise _refuse("set bit 31 before changing a valid PDO's CAN-ID (CiA 301)")


def check_sync_cob_id(value: int, in_use: Mapping[int, str], *, producer: bool = False) -> None:
    """A write of ``value`` to 0x1005; ``producer``: the device may produce SYNC (bit 30)."""
    if value & COB_EXTENDED or value & _ID_BITS_29:
        raise _refuse("11-bit identifiers only")
    if value & SYNC_PRODUCER and not producer:
        raise _refuse("this device does not produce SYNC")
    _check_id(value & 0x7FF, in_use)


def count_sync(count: int, transmission_type: int) -> tuple[int, bool]:
    """One SYNC for a synchronous TPDO of type ``transmission_type`` (1..240) that has counted ``count`` since
    its last transmission (0 on entering OPERATIONAL): the new count and whether the TPDO is due now."""
    count += 1
    if count >= transmission_type:
        return 0, True
    return count, False
