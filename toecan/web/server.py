"""The web server: uvicorn running the application on a thread of its own, beside the master's threads.

``WebServer(feed, listen="8080")`` binds 127.0.0.1 unless a host is given
(``"0.0.0.0:8080"`` for a tablet on the shop's network); port 0 picks a free
one (tests). ``start()`` returns once it listens; ``url`` is the view-only
address, ``control_url`` the one with the run's token in its fragment (what
the terminal prints). ``stop()`` ends the pages' streams and the server.
The event loop is uvicorn's, on the ``toecan-web`` thread; the feed hands
readings to it (``LiveFeed.bind``), so no master thread ever waits for a page.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import threading
from collections.abc import Callable

from toecan.errors import ToecanError

from .app import make_app, new_token
from .feed import LiveFeed
from .operator import WebOperator

__all__ = ["WebServer", "WebError", "parse_listen", "DEFAULT_HOST"]

DEFAULT_HOST = "127.0.0.1"
log = logging.getLogger("toecan.web")


class WebError(ToecanError, RuntimeError):
    """The web server could not start (bad address, port in use); the message says which."""


def parse_listen(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` → (host, port); host 127.0.0.1 when not given, IPv6 as ``[::1]:8080``. ValueError if bad."""
    text = str(text).strip()
    host, port_text = DEFAULT_HOST, text
    if text.startswith("["):
        end = text.find("]:")
        if end < 0:
            raise ValueError(f"expected [HOST:]PORT (IPv6 as [::1]:8080), got {text!r}")
        host, port_text = text[1:end], text[end + 2:]
    elif ":" in text:
        host, port_text = text.rsplit(":", 1)
        if ":" in host:
            raise ValueError(f"an IPv6 host goes in brackets ([::1]:8080), got {text!r}")
    if not host:
        raise ValueError(f"empty host in {text!r}")
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"expected [HOST:]PORT with a port number, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"port must be 0..65535, got {port}")
    return host, port


class WebServer:
    """See the module docstring. ``operator``: the web operator (None: view-only page); ``abort``: what Cancel
    calls while no prompt is open (``AlignmentMaster.abort``)."""

    def __init__(self, feed: LiveFeed, listen: str = "8080", *, operator: WebOperator | None = None,
                 abort: Callable[[str], bool] | None = None, token: str | None = None) -> None:
        self.feed = feed
        self.operator = operator
        self.host, self.port = parse_listen(listen)
        self.token = token or new_token()
        names = {self.host.lower(), socket.gethostname().lower()}
        try:
            names.add(socket.getfqdn().lower())
        except OSError:
            pass
        self.app = make_app(feed, self.token, operator=operator, abort=abort, host_names=frozenset(names))
        self._thread: threading.Thread | None = None
        self._server: object | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._error: BaseException | None = None

    @property
    def url(self) -> str:
        """The view-only address (no token)."""
        host = self.host
        if host in ("0.0.0.0", "::"):
            host = socket.gethostname()
        if ":" in host:
            host = f"[{host}]"
        return f"http://{host}:{self.port}/"

    @property
    def control_url(self) -> str:
        """The address with the run's token (control): print it on the terminal only."""
        return f"{self.url}#token={self.token}"

    def start(self, timeout_s: float = 10.0) -> WebServer:
        import uvicorn

        config = uvicorn.Config(self.app, host=self.host, port=self.port, log_level="warning", access_log=False,
                                lifespan="off", timeout_graceful_shutdown=2, ws="none")
        server = uvicorn.Server(config)
        self._server = server
        started = threading.Event()

        def run() -> None:
            loop = asyncio.new_event_loop()
            self._loop = loop
            asyncio.set_event_loop(loop)
            self.feed.bind(loop)
            try:
                loop.run_until_complete(self._serve(server, started))
            except BaseException as exc:  # noqa: B036  # reported to start(), never lost
                self._error = exc
            finally:
                started.set()
                loop.close()

        self._thread = threading.Thread(target=run, name="toecan-web", daemon=True)
        self._thread.start()
        started.wait(timeout_s)
        if not server.started:
            why = self._error or "not listening in time"
            if isinstance(why, SystemExit):  # uvicorn exits when it cannot bind
                why = "the address is in use or not available"
            raise WebError(f"the web server could not listen on {self.host}:{self.port}: {why}")
        if self.port == 0:
            servers = getattr(server, "servers", [])
            for s in servers:
                for sock in s.sockets:
                    self.port = sock.getsockname()[1]
                    break
        return self

    @staticmethod
    async def _serve(server: object, started: threading.Event) -> None:
        import uvicorn

        assert isinstance(server, uvicorn.Server)
        task = asyncio.ensure_future(server.serve())
        while not server.started and not task.done():
            await asyncio.sleep(0.01)
        started.set()
        await task

    def stop(self) -> None:
        """End the pages' streams and the server (an open prompt ends the procedure, as a closed terminal does)."""
        if self.operator is not None:
            self.operator.close()
        loop, server = self._loop, self._server
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(self.feed.close_pages)
            except RuntimeError:
                pass
        if server is not None:
            server.should_exit = True  # type: ignore[attr-defined]
        if self._thread is not None:
            self._thread.join(timeout=10)

    def __enter__(self) -> WebServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
