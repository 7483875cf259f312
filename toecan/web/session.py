"""One run served on the web: the feed, the server and (with ``--operator web``) the web operator, for the CLI.

``toecan master --web`` and ``toecan demo --web`` are thin over this:
``WebSession(listen, spec=…, units=…, control=…)`` starts the server (so its
URL can be printed before the bus is opened), ``attach(master)`` follows
the master once it exists, ``operator(master, hands)`` is the operator factory
the run takes, ``finish(report)`` / ``fail(message)`` show the end, and
``linger`` keeps the page up for the technician to download the report.
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING

from toecan.spec import VehicleSpec

from .feed import LiveFeed
from .operator import WebOperator
from .server import WebServer
from .view import Units

if TYPE_CHECKING:
    from toecan.master import AlignmentMaster, Operator
    from toecan.report import AlignmentReport

__all__ = ["WebSession"]


class WebSession:
    """See the module docstring. ``control``: the page is the operator (else it only watches)."""

    def __init__(self, listen: str, *, spec: VehicleSpec | None = None, units: Units | None = None,
                 control: bool = False, title: str = "toecan live alignment") -> None:
        self.feed = LiveFeed(spec, units, title=title)
        self.web_operator = WebOperator(self.feed) if control else None
        self._master: AlignmentMaster | None = None
        self.server = WebServer(self.feed, listen, operator=self.web_operator, abort=self._abort)

    def _abort(self, reason: str) -> bool:
        return self._master.abort(reason) if self._master is not None else False

    def start(self) -> WebSession:
        self.server.start()
        return self

    def attach(self, master: AlignmentMaster) -> None:
        """Follow ``master`` (its events and readings) and let Cancel stop its running step."""
        self._master = master
        self.feed.attach(master)

    def operator(self, master: AlignmentMaster, hands: Operator | None = None) -> Operator:
        """The run's operator: the web operator (with ``hands`` moving simulated sensors), else ``hands``."""
        self.attach(master)
        if self.web_operator is None:
            if hands is None:
                raise ValueError("a view-only web session needs another operator (hands)")
            return hands
        self.web_operator.hands = hands
        return self.web_operator

    def wait_start(self) -> None:
        """With control: wait for Start on the page (``ProcedureAborted`` on Cancel); else return at once."""
        if self.web_operator is not None:
            self.web_operator.wait_start()

    def finish(self, report: AlignmentReport) -> None:
        self.feed.set_report(report)
        self.feed.end()

    def fail(self, message: str) -> None:
        self.feed.set_failure(message)
        self.feed.end()

    def linger(self, seconds: float | None, stop: threading.Event | None = None) -> None:
        """Keep serving for ``seconds`` (None: until ``stop`` is set or an interruption is raised)."""
        (stop or threading.Event()).wait(seconds)

    def close(self) -> None:
        self.feed.detach()
        self.server.stop()

    def __enter__(self) -> WebSession:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
