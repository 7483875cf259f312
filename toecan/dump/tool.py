"""``toecan dump``: the Python API that ties sources, candump formats, filters,
the CANopen interpreter and the summary together.

Data flows one way: source → frame → filter → meaning → output line (and
summary). ``run_dump(options, out)`` runs it to the end; :class:`Dump` does
the same and also renders single frames for callers that bring their own.

Output, one line per frame:

* default view: candump's own line, then ``  :: `` and the meaning
  (``cantools decode`` reads these lines too: it ignores what follows the data);
* ``-L``: candump's log line and nothing else, so canplayer, cantools and
  python-can read the output unchanged (a well-formed input line is copied
  byte for byte); the meaning is left out, use the default view or ``--json``;
* ``--json``: one JSON object per frame.

Malformed lines (and damaged records of python-can's text logs, and lines of
megabytes) are reported on ``err`` with their line number and skipped; input
that cannot be a CAN log (lines but not one frame, binary data, a truncated
last line, a broken gzip or python-can file, a bus that fails) ends the run
with exit status 1. An empty input is the log of an idle bus (status 0);
Ctrl-C ends the run with status 130 after the summary.

Speed: text is read in blocks of whole lines; numpy (``blockscan``) marks the
lines of candump's canonical shape, which skip parsing (their layout is known)
or, when nothing is computed per frame, are printed by numpy too; any other
line takes the per-line parser. Per 11-bit id a "slot" caches the line head and
the compiled meaning, so a PDO costs one dict look-up and one generated
function call.
"""

from __future__ import annotations

import gzip
import json
import sys
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence, TextIO

from toecan import protocol
from toecan.dump.candump import (
    BRS,
    ERROR,
    ESI,
    EXTENDED,
    FD,
    REMOTE,
    Frame,
    MAX_LINE,
    LineError,
    log_fields,
    format_log,
    format_view,
    is_log_form,
    parse_line,
    ts_micros,
    view_timestamp,
)
from toecan.dump.filters import FilterSet
from toecan.dump.sources import (
    Damaged,
    LogReaderSource,
    LongLine,
    MessageSource,
    SourceError,
    TextSource,
    open_source,
)
from toecan.dump.summary import Summary

if TYPE_CHECKING:  # imported when a run interprets frames: cantools costs ~0.15 s to import
    from toecan.dump.interpret import Interpreter, Meaning

__all__ = ["DumpOptions", "Dump", "DumpError", "run_dump", "DEFAULT_LOAD_BITRATE", "INTERRUPTED"]

INTERRUPTED = 130  # the exit status after Ctrl-C (or SIGTERM on a live bus), as a shell gives 128 + SIGINT

DEFAULT_LOAD_BITRATE = protocol.BITRATE  # 500 kbit/s, the bus load's default
_FLUSH_LINES = 4096
_MAX_WIDTH = 16  # the interface column pads to the longest name up to this (Linux: IFNAMSIZ 16);
# a longer name is printed in full on its own line and widens no other
_BINARY_LINES = 8  # binary lines (and more than half of all lines) before giving up
_BAD_RUN = 1000  # consecutive malformed lines before giving up
_SEPARATOR = "  :: "

_RED, _GREEN, _YELLOW, _CYAN, _RESET = "\x1b[1;31m", "\x1b[32m", "\x1b[33m", "\x1b[36m", "\x1b[0m"


class DumpError(ValueError):
    """Options that do not fit together, or a protocol file that cannot be read."""


