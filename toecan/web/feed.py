"""The page's feed: the master's events and live readings, the operator's prompt and the report, fanned out to pages.

Producers are the master's threads (the readings worker publishes a live
reading, any thread an event) and the web operator (the procedure's
thread). They must never wait for a page: ``on_reading`` only notes the
reading and asks the server's event loop to take it (one
``call_soon_threadsafe`` per reading, whatever the number of pages; a
reading not yet taken is replaced by the next one, since only the latest
is worth showing). The loop turns it into the page's JSON once
(``toecan.web.view``) and hands the same text to every page's queue. A page
that falls behind loses its oldest messages, never stalls the others.

The state a newly opened page needs (the step, the prompt, the progress,
the errors, the verdict) is kept here and sent first, so a page opened in the
middle of a procedure shows what the terminal shows.
"""

from __future__ import annotations

import asyncio
import json
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from toecan.master import EventKind, LiveReading, MasterEvent
from toecan.spec import VehicleSpec

from .view import Units, event_view, reading_view, result_view

if TYPE_CHECKING:
    from toecan.master import AlignmentMaster
    from toecan.report import AlignmentReport

__all__ = ["LiveFeed"]

log = logging.getLogger("toecan.web")

#: Events listed as errors and warnings on the page (in the terminal's words).
ERROR_KINDS = (EventKind.STEP_FAILED, EventKind.WARNING, EventKind.EMCY, EventKind.NODE_LOST,
               EventKind.INPUT_INVALID, EventKind.BUS_LOST, EventKind.PLC_LOST)
#: How many messages a page may have waiting before its oldest are dropped.
CLIENT_QUEUE = 256


