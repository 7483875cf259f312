"""The SYNC producer: one SYNC frame (COB-ID 0x080, no data) every 1/rate seconds.

It uses python-can's ``send_periodic``: on SocketCAN that is the kernel's
broadcast manager (exact timing, no Python thread; the SYNC comes back to the
master's raw socket through the kernel loopback, so the ingest observes it in
frame order), elsewhere python-can's sending thread. Where the master cannot
observe its own frames (a ``virtual`` or ``udp_multicast`` bus opened
without ``receive_own_messages``) the thread calls ``on_sync`` just before
each send, which marks the epoch ("marked" mode, see ``toecan.master.ingest``).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

import can

from toecan.protocol import COB_SYNC

__all__ = ["SyncProducer", "bus_echoes_own_frames"]

log = logging.getLogger("toecan.master.sync")


def bus_echoes_own_frames(bus: can.BusABC) -> bool:
    """True when frames this bus object sends (and its broadcast manager's) come back to its receive queue.

    SocketCAN: the broadcast manager is another socket, so its SYNC comes
    back through the kernel loopback. Other interfaces: only with
    ``receive_own_messages``.
    """
    if getattr(bus, "channel_info", "").startswith("socketcan") or type(bus).__name__ == "SocketcanBus":
        return True
    return bool(getattr(bus, "receive_own_messages", False))


class SyncProducer:
    """Produce SYNC at ``rate_hz``; ``on_sync(t)`` is called before each send in marked mode."""

    def __init__(
        self,
        bus: can.BusABC,
        rate_hz: float,
        on_sync: Callable[[], None] | None = None,
    ) -> None:
        if not rate_hz > 0:
            raise ValueError(f"SYNC rate must be > 0 Hz, got {rate_hz!r}")
        self.bus = bus
        self.rate_hz = float(rate_hz)
        self.on_sync = on_sync
        self._task: can.broadcastmanager.CyclicSendTaskABC | None = None
        self._lock = threading.Lock()  # start/stop from the master and from its device's NMT handler
        self.sent = 0

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def running(self) -> bool:
        return self._task is not None

    def _modify(self, msg: can.Message) -> None:
        self.sent += 1
        if self.on_sync is not None:
            try:
                self.on_sync()
            except Exception:
                log.exception("SYNC epoch marker failed")

    def start(self) -> None:
        """Start producing (again); nothing when running."""
        with self._lock:
            self._start()

    def _start(self) -> None:
        if self._task is not None:
            return
        msg = can.Message(arbitration_id=COB_SYNC, data=b"", is_extended_id=False)
        if self.on_sync is not None:
            self._task = self.bus.send_periodic(msg, self.period_s, modifier_callback=self._modify)
        else:
            self._task = self.bus.send_periodic(msg, self.period_s)
        log.info("SYNC producer started at %.1f Hz (%s)", self.rate_hz, "marked" if self.on_sync else "observed")

    def stop(self) -> None:
        """Stop producing (``start`` resumes); nothing when stopped."""
        with self._lock:
            task, self._task = self._task, None
        if task is not None:
            try:
                task.stop()
            except Exception:  # the bus may already be shut down
                log.debug("stopping the SYNC task failed", exc_info=True)
            log.info("SYNC producer stopped")
