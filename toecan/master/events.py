"""The master's events: what happened on the bus and in the procedure, as it happens.

Events are published on ``AlignmentMaster.events`` (a :class:`Stream`):
callbacks run on the thread that noticed (the Notifier thread for frames,
the supervisor thread for heartbeat loss, the caller's thread for procedure
steps), iterators anywhere.
"""

from __future__ import annotations

import enum
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

__all__ = ["EventKind", "MasterEvent"]


class EventKind(str, enum.Enum):
    """What an event is about."""

    NODE_BOOT = "node-boot"  # a boot-up message (real, or bogus: see data["bogus"])
    NODE_CONFIGURED = "node-configured"  # configured and started (data: calibration restored or not)
    NODE_LOST = "node-lost"  # heartbeat missing for the configured number of periods
    NODE_RETURNED = "node-returned"  # a lost/rebooted wheel is configured again and re-anchored
    NODE_STATE = "node-state"  # heartbeat NMT state changed (data: state)
    EMCY = "emcy"  # emergency message (data: code, register, text)
    STEP_STARTED = "step-started"  # a procedure step begins (data: step)
    STEP_DONE = "step-done"
    STEP_FAILED = "step-failed"  # data: error code, message
    PROMPT = "prompt"  # an instruction handed to the operator (data: instruction)
    PROGRESS = "progress"  # free-text progress within a step
    CALIBRATION_STORED = "calibration-stored"  # 0x2200 written and stored with 0x1010
    REANCHORED = "re-anchored"  # a returned wheel's heading continues from its last valid value
    INPUT_INVALID = "input-invalid"  # a wheel's sample refused (data: reason, detail, count): readings invalid
    WARNING = "warning"
    BUS_LOST = "bus-lost"  # the receive path found the bus gone (closed, interface down): data: error
    BUS_RESTORED = "bus-restored"  # the bus was reopened after a loss (data: attempts, down_s)
    PLC_LOST = "plc-lost"  # the lift controller's heartbeat stopped (0x1016 sub5)
    PLC_RETURNED = "plc-returned"  # its heartbeat is back


@dataclass(frozen=True)
class MasterEvent:
    """One event: kind, wheel (or None), a human message, wall time, and details in ``data``."""

    kind: EventKind
    message: str
    wheel: str | None = None
    node_id: int | None = None
    data: Mapping[str, Any] = field(default_factory=dict)
    t_s: float = field(default_factory=time.time)

    def __post_init__(self) -> None:
        object.__setattr__(self, "data", MappingProxyType(dict(self.data)))

    def __str__(self) -> str:
        who = f"{self.wheel} " if self.wheel else ""
        return f"[{self.kind.value}] {who}{self.message}"
