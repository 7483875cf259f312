"""CiA 301 producer heartbeat: frame 0x700 + node id carrying the NMT state, every 0x1017 ms.

Both of toecan's CANopen devices produce one: the wheel sensor (``toecan.node``)
and the master device (``toecan.master.device``). It is a periodic task of the
bus (canopen's ``Network.send_periodic``): on SocketCAN the kernel's broadcast
manager sends it, so a busy Python process does not delay it, and it ends
with the process's socket.
"""

from __future__ import annotations

import logging
from typing import Any

from toecan.buslog import BusFaults, length_guarded
from toecan.protocol import FunctionCode

__all__ = ["HeartbeatProducer", "guard_heartbeat_consumer", "CONSUMER_FAULTS"]

log = logging.getLogger("toecan.heartbeat")

#: Malformed heartbeats received (any node may send them): counted, logged rate-limited.
CONSUMER_FAULTS = BusFaults(log, "heartbeat consumer")


def guard_heartbeat_consumer(network: Any, node: Any) -> None:
    """Put a length check in front of canopen's heartbeat consumer of ``node`` (a ``RemoteNode``).

    canopen's ``NmtMaster.on_heartbeat`` unpacks one byte from any frame on
    0x700 + id; a 0-byte frame raises, and canopen's listener logs that at
    ERROR, once per frame: any bus participant could flood the log. A
    heartbeat is exactly one byte (CiA 301); others are counted in
    ``CONSUMER_FAULTS`` and logged rate-limited.
    """
    node.nmt.on_heartbeat = length_guarded(network, FunctionCode.HEARTBEAT + node.id, node.nmt.on_heartbeat, 1,
                                           CONSUMER_FAULTS, "heartbeat")  # where remove_network unsubscribes


class HeartbeatProducer:
    """One node's heartbeat task; the owner calls it under its own lock."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._task: Any = None  # canopen PeriodicMessageTask

    @property
    def running(self) -> bool:
        return self._task is not None

    def start(self, network: Any, node_id: int, period_ms: int, state: int) -> None:
        """(Re)start at ``period_ms`` with ``state`` in the frame; a period of 0 only stops it (0x1017 = 0: off)."""
        self.stop()
        if period_ms > 0:
            self._task = network.send_periodic(FunctionCode.HEARTBEAT + node_id, bytes([state]), period_ms / 1000.0)

    def update(self, state: int) -> None:
        """The NMT state changed: the next heartbeats carry it."""
        if self._task is not None:
            try:
                self._task.update(bytes([state]))
            except Exception:
                log.exception("%s: heartbeat update failed", self.name)

    def stop(self) -> None:
        task, self._task = self._task, None
        if task is not None:
            try:
                task.stop()
            except Exception:  # the bus may be shut down already
                log.debug("%s: stopping the heartbeat failed", self.name, exc_info=True)
