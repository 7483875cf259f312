"""What every ``toecan`` subcommand shares: the exit-status rule, argument checks, signals, quiet libraries, progress.

One rule for all subcommands (``EXIT_STATUS_HELP`` states it in each
``--help``): 0 success, 1 a runtime failure (the bus, the procedure, an
output file), 2 a usage error (bad arguments or input files, found before
any work starts), 130 interrupted (Ctrl-C or SIGTERM). A usage check raises
``UsageError``; ``fail`` prints the one line ``toecan <cmd>: error: …``.
"""

from __future__ import annotations

import _thread
import argparse
import contextlib
import logging
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from toecan.errors import ToecanError

__all__ = [
    "EXIT_OK",
    "EXIT_FAILURE",
    "EXIT_USAGE",
    "EXIT_INTERRUPTED",
    "EXIT_STATUS_HELP",
    "UsageError",
    "Interrupted",
    "fail",
    "parse_node_ids",
    "check_number",
    "check_output_file",
    "check_input_file",
    "check_interface",
    "load_spec",
    "check_grade",
    "interrupted",
    "positive_int",
    "add_bus_arguments",
    "bus_kwargs_from_args",
    "stop_on_signals",
    "silence_stdout",
    "quiet_libraries",
    "restore_libraries",
    "StatusLine",
    "PipeGuard",
]

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

EXIT_STATUS_HELP = """\
exit status:
  0    success
  1    runtime failure (the CAN bus, the procedure, writing an output file)
  2    usage error (bad arguments or input files; checked before any work starts)
  130  interrupted (Ctrl-C, SIGTERM)
"""

#: Loggers of the libraries under toecan: their messages repeat what toecan reports in one line.
LIBRARY_LOGGERS = ("can", "canopen")


class UsageError(ToecanError, ValueError):
    """A bad argument or input file: exit status 2, reported before any work starts."""


class Interrupted(BaseException):
    """A signal (SIGTERM, SIGINT) asked the command to stop: unwind, clean up, exit 130.

    A ``BaseException`` like ``KeyboardInterrupt``: the handler runs wherever
    the main thread is, an event callback too, whose ``except Exception``
    must not swallow it.
    """

    def __init__(self, signame: str) -> None:
        super().__init__(signame)
        self.signame = signame


def fail(prog: str, message: str, status: int = EXIT_FAILURE, stream: IO[str] | None = None) -> int:
    """Print ``toecan <prog>: error: <message>`` on stderr and return ``status``."""
    out = stream if stream is not None else sys.stderr
    try:
        out.write(f"toecan {prog}: error: {message}\n")
        out.flush()
    except (BrokenPipeError, ValueError):  # stderr closed: the status still says it
        pass
    return status


def parse_node_ids(text: str, *, count: int | None = None, option: str = "--node-ids") -> list[int]:
    """``"1,2,0x3"`` → ``[1, 2, 3]``: CANopen ids 1..127, distinct, not the master's (0x10); ``UsageError`` else."""
    from toecan.protocol import MASTER_NODE_ID

    try:
        ids = [int(x.strip(), 0) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"{option} must be comma separated integers, got {text!r}") from None
    if count is not None and len(ids) != count:
        raise UsageError(f"{option} needs {count} ids, got {len(ids)}")
    bad = [i for i in ids if not 1 <= i <= 127]
    if bad:
        raise UsageError(f"{option}: node ids are 1..127, got {', '.join(map(str, bad))}")
    if MASTER_NODE_ID in ids:
        raise UsageError(f"{option}: node id {MASTER_NODE_ID} (0x{MASTER_NODE_ID:02X}) is the alignment master's own")
    if len(set(ids)) != len(ids):
        raise UsageError(f"{option}: node ids must be distinct, got {text!r}")
    return ids


