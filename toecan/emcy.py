"""CiA 301 emergency objects: the EMCY producer and the pre-defined error field 0x1003 of a node.

Both of toecan's devices (sensor node, master device) send EMCY on COB-ID
0x80 + node id (0x1014, const): 8 bytes, the error code (UNSIGNED16), the
error register 0x1001, manufacturer byte 0 (what the device's EDS says it
means) and four zero bytes. 0x1003 keeps the history, newest in sub1, at
most 8 entries of ``code | manufacturer byte << 16``; writing 0 to sub0
clears it, any other value is refused with 0x06090030. When the EMCY is
sent (not in STOPPED) is the NMT state's business (``toecan.nmt``); which
conditions exist and the error register are the device's own.

``guard_emcy_consumer`` protects the master's EMCY consumers of the wheel
sensors (canopen's ``EmcyConsumer``) from frames of another length.
"""

from __future__ import annotations

import logging
import struct
from typing import Any

from canopen.sdo import SdoAbortedError

from toecan.buslog import BusFaults, length_guarded
from toecan.protocol import FunctionCode, SdoAbortCode

__all__ = ["EmcyProducer", "HISTORY_LENGTH", "guard_emcy_consumer", "CONSUMER_FAULTS"]

log = logging.getLogger("toecan.emcy")

#: Entries 0x1003 keeps (sub1..sub8).
HISTORY_LENGTH = 8
_FRAME = struct.Struct("<HB5s")

#: EMCY frames of the wrong length received (any node may send them): counted, logged rate-limited.
CONSUMER_FAULTS = BusFaults(log, "EMCY consumer")


class EmcyProducer:
    """The EMCY frames and the 0x1003 history of node ``node_id`` (the owner serialises calls)."""

    def __init__(self, node_id: int) -> None:
        self.cob_id = FunctionCode.EMCY + node_id
        self._history: list[int] = []

    @property
    def history(self) -> list[int]:
        """0x1003 entries, newest first."""
        return list(self._history)

    def record(self, code: int, info: int = 0) -> None:
        """Enter an error into 0x1003 (newest first, the oldest beyond 8 dropped)."""
        self._history.insert(0, (int(code) & 0xFFFF) | ((int(info) & 0xFF) << 16))
        del self._history[HISTORY_LENGTH:]

    def clear(self) -> None:
        self._history.clear()

    def read_error_field(self, sub: int) -> int:
        """0x1003 ``sub``: sub0 the number of errors, sub n the n-th newest (0 beyond them)."""
        if sub == 0:
            return len(self._history)
        return self._history[sub - 1] if sub <= len(self._history) else 0

    def write_error_field(self, sub: int, value: int | float | bytes) -> None:
        """A write to 0x1003: only 0 to sub0 (clears the history); anything else 0x06090030."""
        if sub != 0 or value != 0:
            raise SdoAbortedError(int(SdoAbortCode.VALUE_RANGE))
        self._history.clear()

    def frame(self, code: int, register: int, info: int = 0) -> tuple[int, bytes]:
        """The EMCY frame (COB-ID, data) for ``code`` with error register ``register``, manufacturer byte ``info``."""
        return self.cob_id, _FRAME.pack(int(code) & 0xFFFF, int(register) & 0xFF, bytes([int(info) & 0xFF, 0, 0, 0, 0]))


def guard_emcy_consumer(network: Any, node: Any) -> None:
    """Put a length check in front of canopen's EMCY consumer of ``node`` (a ``RemoteNode``).

    canopen's ``EmcyConsumer.on_emcy`` unpacks 8 bytes from any frame on
    0x80 + id; a shorter one raises and canopen logs an ERROR per frame.
    An EMCY is 8 bytes (CiA 301); others are counted and logged rate-limited.
    """
    node.emcy.on_emcy = length_guarded(network, FunctionCode.EMCY + node.id, node.emcy.on_emcy, 8,
                                       CONSUMER_FAULTS, "EMCY")  # where RemoteNode.remove_network unsubscribes
