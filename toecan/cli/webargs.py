"""The web view's options, shared by ``toecan master`` and ``toecan demo``: ``--web [HOST:]PORT``, ``--web-linger``.

Thin over :class:`toecan.web.session.WebSession`. The page's address is
printed on stderr (stdout stays the report's): the view-only one and the one
with the run's control token in its fragment. Without a host the server binds
127.0.0.1 (this machine only); ``--web 0.0.0.0:8080`` serves the shop's network.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from toecan.cli.common import Interrupted, UsageError, check_number, stop_on_signals

__all__ = ["add_web_arguments", "check_web_arguments", "web_session_from_args", "units_from_args"]


def add_web_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("web view (the technician's screen in a browser; needs the web extra)")
    g.add_argument("--web", metavar="[HOST:]PORT",
                   help="serve the live view on this port (host 127.0.0.1 unless given, e.g. 0.0.0.0:8080 for a "
                        "tablet on the shop's network); the terminal prints its address with the control token")
    g.add_argument("--web-linger", type=float, metavar="S",
                   help="with --web: keep serving the page (verdict, report downloads) this many seconds after "
                        "the run (default: until Ctrl-C or SIGTERM)")


def check_web_arguments(args: argparse.Namespace) -> None:
    """``UsageError`` for a bad ``--web``, an ``--operator web`` without it, a ``--web-linger`` without it."""
    if args.web is not None:
        try:
            from toecan.web.server import parse_listen
        except ImportError as exc:  # the web extra is not installed: say so before anything starts
            raise UsageError(f"--web needs the web extra: pip install 'toecan[web]' ({exc})") from None
        try:
            parse_listen(args.web)
        except ValueError as exc:
            raise UsageError(f"--web: {exc}") from None
    check_number(args.web_linger, "--web-linger", minimum=0, unit=" seconds")
    if args.web_linger is not None and args.web is None:
        raise UsageError("--web-linger applies only with --web")
    if getattr(args, "operator", None) == "web" and args.web is None:
        raise UsageError("--operator web needs --web [HOST:]PORT (the page is the technician)")


def units_from_args(args: argparse.Namespace) -> Any:
    """``toecan.web.view.Units`` of ``--units``/``--rim-diameter-mm``."""
    from toecan.web.view import Units

    return Units(getattr(args, "units", "deg"), getattr(args, "rim_diameter_mm", None))


def web_session_from_args(args: argparse.Namespace, spec: Any, prog: str, title: str) -> Any:
    """The started session of ``--web`` (None without it); prints its addresses on stderr."""
    if args.web is None:
        return None
    from toecan.web.session import WebSession

    session = WebSession(args.web, spec=spec, units=units_from_args(args), control=args.operator == "web",
                         title=title).start()
    url = session.server.url
    print(f"toecan {prog}: live view on {url} (view only)", file=sys.stderr, flush=True)
    if session.web_operator is not None:
        print(f"toecan {prog}: technician's page (control, keep it to yourself): {session.server.control_url}",
              file=sys.stderr, flush=True)
    return session


def linger(session: Any, args: argparse.Namespace, prog: str) -> None:
    """After the run: keep the page up for ``--web-linger`` seconds, or until interrupted (Ctrl-C, SIGTERM)."""
    if session is None:
        return
    if args.web_linger is None:
        print(f"toecan {prog}: the page stays on {session.server.url} until Ctrl-C", file=sys.stderr, flush=True)
    try:
        with stop_on_signals():
            session.linger(args.web_linger)
    except (KeyboardInterrupt, Interrupted):
        pass
