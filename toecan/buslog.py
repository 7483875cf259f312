"""Bus-caused conditions: counted always, logged rate-limited, never at ERROR.

Any participant on a CAN bus can send a malformed frame or an SDO request
out of sequence, as often as it likes. Such frames say nothing about toecan's
own health, so they must not flood the log: each kind is counted and logged
at most once per ``interval_s`` (with the count since the last line).
``ERROR`` stays for toecan's own faults (an exception in its own code).
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any, Callable

__all__ = ["BusFaults", "length_guarded"]


class BusFaults:
    """Counters of bus-caused conditions by kind, with a rate-limited log line per kind."""

    def __init__(
        self,
        logger: logging.Logger,
        name: str,
        *,
        interval_s: float = 10.0,
        level: int = logging.WARNING,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.log = logger
        self.name = name
        self.interval_s = float(interval_s)
        self.level = level
        self._clock = clock
        self._lock = threading.Lock()
        self._counts: dict[str, int] = {}
        self._last_logged: dict[str, float] = {}
        self._unlogged: dict[str, int] = {}

    def note(self, kind: str, message: str, *args: object) -> None:
        """Count one ``kind``; log ``message % args`` unless this kind was logged less than ``interval_s`` ago."""
        now = self._clock()
        with self._lock:
            self._counts[kind] = self._counts.get(kind, 0) + 1
            last = self._last_logged.get(kind)
            if last is not None and now - last < self.interval_s:
                self._unlogged[kind] = self._unlogged.get(kind, 0) + 1
                return
            self._last_logged[kind] = now
            suppressed = self._unlogged.pop(kind, 0)
        if self.log.isEnabledFor(self.level):
            text = message % args if args else message
            more = f" ({suppressed} more since the last report)" if suppressed else ""
            self.log.log(self.level, "%s: %s%s", self.name, text, more)

    def count(self, kind: str) -> int:
        with self._lock:
            return self._counts.get(kind, 0)

    @property
    def counts(self) -> dict[str, int]:
        """A copy of all counters."""
        with self._lock:
            return dict(self._counts)


def length_guarded(
    network: Any, cob_id: int, consumer: Callable[[int, bytearray, float], None], length: int,
    faults: BusFaults, service: str,
) -> Callable[[int, bytearray, float], None]:
    """Subscribe, in place of canopen's ``consumer`` on ``cob_id``, one that passes on only ``length``-byte frames.

    canopen's consumers unpack a fixed number of bytes from any frame on their
    COB-ID; a shorter one raises and canopen logs an ERROR per frame, so any
    participant could flood the log. Frames of another length are counted in
    ``faults`` and logged rate-limited. Returns the new callback (the caller
    puts it where canopen unsubscribes it from).
    """

    def guarded(can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) != length:
            faults.note(f"0x{can_id:03X} length", "0x%03X: %s of %d bytes ignored (CiA 301: %d)",
                        can_id, service, len(data), length)
            return
        consumer(can_id, data, timestamp)

    try:
        network.unsubscribe(cob_id, consumer)
    except (KeyError, ValueError):
        pass
    network.subscribe(cob_id, guarded)
    return guarded
