"""The web application (Starlette): the page, its Server-Sent Events feed, the API, the control requests.

Routes:

- ``GET /``: the page (``static/index.html`` with the report's top-view SVG
  as its drawing; the page's script fills in every number with
  ``textContent``/``setAttribute``, never HTML of data).
- ``GET /events``: Server-Sent Events, one JSON object per message
  (``toecan.web.feed``): the state first, then events, readings, prompts.
- ``GET /api/state``, ``GET /api/reading``: the same JSON on request.
- ``GET /report.html``, ``GET /report.json``: the report once the procedure
  is done (downloads).
- ``POST /api/answer`` (``{"id": n, "answer": "done" | "cancel"}``) and
  ``POST /api/cancel``: control.

Security. Control needs the run's token (``secrets.token_urlsafe``), sent by
the page in the ``X-Toecan-Token`` header; the page has it from the URL's
fragment (``#token=…``), which browsers never send to a server, so it stays
out of logs and Referer headers. Without it the page is view-only and
control is refused (403). Requests that change state are POST only, with
that custom header (a cross-site form or image cannot send one; a
cross-site script needs a CORS preflight, which is never granted); an
``Origin`` other than the server's own and ``Sec-Fetch-Site: cross-site``
are refused too. Every request's ``Host`` must name this server (an IP
literal, ``localhost`` or the bound name), against DNS rebinding. Responses
carry a Content-Security-Policy that allows only the page's own script.
"""

from __future__ import annotations

import asyncio
import ipaddress
import json
import secrets
from collections.abc import AsyncIterator, Callable
from importlib import resources
from typing import Any

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import JSONResponse, PlainTextResponse, Response, StreamingResponse
from starlette.routing import Route

from toecan.alignment import WHEELS, truth_result
from toecan.report import AlignmentReport

from .feed import LiveFeed
from .operator import WebOperator

__all__ = ["TOKEN_HEADER", "make_app", "new_token", "host_allowed"]

TOKEN_HEADER = "X-Toecan-Token"
_CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self'; connect-src 'self'; "
        "base-uri 'none'; form-action 'none'; frame-ancestors 'none'")
_HEADERS = {"Content-Security-Policy": _CSP, "X-Content-Type-Options": "nosniff", "Referrer-Policy": "no-referrer",
            "Cache-Control": "no-store"}
_STATIC = {"app.js": "text/javascript; charset=utf-8", "app.css": "text/css; charset=utf-8"}
#: How often an idle event stream gets a comment line (keeps proxies and the browser from timing it out).
KEEPALIVE_S = 10.0


def new_token() -> str:
    """A per-run control token (128 bits, URL-safe)."""
    return secrets.token_urlsafe(16)


def host_allowed(host_header: str, names: frozenset[str]) -> bool:
    """Whether a ``Host`` header names this server: an IP literal, ``localhost`` or one of ``names``."""
    host = host_header.strip().lower()
    if not host:
        return False
    if host.startswith("["):  # [v6]:port
        end = host.find("]")
        if end < 0:
            return False
        name = host[1:end]
    else:
        name = host.rsplit(":", 1)[0] if host.count(":") == 1 else host
    if name in ("localhost",) or name in names:
        return True
    try:
        ipaddress.ip_address(name)
        return True
    except ValueError:
        return False


def _static(name: str) -> str:
    return (resources.files("toecan.web") / "static" / name).read_text(encoding="utf-8")


def _initial_svg() -> str:
    """The report's top view (all wheels straight, no spec) as the page's drawing; the script moves it."""
    zero = {w: 0.0 for w in WHEELS}
    return AlignmentReport(truth_result(zero, zero)).to_svg(standalone=False)


