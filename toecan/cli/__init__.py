"""The ``toecan`` command: one module per subcommand, each a thin layer over the API.

Each subcommand module defines ``register(subparsers)``, which adds its parser
and sets ``func`` to a callable ``(args) -> int`` (the exit status, by the one
rule of ``toecan.cli.common``: 0 ok, 1 runtime failure, 2 usage, 130 interrupted).
Without ``-v`` python-can's and canopen's own log lines are hidden: toecan
reports what failed in one line.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from typing import Sequence

from toecan import __version__
from toecan.cli.common import EXIT_INTERRUPTED, EXIT_USAGE, Interrupted, quiet_libraries, restore_libraries, silence_stdout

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
        except ModuleNotFoundError as exc:
            if exc.name != f"toecan.cli.{name}":
                raise
            continue
        module.register(sub)
        # -v also after the subcommand (`toecan demo -v`); SUPPRESS keeps a -v given before it
        sub.choices[name].add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS,
                                       help="more log output, library messages included (-v info, -vv debug)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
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
