"""Which CAN bus a test uses, and a watcher for frames on it (readiness by boot-up frame).

Inside the vcan harness the bus is SocketCAN on the vcan interface: separate
processes share it. Elsewhere it is python-can's in-process ``virtual`` bus
with a channel name of its own, so tests never hear each other.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # python-can is imported only when a bus is opened
    import can


@dataclass(frozen=True)
class BusConfig:
    """A python-can interface and channel."""

    interface: str
    channel: str

    @property
    def crosses_processes(self) -> bool:
        """True when other processes can join this bus (SocketCAN), False for ``virtual``."""
        return self.interface == "socketcan"

    def bus_kwargs(self) -> dict[str, str]:
        return {"interface": self.interface, "channel": self.channel}

    def env(self) -> dict[str, str]:
        """python-can's environment configuration, for a child that opens ``can.Bus()`` unconfigured."""
        return {"CAN_INTERFACE": self.interface, "CAN_CHANNEL": self.channel}

    def open(self, **kwargs: Any) -> can.BusABC:
        """A new python-can bus on this interface and channel (close it, or use ``with``)."""
        from toecan.canbus import open_bus

        return open_bus(interface=self.interface, channel=self.channel, **kwargs)


class FrameWatcher:
    """Remembers the frames seen on a bus, optionally only some CAN ids (kernel-filtered).

    Open it before starting the process to wait for, then use
    ``ready=lambda: watcher.seen(0x700 + node_id)`` in :class:`CanProcess`.
    """

    def __init__(self, config: BusConfig, can_ids: Iterable[int] | None = None) -> None:
        ids = sorted(set(can_ids)) if can_ids is not None else None
        filters = None
        if ids is not None:
            filters = [
                {"can_id": i, "can_mask": 0x1FFFFFFF if i > 0x7FF else 0x7FF, "extended": i > 0x7FF} for i in ids
            ]
        self._bus = config.open(can_filters=filters)
        self._frames: list[can.Message] = []
        self._cond = threading.Condition()
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._run, name="FrameWatcher", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stopping.is_set():
            try:
                message = self._bus.recv(timeout=0.1)
            except Exception:  # the bus was closed under us during close()
                if self._stopping.is_set():
                    return
                raise
            if message is not None:
                with self._cond:
                    self._frames.append(message)
                    self._cond.notify_all()

    def frames(self, can_id: int | None = None) -> list[can.Message]:
        with self._cond:
            return [m for m in self._frames if can_id is None or m.arbitration_id == can_id]

    def seen(self, can_id: int) -> bool:
        return bool(self.frames(can_id))

    def wait_for(self, can_id: int, timeout_s: float = 10.0) -> can.Message:
        """The first frame with ``can_id``; ``TimeoutError`` naming the id if none arrives."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for message in self._frames:
                    if message.arbitration_id == can_id:
                        return message
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError(f"no frame with CAN id 0x{can_id:X} within {timeout_s:g} s")
                self._cond.wait(remaining)

    def close(self) -> None:
        self._stopping.set()
        self._thread.join(timeout=2)
        self._bus.shutdown()

    def __enter__(self) -> FrameWatcher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