def make_app(
    feed: LiveFeed,
    token: str,
    *,
    operator: WebOperator | None = None,
    abort: Callable[[str], bool] | None = None,
    host_names: frozenset[str] = frozenset(),
) -> Starlette:
    """The application for one run. ``operator``: the web operator whose prompts the page answers (None:
    the page only watches); ``abort``: stops a running step (``AlignmentMaster.abort``) on Cancel while no
    prompt is open; ``host_names``: names besides IP literals and localhost that ``Host`` may give."""
    page = _static("index.html").replace("<!--TOP-VIEW-->", _initial_svg())
    scripts = {name: _static(name) for name in _STATIC}

    def refused(status: int, message: str) -> JSONResponse:
        return JSONResponse({"error": message}, status_code=status, headers=_HEADERS)

    def check_host(request: Request) -> JSONResponse | None:
        if not host_allowed(request.headers.get("host", ""), host_names):
            return refused(421, "this server does not serve that host name")
        return None

    def check_control(request: Request) -> JSONResponse | None:
        bad = check_host(request)
        if bad is not None:
            return bad
        host = request.headers.get("host", "")
        origin = request.headers.get("origin")
        if origin is not None and origin.lower() not in (f"http://{host}".lower(), f"https://{host}".lower()):
            return refused(403, "cross-site request refused")
        if request.headers.get("sec-fetch-site", "same-origin") not in ("same-origin", "none"):
            return refused(403, "cross-site request refused")
        given = request.headers.get(TOKEN_HEADER.lower(), "")
        if not given or not secrets.compare_digest(given.encode(), token.encode()):
            return refused(403, "control needs this run's token (open the URL printed on the terminal)")
        return None

    async def index(request: Request) -> Response:
        bad = check_host(request)
        if bad is not None:
            return bad
        return Response(page, media_type="text/html; charset=utf-8", headers=_HEADERS)

    async def static(request: Request) -> Response:
        bad = check_host(request)
        if bad is not None:
            return bad
        name = request.path_params["name"]
        if name not in scripts:
            return PlainTextResponse("not found", status_code=404, headers=_HEADERS)
        return Response(scripts[name], media_type=_STATIC[name], headers=_HEADERS)

    async def events(request: Request) -> Response:
        bad = check_host(request)
        if bad is not None:
            return bad
        q, snapshot = feed.connect()

        async def stream() -> AsyncIterator[str]:
            try:
                yield f"retry: 1000\ndata: {snapshot}\n\n"
                while True:
                    try:
                        text = await asyncio.wait_for(q.get(), KEEPALIVE_S)
                    except asyncio.TimeoutError:
                        yield ": keep-alive\n\n"
                        continue
                    if text is None:
                        return
                    yield f"data: {text}\n\n"
            finally:
                feed.disconnect(q)

        return StreamingResponse(stream(), media_type="text/event-stream",
                                 headers={**_HEADERS, "X-Accel-Buffering": "no"})

    async def state(request: Request) -> Response:
        bad = check_host(request)
        if bad is not None:
            return bad
        st = feed.state()
        st["control"] = operator is not None
        return JSONResponse(st, headers=_HEADERS)

    async def reading(request: Request) -> Response:
        bad = check_host(request)
        if bad is not None:
            return bad
        latest = feed.latest_reading()
        if latest is None:
            return refused(404, "no live reading yet")
        return Response(json.dumps(latest, allow_nan=False), media_type="application/json", headers=_HEADERS)

    def report(kind: str) -> Callable[[Request], Any]:
        async def handler(request: Request) -> Response:
            bad = check_host(request)
            if bad is not None:
                return bad
            body = feed.report_html if kind == "html" else feed.report_json
            if body is None:
                return refused(404, "no report yet: the procedure has not finished")
            media = "text/html; charset=utf-8" if kind == "html" else "application/json"
            headers = {**_HEADERS, "Content-Disposition": f'attachment; filename="toecan-report.{kind}"',
                       # the report's own inline CSS, nothing else; never a script
                       "Content-Security-Policy": "default-src 'none'; style-src 'unsafe-inline'; sandbox"}
            return Response(body, media_type=media, headers=headers)

        return handler

    async def answer(request: Request) -> Response:
        bad = check_control(request)
        if bad is not None:
            return bad
        if operator is None:
            return refused(409, "this run's technician is not the web page (--operator web)")
        try:
            body = await request.json()
            pid, what = int(body["id"]), str(body["answer"])
        except (ValueError, KeyError, TypeError):
            return refused(400, 'expected {"id": <prompt id>, "answer": "done" or "cancel"}')
        try:
            ok = operator.answer(pid, what)
        except ValueError as exc:
            return refused(400, str(exc))
        if not ok:
            return refused(409, "that prompt is no longer open")
        return JSONResponse({"ok": True}, headers=_HEADERS)

    async def cancel(request: Request) -> Response:
        bad = check_control(request)
        if bad is not None:
            return bad
        if operator is None:
            return refused(409, "this run's technician is not the web page (--operator web)")
        prompt = operator.prompt
        if prompt is not None and operator.answer(int(prompt["id"]), "cancel"):
            return JSONResponse({"ok": True, "cancelled": "prompt"}, headers=_HEADERS)
        if abort is not None and abort("aborted by the technician"):
            return JSONResponse({"ok": True, "cancelled": "step"}, headers=_HEADERS)
        return refused(409, "nothing to cancel")

    routes = [
        Route("/", index),
        Route("/static/{name}", static),
        Route("/events", events),
        Route("/api/state", state),
        Route("/api/reading", reading),
        Route("/report.html", report("html")),
        Route("/report.json", report("json")),
        Route("/api/answer", answer, methods=["POST"]),
        Route("/api/cancel", cancel, methods=["POST"]),
    ]
    return Starlette(routes=routes)