class LiveFeed:
    """State and fan-out of what the page shows; see the module docstring.

    ``spec`` and ``units`` shape the gauges; ``title`` heads the page.
    """

    def __init__(self, spec: VehicleSpec | None = None, units: Units | None = None, title: str = "toecan") -> None:
        self.spec = spec
        self.units = units if units is not None else Units()
        self._lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._clients: set[asyncio.Queue[str | None]] = set()  # touched on the loop's thread only
        self._pending: tuple[LiveReading, float] | None = None
        self._scheduled = False
        self._latest: dict[str, Any] | None = None
        self._latest_json: str | None = None
        self.readings_sent = 0
        self.report_html: str | None = None
        self.report_json: str | None = None
        self._state: dict[str, Any] = {
            "type": "state", "title": title, "units": self.units.units, "units_note": self.units.note(),
            "spec": spec.name if spec is not None else None,
            "step": None, "step_line": None, "instruction": None, "progress": None, "prompt": None,
            "errors": [], "log": [], "report": None, "final": None, "failure": None, "ended": False,
        }
        self._errors: deque[str] = deque(maxlen=30)
        self._log: deque[str] = deque(maxlen=200)
        self._removers: list[Callable[[], None]] = []

    # -- wiring -------------------------------------------------------------------------------

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        """The server's event loop (its thread delivers to pages); a reading noted before is delivered now."""
        with self._lock:
            self._loop = loop
            pending = self._pending is not None and not self._scheduled
            if pending:
                self._scheduled = True
        if pending:
            loop.call_soon_threadsafe(self._take_reading)

    def attach(self, master: AlignmentMaster) -> LiveFeed:
        """Follow ``master``'s events and live readings (public API only: ``on_event``, ``on_reading``)."""
        self._removers.append(master.on_event(self.on_event))
        self._removers.append(master.on_reading(self.on_reading))
        return self

    def detach(self) -> None:
        for remove in self._removers:
            remove()
        self._removers.clear()

    # -- producers (any thread; never blocking) ----------------------------------------------

    def on_reading(self, reading: LiveReading) -> None:
        """A live reading (the readings worker's thread): noted, taken by the loop."""
        now = time.time()
        with self._lock:
            self._pending = (reading, now)
            if self._scheduled or self._loop is None:
                return
            self._scheduled = True
            loop = self._loop
        try:
            loop.call_soon_threadsafe(self._take_reading)
        except RuntimeError:  # the loop closed (server stopped): nothing to deliver to
            pass

    def on_event(self, ev: MasterEvent) -> None:
        """A master event: the page's state follows it; every page gets it."""
        view = event_view(ev)
        with self._lock:
            st = self._state
            if ev.kind is EventKind.STEP_STARTED:
                st["step"] = ev.data.get("step") or ev.message
                st["step_line"] = f"step: {ev.message}"
                st["progress"] = None
                st["instruction"] = None
            elif ev.kind in (EventKind.STEP_DONE, EventKind.STEP_FAILED):
                st["step"] = None
                st["step_line"] = ev.message if ev.kind is EventKind.STEP_DONE else f"{view['step']} failed"
                st["progress"] = None
                st["instruction"] = None
            elif ev.kind is EventKind.PROMPT:
                st["instruction"] = f"technician: {ev.message}"
            elif ev.kind is EventKind.PROGRESS:
                st["progress"] = {"message": ev.message, "fraction": view["fraction"]}
            if ev.kind in ERROR_KINDS:
                self._errors.append(view["line"])
                st["errors"] = list(self._errors)
            if not (ev.kind is EventKind.PROGRESS and view["fraction"] is not None):
                self._log.append(view["line"])
                st["log"] = list(self._log)
            view["state"] = self._public_state()
        self._send(view)

    def set_prompt(self, prompt: dict[str, Any] | None) -> None:
        """What the operator waits for (id, kind, text, buttons), or None once answered."""
        with self._lock:
            self._state["prompt"] = prompt
        self._send({"type": "prompt", "prompt": prompt})

    def set_report(self, report: AlignmentReport) -> None:
        """The procedure's report: verdict on the page, HTML and JSON to download."""
        units = self.units
        html = report.to_html(units=units.units, rim_diameter_mm=units.d_mm)
        text = report.to_json()
        verdict = report.verdict("after")
        final = result_view(report.after, self.spec, units)
        with self._lock:
            self.report_html, self.report_json = html, text
            self._state["report"] = verdict
            self._state["final"] = final
        self._send({"type": "report", "report": verdict, "final": final})

    def set_failure(self, message: str) -> None:
        """The run failed: ``message`` in the terminal's words."""
        with self._lock:
            self._state["failure"] = message
            self._errors.append(message)
            self._state["errors"] = list(self._errors)
        self._send({"type": "failure", "failure": message})

    def end(self) -> None:
        """No more live readings (the master closed): pages stop showing numbers as live."""
        with self._lock:
            self._state["ended"] = True
            self._state["prompt"] = None
        self._send({"type": "ended"})

    # -- the loop's side ----------------------------------------------------------------------

    def _public_state(self) -> dict[str, Any]:
        return {k: self._state[k] for k in ("step", "step_line", "instruction", "progress", "errors")}

    def _send(self, message: dict[str, Any]) -> None:
        text = json.dumps(message, ensure_ascii=False)
        with self._lock:
            loop = self._loop
        if loop is None:
            return
        try:
            loop.call_soon_threadsafe(self._broadcast, text)
        except RuntimeError:
            pass

    def _take_reading(self) -> None:
        with self._lock:
            pending, self._pending = self._pending, None
            self._scheduled = False
        if pending is None:
            return
        reading, published = pending
        try:
            view = reading_view(reading, self.spec, self.units)
            view["published_ms"] = published * 1e3
            text = json.dumps(view, ensure_ascii=False, allow_nan=False)
        except Exception:  # a bug in the view must not end the feed
            log.exception("cannot show a live reading")
            return
        self._latest, self._latest_json = view, text
        self.readings_sent += 1
        self._broadcast(text)

    def _broadcast(self, text: str) -> None:
        for q in list(self._clients):
            while True:
                try:
                    q.put_nowait(text)
                    break
                except asyncio.QueueFull:
                    try:
                        q.get_nowait()
                    except asyncio.QueueEmpty:
                        pass

    def connect(self) -> tuple[asyncio.Queue[str | None], str]:
        """A new page (on the loop's thread): its queue and the state to send first (with the latest reading)."""
        q: asyncio.Queue[str | None] = asyncio.Queue(CLIENT_QUEUE)
        self._clients.add(q)
        with self._lock:
            snapshot = dict(self._state)
        snapshot["reading"] = self._latest
        return q, json.dumps(snapshot, ensure_ascii=False, allow_nan=False)

    def disconnect(self, q: asyncio.Queue[str | None]) -> None:
        self._clients.discard(q)

    @property
    def pages(self) -> int:
        """How many pages are connected now."""
        return len(self._clients)

    def latest_reading(self) -> dict[str, Any] | None:
        """The latest reading as the pages got it (the API's ``/api/reading``)."""
        return self._latest

    def close_pages(self) -> None:
        """End every page's stream (on the loop's thread; the server is stopping)."""
        for q in list(self._clients):
            try:
                q.put_nowait(None)
            except asyncio.QueueFull:
                q.get_nowait()
                q.put_nowait(None)

    def state(self) -> dict[str, Any]:
        with self._lock:
            return dict(self._state)