def check_number(value: float | None, option: str, *, minimum: float | None = None, maximum: float | None = None,
                 strict_minimum: bool = False, unit: str = "") -> None:
    """``UsageError`` unless ``value`` (when given) is finite and within the bounds (nan and inf never are)."""
    if value is None:
        return
    ok = math.isfinite(value)
    if ok and minimum is not None:
        ok = value > minimum if strict_minimum else value >= minimum
    if ok and maximum is not None:
        ok = value <= maximum
    if not ok:
        lo = "" if minimum is None else (f"> {minimum:g}" if strict_minimum else f">= {minimum:g}")
        hi = "" if maximum is None else f"<= {maximum:g}"
        bounds = " and ".join(b for b in (lo, hi) if b)
        raise UsageError(f"{option} must be a finite number{' ' + bounds if bounds else ''}{unit}, got {value:g}")


def check_output_file(path: Path | None, option: str) -> None:
    """``UsageError`` unless ``path`` can be written: checked before the work, so no result is lost after it."""
    if path is None:
        return
    if path.is_dir():
        raise UsageError(f"{option} {path}: is a directory; give a file name")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"{option} {path}: the directory {parent} does not exist")
    if path.exists() and not os.access(path, os.W_OK):
        raise UsageError(f"{option} {path}: the file is not writable")
    if not path.exists() and not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {path}: the directory {parent} is not writable")


def check_input_file(path: Path | str | None, option: str, max_bytes: int = 1 << 20) -> None:
    """``UsageError`` for a named input that exists but cannot be a small text file (a device, a huge file).

    Names that do not exist are left to the loader (a specification may be
    a built-in name); pipes (``<(…)``) are allowed.
    """
    if path is None:
        return
    p = Path(path)
    try:
        if not p.exists() or p.is_dir() or p.is_fifo():
            return
        if not p.is_file():
            raise UsageError(f"{option} {p}: not a regular file")
        if p.stat().st_size > max_bytes:
            raise UsageError(f"{option} {p}: larger than {max_bytes // 1024} KiB, not a {option.strip('-')} file")
    except OSError as exc:
        raise UsageError(f"{option} {p}: {exc.strerror or exc}") from None


def check_interface(interface: str | None, what: str = "python-can interface") -> None:
    """``UsageError`` for an interface name python-can does not know (a bus that then fails to open is status 1)."""
    if interface is None:
        return
    from can.interfaces import BACKENDS, VALID_INTERFACES

    if interface not in VALID_INTERFACES and interface not in BACKENDS:
        raise UsageError(f"unknown {what} {interface!r}; known: {', '.join(sorted(VALID_INTERFACES))}")