@dataclass
class DumpOptions:
    """What ``toecan dump`` does; the CLI fills one from its arguments."""

    source: str | None = None  # a log file, "-" for stdin; None reads the live bus
    interface: str | None = None  # python-can interface (live bus); None: python-can's configuration
    channel: str | None = None  # python-can channel (live bus); None: python-can's configuration
    bitrate: int | None = None  # bit/s: given to the bus (live) and used for the bus load
    bus_config: Mapping[str, Any] = field(default_factory=dict)  # live: more can.Bus keywords (fd, data_bitrate, …)
    filters: Sequence[str] = ()  # candump filters: "123:7FF", "123~7FF", "#ERRMASK", "j"
    log_format: bool = False  # -L
    timestamps: str | None = None  # -t a|d|z|A
    count: int | None = None  # -n: stop after this many frames
    ascii: bool = False  # -a
    color: str = "auto"  # "auto" (on a terminal), "always", "never"
    decode: bool = True  # False: frames only, no meaning (and no summary unless summary="only")
    json: bool = False
    summary: str = "end"  # "end": after a file or stdin; "only": the summary and no frames; "none"
    stuffing: str = "worst"  # the bus load's headline: "worst" (canbusload) or "none"
    dbc: Sequence[str | Path] | None = None  # None: the project DBC
    eds: Mapping[int, str | Path] = field(default_factory=dict)  # node id -> EDS, on top of the defaults
    node_names: Mapping[int, str] = field(default_factory=dict)  # node id -> name, on top of the defaults
    canopen: bool = True  # False: DBC only (a bus that is not CANopen)
    idle_timeout: float | None = None  # live: stop after this many seconds without a frame (candump -T)
    duration: float | None = None  # live: stop after this many seconds
    max_reports: int = 100  # malformed lines reported one by one (all are counted)

    def check(self) -> None:
        """Raise DumpError for options that make no sense."""
        if self.timestamps not in (None, "a", "d", "z", "A"):
            raise DumpError(f"timestamp mode must be a, d, z or A, got {self.timestamps!r}")
        if self.count is not None and (isinstance(self.count, bool) or self.count < 1):
            raise DumpError(f"count must be at least 1, got {self.count!r}")
        if self.color not in ("auto", "always", "never"):
            raise DumpError(f"color must be auto, always or never, got {self.color!r}")
        if self.summary not in ("end", "only", "none"):
            raise DumpError(f"summary must be end, only or none, got {self.summary!r}")
        if self.stuffing not in ("worst", "none"):
            raise DumpError(f"stuffing must be worst or none, got {self.stuffing!r}")
        if self.bitrate is not None and (isinstance(self.bitrate, bool) or not 1 <= self.bitrate <= 10_000_000):
            raise DumpError(f"bit rate must be 1..10000000 bit/s, got {self.bitrate!r}")
        if self.log_format and (self.json or self.ascii or self.timestamps):
            raise DumpError("-L writes candump's log form: it does not combine with --json, -a or -t")
        if self.source is not None and (self.interface or self.channel or self.bus_config):
            raise DumpError("give either a log file or a bus (-i/--interface, -c/--channel, …), not both")
        if self.source is not None and (self.idle_timeout is not None or self.duration is not None):
            raise DumpError("-T and --duration apply to a live bus only")
        for value, what in ((self.idle_timeout, "-T"), (self.duration, "--duration")):
            if value is not None and not value > 0:
                raise DumpError(f"{what} must be positive, got {value!r}")


def _line_is_binary(line: str) -> bool:
    if "\x00" in line:
        return True
    odd = sum(1 for c in line if (c < " " and c not in "\t\r\n") or "\udc80" <= c <= "\udcff")
    return odd * 10 > len(line) * 3


def _peek_binary(path: str) -> bool:
    """Does a text source start with binary data (NUL bytes, mostly non-text)?"""
    try:
        opener = gzip.open if path.lower().endswith(".gz") else open
        with opener(path, "rb") as f:
            head = f.read(4096)
    except (OSError, EOFError, zlib.error):
        return False  # the text reader reports it properly
    if not head:
        return False
    # a text log with a stray control byte is still a text log (its bad lines get reported);
    # one in twenty is binary data (a BLF file is mostly NULs, random bytes ~12 %)
    odd = sum(1 for b in head if (b < 0x20 and b not in (9, 10, 13)) or b == 0x7F)
    return odd * 20 > len(head)


class _Fatal(Exception):
    pass


