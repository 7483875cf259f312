"""The ``toecan`` command: one module per subcommand, each a thin layer over the API.

Each subcommand module defines ``register(subparsers)``, which adds its parser
and sets ``func`` to a callable ``(args) -> int`` (the exit status, by the one
rule of ``toecan.cli.common``: 0 ok, 1 runtime failure, 2 usage, 130 interrupted).
Without ``-v`` python-can's and canopen's own log lines are hidden: toecan
reports what failed in one line. A subcommand whose module fails to import
(a missing dependency, a broken install) stays listed in ``--help`` as
unavailable, and using it says why in one line (exit 1); the others work.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from typing import Any, Sequence

from toecan import __version__
from toecan.cli.common import (
    EXIT_FAILURE,
    EXIT_INTERRUPTED,
    EXIT_USAGE,
    Interrupted,
    fail,
    quiet_libraries,
    restore_libraries,
    silence_stdout,
)

# Subcommand modules under toecan.cli, in the order ``toecan --help`` lists them.
SUBCOMMANDS = ("demo", "sim", "master", "dump")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="toecan",
        description="Wheel-alignment (toe) inspection with inertial wheel sensors on CANopen.",
    )
    parser.add_argument("--version", action="version", version=f"toecan {__version__}")
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more log output (-v info, -vv debug)"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f"toecan.cli.{name}")
        except Exception as exc:  # a broken subcommand must not take the others (or --help) with it
            _register_unavailable(sub, name, exc)
            continue
        module.register(sub)
        # -v also after the subcommand (`toecan demo -v`); SUPPRESS keeps a -v given before it
        sub.choices[name].add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS,
                                       help="more log output, library messages included (-v info, -vv debug)")
    return parser


def _register_unavailable(sub: Any, name: str, exc: Exception) -> None:
    """List a subcommand whose module failed to import; using it prints why in one line and exits 1."""
    why = f"{type(exc).__name__}: {exc}"
    p = sub.add_parser(name, help=f"(unavailable: its module failed to import: {why})", add_help=False)
    p.set_defaults(unavailable=True, func=lambda args: fail(name, f"this subcommand is unavailable: importing toecan.cli.{name} "
                                                f"failed: {why}", EXIT_FAILURE))


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra and not getattr(args, "unavailable", False):  # what parse_args does; an unavailable one takes any
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    level = (logging.WARNING, logging.INFO, logging.DEBUG)[min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    library_levels = quiet_libraries(args.verbose)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return int(args.func(args) or 0)
    except (KeyboardInterrupt, Interrupted):
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # `toecan dump … | head` closes the pipe early; that is not an error.
        silence_stdout()
        return 0
    finally:
        restore_libraries(library_levels)