def load_spec(name: str | Path, option: str = "--spec") -> Any:
    """The ``toecan.spec.VehicleSpec`` of a name or file; ``UsageError`` in one line for anything unusable."""
    from toecan.spec import SpecError, VehicleSpec

    check_input_file(name, option)
    try:
        return VehicleSpec.load(name)
    except (SpecError, OSError) as exc:
        raise UsageError(str(exc)) from None
    except UnicodeDecodeError as exc:
        raise UsageError(f"{name}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
    except RecursionError:
        raise UsageError(f"{name}: JSON nested too deeply to be a specification") from None


def check_grade(grade: str | None) -> None:
    """``UsageError`` unless ``grade`` (when given) names one of ``toecan.sim.GRADES``."""
    if grade is None:
        return
    from toecan.sim import GRADES

    if grade not in GRADES:
        raise UsageError(f"unknown IMU grade {grade!r}; known grades: {', '.join(sorted(GRADES))}")


def interrupted(prog: str, out: PipeGuard) -> int:
    """The status after Ctrl-C or SIGTERM: 0 quietly when it was a closed stdout (``| head``), else 130 and a line."""
    return EXIT_OK if out.closed else fail(prog, "interrupted", EXIT_INTERRUPTED)


def positive_int(text: str) -> int:
    """argparse ``type``: an integer >= 1 (``0x`` prefixes allowed)."""
    try:
        value = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {text!r}")
    return value


def add_bus_arguments(parser: argparse.ArgumentParser, *, fd: bool = False, channel_help: str | None = None,
                      bitrate_help: str | None = None) -> None:
    """The bus options of every subcommand, spelt once as python-can's tools spell them.

    ``-c/--channel``, ``-i/--interface``, ``-b/--bitrate``, ``--bus-kwargs``
    (with ``fd`` also ``--fd``, ``--data-bitrate``); the dests are
    python-can's (``can.cli.add_bus_arguments``). Written out rather than
    imported: ``can.cli`` imports python-can, which would cost every
    ``toecan`` command, ``--help`` included, its import time. An unknown
    interface is checked after parsing (``check_interface``), so the message
    is toecan's one line and not argparse's list of choices.
    """
    g = parser.add_argument_group("CAN bus (python-can's options; default: python-can's configuration, "
                                  "~/.canrc, CAN_INTERFACE, CAN_CHANNEL)")
    g.add_argument("-c", "--channel", metavar="CHANNEL",
                   help=channel_help or "python-can channel, e.g. vcan0, can0, a virtual channel name, a multicast group")
    g.add_argument("-i", "--interface", metavar="INTERFACE",
                   help="python-can interface, e.g. socketcan, virtual, udp_multicast, pcan")
    g.add_argument("-b", "--bitrate", type=positive_int, metavar="BIT/S",
                   help=bitrate_help or "bit rate in bit/s where the interface needs one")
    if fd:
        g.add_argument("--fd", action="store_true", default=None, help="open the bus for CAN FD")
        g.add_argument("--data-bitrate", type=positive_int, metavar="BIT/S", help="CAN FD data phase bit rate")
    g.add_argument("--bus-kwargs", nargs="+", metavar="KEY=VALUE", default=[],
                   help="more keywords for can.Bus, e.g. receive_own_messages=True (as python-can's tools)")


def bus_kwargs_from_args(args: argparse.Namespace, *, bitrate: bool = True) -> dict[str, Any]:
    """The further ``can.Bus`` keywords of ``add_bus_arguments``' options (not interface and channel).

    Built as ``can.cli.create_bus_from_namespace`` builds them: ``--bus-kwargs``
    values go through python-can's ``cast_from_string``. ``bitrate=False``
    leaves the bit rate out (``toecan dump`` passes it on its own). A bad
    ``KEY=VALUE`` is a ``UsageError``; python-can is imported only for
    ``--bus-kwargs``.
    """
    config: dict[str, Any] = {}
    if bitrate and getattr(args, "bitrate", None):
        config["bitrate"] = args.bitrate
    if getattr(args, "fd", None) is not None:
        config["fd"] = True
    if getattr(args, "data_bitrate", None) is not None:
        config["data_bitrate"] = args.data_bitrate
    items = getattr(args, "bus_kwargs", None) or []
    if items:
        from can.util import cast_from_string

        for item in items:
            key, sep, value = item.partition("=")
            if not sep or not key.isidentifier():
                raise UsageError(f"--bus-kwargs: expected KEY=VALUE, got {item!r}")
            config[key] = cast_from_string(value)
    return config


@contextlib.contextmanager
def stop_on_signals(signals: Sequence[signal.Signals] = (signal.SIGTERM,),
                    on_signal: Callable[[str], None] | None = None) -> Iterator[None]:
    """While inside, the given signals stop the command; the handlers that were there are restored on the way out.

    Without ``on_signal`` a signal raises ``Interrupted`` in the main thread
    (so ``finally`` blocks clean up, e.g. temporary directories); with it,
    ``on_signal(name)`` is called instead (e.g. to set a stop event). Outside
    the main thread (a test calling ``main`` from a thread) nothing is installed.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        name = signal.Signals(signum).name
        if on_signal is None:
            raise Interrupted(name)
        on_signal(name)

    previous = {}
    try:
        for sig in signals:
            previous[sig] = signal.signal(sig, handler)
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def silence_stdout() -> None:
    """After EPIPE on stdout (``toecan … | head``): point it at /dev/null so no later write or the exit flush fails."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # no real file descriptor (a test's StringIO)
        pass


def quiet_libraries(verbose: int) -> dict[str, int]:
    """Hide python-can's and canopen's own log lines unless ``-v``: toecan reports their failures in one line.

    Returns the levels it replaced (``restore_libraries`` puts them back: ``main`` may run inside a test).
    """
    level = logging.CRITICAL + 1 if verbose <= 0 else (logging.INFO if verbose == 1 else logging.DEBUG)
    previous = {}
    for name in LIBRARY_LOGGERS:
        logger = logging.getLogger(name)
        previous[name] = logger.level
        logger.setLevel(level)
    return previous


def restore_libraries(previous: dict[str, int]) -> None:
    for name, level in previous.items():
        logging.getLogger(name).setLevel(level)


class StatusLine:
    """The current step and its progress on one line of a terminal's stderr (nothing when stderr is no terminal).

    ``show(text, fraction)`` redraws the line (a bar when ``fraction`` in
    0..1 is known); ``clear()`` erases it before other output. Never writes
    to stdout, so ``--json`` stays clean.
    """

    BAR = 20

    def __init__(self, stream: IO[str] | None = None, enabled: bool | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        if enabled is None:
            try:
                enabled = bool(self.stream.isatty()) and os.environ.get("TERM") != "dumb"
            except (AttributeError, ValueError):
                enabled = False
        self.enabled = enabled
        self._lock = threading.Lock()
        self._shown = False
        self._t0 = time.monotonic()

    def show(self, text: str, fraction: float | None = None) -> None:
        if not self.enabled:
            return
        bar = ""
        if fraction is not None and math.isfinite(fraction):
            f = min(max(fraction, 0.0), 1.0)
            n = int(round(f * self.BAR))
            bar = f" [{'#' * n}{'.' * (self.BAR - n)}] {f * 100:3.0f}%"
        line = f"[{time.monotonic() - self._t0:5.1f} s] {text}"
        width = 100
        with self._lock:
            try:
                self.stream.write("\r\x1b[K" + line[: width - len(bar)] + bar)
                self.stream.flush()
                self._shown = True
            except (BrokenPipeError, ValueError, OSError):
                self.enabled = False

    def clear(self) -> None:
        with self._lock:
            if self._shown:
                try:
                    self.stream.write("\r\x1b[K")
                    self.stream.flush()
                except (BrokenPipeError, ValueError, OSError):
                    self.enabled = False
                self._shown = False


class PipeGuard:
    """Prints for a command whose stdout may be a pipe closed early (``toecan demo | head -1``).

    The first EPIPE points stdout at /dev/null, sets ``closed`` and
    interrupts the main thread (SIGINT: ``KeyboardInterrupt``), so the work stops
    and its ``finally`` blocks clean up; the command then exits 0 quietly
    when ``closed``. Safe from any thread (event callbacks print too).
    """

    def __init__(self) -> None:
        self.closed = False
        self._lock = threading.Lock()

    def print(self, line: str, stream: IO[str] | None = None) -> None:
        if self.closed:
            return
        out = stream if stream is not None else sys.stdout
        try:
            with self._lock:
                print(line, file=out, flush=True)
        except BrokenPipeError:
            if out is not sys.stdout:
                return
            with self._lock:
                first = not self.closed
                self.closed = True
            if first:
                silence_stdout()
                _interrupt_main()


def _interrupt_main() -> None:
    """KeyboardInterrupt in the main thread, waking it from a blocking wait (a real SIGINT where there is one)."""
    main = threading.main_thread()
    if hasattr(signal, "pthread_kill") and main.ident is not None and main.is_alive():
        signal.pthread_kill(main.ident, signal.SIGINT)
    else:
        _thread.interrupt_main()