class Dump:
    """One dump run; ``run()`` returns the exit status (0 fine, 1 the input failed,
    130 interrupted)."""

    def __init__(self, options: DumpOptions, out: TextIO | None = None, err: TextIO | None = None) -> None:
        options.check()
        self.options = options
        self.out = out if out is not None else sys.stdout
        self.err = err if err is not None else sys.stderr
        load_bitrate = options.bitrate if options.bitrate is not None else DEFAULT_LOAD_BITRATE
        self.summary = Summary(load_bitrate, options.stuffing)
        self.filters = FilterSet(options.filters)
        self._summarise = options.summary == "only" or (options.summary == "end" and options.decode)
        self._interpret = options.decode or self._summarise
        self.interpreter: Interpreter | None = self._make_interpreter() if self._interpret else None
        self._meanings: dict[tuple[int, int], Meaning] = {}
        if options.color == "always":
            self.color = True
        elif options.color == "never":
            self.color = False
        else:
            self.color = bool(getattr(self.out, "isatty", lambda: False)())
        self._width = 0  # candump pads interface names to the longest seen
        # fast path of the default view, per 11-bit data-frame id: (channel, length,
        # line up to the data, meaning text function or None, meaning)
        self._slots: dict[int, tuple[str, int, str, Any, Meaning | None]] = {}
        self._indent_sff = False
        self._ref_us: int | None = None
        self._first_us: int | None = None
        self._reported = 0
        self._binary_lines = 0
        self._scanner: Any = None  # blockscan.BlockScanner of the log's interface, once known
        self._name = "?"
        self._lineno = 0
        self._last_good = 0
        self._buf = []
        self._no_ts_warned = False
        self.frames_out = 0
        self.render = self._make_renderer()

    # -- set-up ---------------------------------------------------------------------------------

    def _make_interpreter(self) -> Interpreter:
        from toecan.dump.decoder import DbcDecoder
        from toecan.dump.interpret import Interpreter, NodeNames, ObjectNames, default_eds, default_node_names

        o = self.options
        try:
            paths = [protocol.data_path(protocol.DBC_FILE)] if o.dbc is None else list(o.dbc)
            dbc = DbcDecoder.from_files(paths)
        except (OSError, ValueError) as exc:
            raise DumpError(str(exc)) from None
        names = default_node_names()
        names.update(o.node_names)
        eds = default_eds()
        for node, wheel in o.node_names.items():  # a renamed wheel keeps the sensor EDS
            if wheel in protocol.DEFAULT_NODE_IDS and node not in o.eds:
                eds[node] = protocol.data_path(protocol.SENSOR_SIM_EDS)
        eds.update(o.eds)
        objects = ObjectNames(eds)
        for node in o.eds:  # the user's own EDS files are read now: a bad one is a usage error
            if objects.od(node) is None and objects.errors:
                raise DumpError(objects.errors[-1])
        return Interpreter(dbc, self.summary, NodeNames(names), objects, canopen=o.canopen)

    def _meaning(self, can_id: int, flags: int) -> Meaning:
        key = (can_id, flags)
        m = self._meanings.get(key)
        if m is None:
            assert self.interpreter is not None
            if len(self._meanings) > 8192:
                self._meanings.clear()
            m = self._meanings[key] = self.interpreter.meaning(can_id, flags)
        return m

    def _paint(self, m: Meaning, text: str) -> str:
        service = m.service
        if service in ("EMCY", "ERROR") or "abort" in text or "[counter" in text or "malformed" in text:
            color = _RED
        elif service == "NMT" or text.startswith("boot-up"):
            color = _YELLOW
        elif service == "HEARTBEAT":
            color = _GREEN
        elif service.startswith("SDO"):
            color = _CYAN
        else:
            return text
        return f"{color}{text}{_RESET}"

    def _timestamp(self, ts: str | None) -> str:
        mode = self.options.timestamps
        if ts is None:
            return "(no time) "
        us = ts_micros(ts)
        if mode in ("a", "A"):
            return view_timestamp(mode, us, None)
        if self._first_us is None:
            self._first_us = us
        if mode == "z":
            return view_timestamp("z", us, self._first_us)
        ref = self._ref_us if self._ref_us is not None else us
        self._ref_us = us
        return view_timestamp("d", us, ref)

    def _make_renderer(self) -> Callable[[tuple, "str | None"], "str | None"]:
        """The per-frame function of this run's output mode: ``render(frame, raw line)``
        returns the output line, "" (counted, nothing to print) or None (filtered out)."""
        o = self.options
        filters = None if self.filters.passes_all else self.filters
        add = self.summary.load.adder() if self._summarise else None
        meaning = self._meaning if self._interpret else None

        if o.summary == "only":
            def render_summary_only(frame: tuple, raw: str | None) -> str | None:
                ts, channel, can_id, flags, data, dlc = frame
                if filters is not None and not filters(can_id, flags):
                    return None
                add(ts, len(data), flags)  # type: ignore[misc]
                meaning(can_id, flags).text(data, ts)  # type: ignore[misc]
                return ""
            return render_summary_only

        if o.json:
            return self._render_json

        if o.log_format:
            def render_log(frame: tuple, raw: str | None) -> str | None:
                ts, channel, can_id, flags, data, dlc = frame
                if filters is not None and not filters(can_id, flags):
                    return None
                if add is not None:
                    add(ts, len(data), flags)
                    meaning(can_id, flags).text(data, ts)  # type: ignore[misc]
                if raw is not None:  # the input line (without its newline): copied as it is
                    return raw + "\n"
                if ts is None and not self._no_ts_warned:
                    self._no_ts_warned = True
                    self.err.write("toecan dump: the input has no timestamps; -L lines get (0000000000.000000)\n")
                return format_log(tuple.__new__(Frame, frame)) + "\n"
            return render_log

        slots = self._slots
        general = self._render_view
        stamp = self._timestamp if o.timestamps else None
        paint = self._paint if self.color else None

        def render_view(frame: tuple, raw: str | None) -> str | None:
            ts, channel, can_id, flags, data, n = frame
            if filters is not None and not filters(can_id, flags):
                return None
            if add is not None:
                add(ts, n, flags)
            slot = slots.get(can_id) if not flags else None
            if slot is None or slot[0] != channel or slot[1] != n:
                return general(frame)
            line = slot[2] + data.hex(" ").upper()
            if stamp is not None:
                line = f" {stamp(ts)}{line[1:]}"
            text_of = slot[3]
            if text_of is not None:
                text = text_of(data, ts)
                if text:
                    return f"{line}{_SEPARATOR}{paint(slot[4], text) if paint else text}\n"
            return line + "\n"
        return render_view

    def _render_view(self, frame: tuple) -> str:
        """The default view of any frame (remote, error, CAN FD, 29-bit, ASCII, a new id or
        interface); it also fills the fast path's slot for the next frame of this id."""
        ts, channel, can_id, flags, data, dlc = frame
        if self._width < len(channel) <= _MAX_WIDTH:
            self._width = len(channel)  # candump pads interface names to the longest seen
            self._slots.clear()
        if flags & EXTENDED and not self._indent_sff:
            self._indent_sff = True  # and indents 11-bit ids once it has seen a 29-bit one
            self._slots.clear()
        m = self._meaning(can_id, flags) if self._interpret else None
        view = format_view(tuple.__new__(Frame, frame), self._indent_sff, self.options.ascii)
        head = f"  {channel.rjust(self._width)}  "
        line = head + view
        if not flags and not self.options.ascii and len(self._slots) < 4096:
            n = len(data)
            cut = len(line) - len(data.hex(" ")) if n else len(line)
            text_of = m.text if m is not None else None
            self._slots[can_id] = (channel, n, line[:cut], text_of, m)
        if self.options.timestamps:
            line = f" {self._timestamp(ts)}{line[1:]}"
        if m is not None:
            text = m.text(data, ts)
            if text and self.options.decode:
                return f"{line}{_SEPARATOR}{self._paint(m, text) if self.color else text}\n"
        return line + "\n"

    def _render_json(self, frame: tuple, raw: str | None) -> str | None:
        ts, channel, can_id, flags, data, dlc = frame
        if not self.filters.passes_all and not self.filters(can_id, flags):
            return None
        obj: dict[str, Any] = {
            "t": float(ts) if ts is not None else None, "channel": channel, "id": can_id,
            "id_hex": f"{can_id:08X}" if flags & EXTENDED else f"{can_id:03X}",
            "extended": bool(flags & EXTENDED), "remote": bool(flags & REMOTE), "error": bool(flags & ERROR),
            "fd": bool(flags & FD), "dlc": dlc, "data": data.hex().upper(),
        }
        if flags & FD:
            obj["brs"], obj["esi"] = bool(flags & BRS), bool(flags & ESI)
        if self._summarise:
            self.summary.load.add(ts, len(data), flags)
        if self._interpret:
            m = self._meaning(can_id, flags)
            text, fields = m.describe(data, ts)
            if self.options.decode:
                obj["service"] = m.service
                if m.node is not None:
                    obj["node"], obj["name"] = m.node, m.name
                obj["meaning"] = text
                obj.update(fields)
        return json.dumps(obj, ensure_ascii=False, default=str) + "\n"

    # -- running --------------------------------------------------------------------------------

    def run(self) -> int:
        o = self.options
        try:
            source = open_source(o.source, o.interface, o.channel, o.bitrate, o.idle_timeout, o.duration,
                                 o.bus_config)
        except SourceError as exc:
            return self._fail(str(exc))
        status = 0
        try:
            if isinstance(source, TextSource):
                self._run_text(source)
                if not self._last_good and self.summary.malformed_lines:
                    raise _Fatal(f"{self._name}: not a CAN log: not one of its lines is a CAN frame "
                                 f"({self.summary.malformed_lines} malformed)")
            else:
                self._run_messages(source)
                if isinstance(source, LogReaderSource) and not source.frames_read and source.damaged:
                    raise _Fatal(f"{source.name}: not a CAN log: not one of its records is a whole frame "
                                 f"({source.damaged} damaged)")
        except _Fatal as exc:
            status = self._fail(str(exc))
        except SourceError as exc:
            status = self._fail(str(exc))
        except KeyboardInterrupt:  # like candump: Ctrl-C ends the dump, the summary still follows
            status = INTERRUPTED
        finally:
            if isinstance(source, MessageSource):
                source.close()
        if status != 1 or self.summary.load.frames:  # no summary of a file that was no log at all
            self._finish(live=o.source is None)
        return status

    def _fail(self, message: str) -> int:
        self.err.write(f"toecan dump: error: {message}\n")
        self.err.flush()
        return 1

    def _bad_line(self, name: str, lineno: int, line: str, exc: Exception, terminated: bool = True) -> None:
        """Report and count one malformed line; raise _Fatal when the input is not a log at all."""
        self.summary.malformed_lines += 1
        if not terminated:  # only the last line can lack its end: the file was cut
            raise _Fatal(f"{name}: line {lineno}: truncated last line {line.rstrip(chr(13))[:60]!r} ({exc})")
        if _line_is_binary(line):
            self._binary_lines += 1
            if self._binary_lines >= _BINARY_LINES and self._binary_lines * 2 > lineno:
                raise _Fatal(f"{name}: binary data (line {lineno}), not a CAN log in text form")
        if self._reported < self.options.max_reports:
            self._reported += 1
            self.err.write(f"toecan dump: line {lineno}: {exc} \u2014 skipped\n")
            if self._reported == self.options.max_reports:
                self.err.write("toecan dump: further malformed lines are counted, not reported\n")

    def _output_only(self) -> bool:
        """Nothing computed per frame (no meaning, summary, filters, count): blocks of
        canonical lines can be printed by numpy alone (blockscan)."""
        o = self.options
        return (not self._interpret and not o.json and self.filters.passes_all and o.count is None
                and not o.ascii and o.timestamps in (None, "a"))

    def _run_text(self, source: TextSource) -> None:
        if source.name != "-" and _peek_binary(source.name):
            raise _Fatal(f"{source.name}: binary data, not a CAN log in text form")
        try:
            stream = source.open_binary()
        except SourceError as exc:
            raise _Fatal(str(exc)) from None
        name = "stdin" if source.name == "-" else source.name
        self._name = name
        self._lineno = 0
        self._last_good = 0
        self._buf: list[str] = []
        try:
            interactive = source.name == "-"
            for block in source.blocks(stream, 4 * source.block_size):
                if isinstance(block, LongLine):  # megabytes without a newline: skipped, not kept
                    self._lineno += 1
                    self._bad_line(name, self._lineno, block.head.decode("utf-8", "surrogateescape"),
                                   LineError(f"line of {block.length} bytes, not a CAN frame"))
                    continue
                if not block.endswith(b"\n"):  # the last line, without its newline
                    text = block.decode("utf-8", "surrogateescape")
                    self._lineno += 1
                    self._slow_line(text, terminated=False)
                elif self._scan_block(block):
                    break  # -n reached
                if self._buf:
                    self.out.write("".join(self._buf))
                    self._buf.clear()
                    if interactive:
                        self.out.flush()
        except (EOFError, zlib.error, gzip.BadGzipFile) as exc:
            raise _Fatal(f"{name}: broken or truncated gzip data after line {self._lineno}: {exc}") from None
        except SourceError as exc:
            raise _Fatal(str(exc)) from None
        except OSError as exc:
            raise _Fatal(f"{name}: read error after line {self._lineno}: {exc}") from None
        finally:
            if self._buf:
                self.out.write("".join(self._buf))
                self._buf.clear()
            if source.name != "-":
                stream.close()

    def _lines(self, text: str) -> bool:
        """The per-line path for a block of whole lines; True when the count (-n) is reached."""
        render = self.render
        fields = log_fields
        out = self.out
        buf = self._buf
        app = buf.append
        count = self.options.count
        shown = self.frames_out
        lineno = self._lineno
        lines = text.split("\n")
        lines.pop()  # the block ends with a newline: nothing after it
        reached = False
        try:
            for line in lines:
                lineno += 1
                frame = fields(line)
                if frame is None:
                    self._lineno = lineno
                    text_out = self._slow_line(line)
                    if text_out is None:
                        continue
                else:
                    self._last_good = lineno
                    text_out = render(frame, line)
                    if text_out is None:
                        continue
                if text_out:
                    app(text_out)
                    if len(buf) >= _FLUSH_LINES:
                        out.write("".join(buf))
                        buf.clear()
                shown += 1
                if count is not None and shown >= count:
                    reached = True
                    break
        finally:
            self._lineno = lineno
            self.frames_out = shown
        return reached

    def _slow_line(self, line: str, terminated: bool = True) -> str | None:
        """A line the fast parser did not take: parse it fully, or report it.
        Returns the output line ("" if nothing to print), or None (skipped or filtered)."""
        lineno = self._lineno
        if len(line) > MAX_LINE:
            self._bad_line(self._name, lineno, line[:200], LineError(f"line of {len(line)} characters"), terminated)
            return None
        if not line.strip():
            return None
        try:
            frame = parse_line(line)
        except LineError as exc:
            self._bad_line(self._name, lineno, line, exc, terminated)
            if lineno - self._last_good >= _BAD_RUN:
                raise _Fatal(f"{self._name}: {_BAD_RUN} malformed lines in a row (line {lineno}): "
                             "not a CAN log?") from None
            return None
        self._last_good = lineno
        text = self.render(frame, line if is_log_form(line) else None)
        if not terminated and text is not None:  # the caller of the last line writes it here
            if text:
                self._buf.append(text)
            self.frames_out += 1
        return text

    def _scan_block(self, block: bytes) -> bool:
        """A block of whole lines: runs of canonical lines found by numpy (blockscan), the
        others line by line. Returns True when the count (-n) is reached."""
        from toecan.dump.blockscan import BlockScanner

        scanner = self._scanner
        if scanner is None:
            first = log_fields(block[: block.find(b"\n")].decode("utf-8", "surrogateescape"))
            if first is None or not first[1].isascii():
                return self._lines(block.decode("utf-8", "surrogateescape"))
            scanner = self._scanner = BlockScanner(first[1])
        starts, ends, ok = scanner.scan(block)
        bad = [int(k) for k in (~ok).nonzero()[0]]
        if len(bad) * 64 > len(ok):  # short runs: numpy per run costs more than the lines
            return self._lines(block.decode("utf-8", "surrogateescape"))
        output_only = self._output_only()
        text = "" if output_only else block.decode("latin-1")  # one character per byte: offsets hold
        ids = None if output_only else scanner.ids(block, starts)
        lineno = self._lineno
        i = 0
        for k in bad + [len(ok)]:
            if k > i:  # canonical lines i .. k-1
                if output_only:
                    self._print_run(scanner, block, starts[i:k], ends[i:k])
                    self._last_good = lineno + k
                else:
                    self._lineno = lineno + i
                    if self._run(scanner, text, starts[i:k], ends[i:k], ids[i:k]):  # type: ignore[index]
                        return True
            if k < len(ok):
                self._lineno = lineno + k + 1
                line = block[int(starts[k]):int(ends[k])].decode("utf-8", "surrogateescape")
                out = self._slow_line(line)
                if out is not None:
                    if out:
                        self._buf.append(out)
                    self.frames_out += 1
                    if self.options.count is not None and self.frames_out >= self.options.count:
                        return True
            i = k + 1
        self._lineno = lineno + len(ok)
        return False

    def _print_run(self, scanner: Any, block: bytes, starts: Any, ends: Any) -> None:
        """Canonical lines printed by numpy: copied (-L) or as the default view."""
        if self.options.log_format:
            self._buf.append(block[int(starts[0]):int(ends[-1]) + 1].decode("ascii"))
        else:
            if self._width < len(scanner.channel) <= _MAX_WIDTH:
                self._width = len(scanner.channel)
                self._slots.clear()
            self._buf.append(scanner.view(block, starts, ends, self._width, self._indent_sff,
                                          self.options.timestamps == "a").decode("ascii"))
        self.frames_out += len(starts)

    def _run(self, scanner: Any, text: str, starts: Any, ends: Any, ids: Any) -> bool:
        """Canonical lines through the renderer, without parsing: the layout is known.
        Returns True when the count (-n) is reached."""
        render = self.render
        fromhex = bytes.fromhex
        prefix = scanner.prefix
        channel = scanner.channel
        raw_wanted = self.options.log_format
        buf = self._buf
        app = buf.append
        out = self.out
        count = self.options.count
        shown = self.frames_out
        lineno = self._lineno
        try:
            for s, e, can_id in zip(starts.tolist(), ends.tolist(), ids.tolist()):
                lineno += 1
                data = fromhex(text[s + prefix:e])
                line = render((text[s + 1:s + 18], channel, can_id, 0, data, len(data)),
                              text[s:e] if raw_wanted else None)
                if line is None:
                    continue
                if line:
                    app(line)
                    if len(buf) >= _FLUSH_LINES:
                        out.write("".join(buf))
                        buf.clear()
                shown += 1
                if count is not None and shown >= count:
                    return True
            return False
        finally:
            self.frames_out = shown
            self._lineno = lineno
            self._last_good = lineno

    def _damaged(self, source: MessageSource, damage: Damaged) -> None:
        """Report and count one damaged record of a python-can log; a cut-off last line
        ends the run (as a truncated candump text does)."""
        self.summary.malformed_lines += 1
        if damage.truncated:
            raise _Fatal(f"{source.name}: {damage.where}: truncated last line ({damage.why})")
        if self._reported < self.options.max_reports:
            self._reported += 1
            self.err.write(f"toecan dump: {damage.where}: {damage.why} \u2014 skipped\n")
            if self._reported == self.options.max_reports:
                self.err.write("toecan dump: further damaged records are counted, not reported\n")

    def _run_messages(self, source: MessageSource) -> None:
        render = self.render
        out = self.out
        buf: list[str] = []
        count = self.options.count
        shown = 0
        try:
            for frame in source.frames():
                if type(frame) is Damaged:
                    if buf:  # what came before it goes out first
                        out.write("".join(buf))
                        buf.clear()
                    self._damaged(source, frame)
                    continue
                if frame is None:  # the live bus paused: show what we have
                    if buf:
                        out.write("".join(buf))
                        buf.clear()
                        out.flush()
                    continue
                text = render(frame, None)
                if text is not None:
                    if text:
                        buf.append(text)
                        if len(buf) >= _FLUSH_LINES or source.kind == "bus" and len(buf) >= 64:
                            out.write("".join(buf))
                            buf.clear()
                    shown += 1
                    if count is not None and shown >= count:
                        break
        finally:
            if buf:
                out.write("".join(buf))
            self.frames_out += shown

    def _finish(self, live: bool) -> None:
        o = self.options
        show = o.summary == "only" or (self._summarise and not live)
        if show:
            if live:
                import time
                self.summary.end_time = time.time()
            if o.json:
                self.out.write(json.dumps({"summary": self.summary.as_dict()}, ensure_ascii=False, default=str) + "\n")
            elif o.log_format and o.summary != "only":
                self.err.write(self.summary.render() + "\n")  # stdout stays a clean log
            else:
                prefix = "\n" if self.frames_out and o.summary != "only" else ""
                self.out.write(prefix + self.summary.render() + "\n")
        if self.interpreter is not None:
            for problem in self.interpreter.objects.errors:
                self.err.write(f"toecan dump: warning: {problem}\n")
        self.out.flush()


def run_dump(options: DumpOptions, out: TextIO | None = None, err: TextIO | None = None) -> int:
    """Run a dump to the end; returns the exit status (0 fine, 1 the input failed, 130 interrupted)."""
    return Dump(options, out, err).run()
