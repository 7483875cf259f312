"""What a procedure step may use of the master: the services, handed over by name.

``AlignmentMaster`` (``toecan.master.core``) owns the services and builds
one ``ProcedureContext`` for its ``Procedure`` (``toecan.master.procedure``).
The procedure gets exactly what its steps use and nothing else, the way
canopen's ``SdoBase(rx_cobid, tx_cobid, od)`` gets two COB-IDs and the
object dictionary rather than the node. So ``procedure`` never imports
``core`` and never reaches into the master's private attributes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from .config import MasterConfig
from .events import EventKind
from .operator import Operator
from .readings import ReadingsEngine
from .supervision import NodeLink

__all__ = ["EmitEvent", "ProcedureContext"]


class EmitEvent(Protocol):
    """Publish a ``MasterEvent`` (kind, text, the wheel it concerns, its data) to the master's event stream."""

    def __call__(self, kind: EventKind, message: str, wheel: str | None = None, **data: Any) -> None: ...


@dataclass(frozen=True)
class ProcedureContext:
    """The master's services a procedure step uses.

    ``links``: per wheel the SDO/NMT link to its sensor (a live view: the
    master fills it when it starts). ``engine``: the readings worker that owns
    the estimators (``call`` runs a function on it, ``wait_for`` waits on the
    live readings). ``operator`` and ``epoch`` are read when needed, not
    copied: an integrator may set ``master.operator`` at any time, and the
    ingest's SYNC epoch moves on with every SYNC.
    """

    config: MasterConfig
    engine: ReadingsEngine
    links: Mapping[str, NodeLink]
    operator: Callable[[], Operator | None]
    epoch: Callable[[], int]
    emit: EmitEvent
