"""``toecan dump``: the Python API that ties sources, candump formats, filters,
the CANopen interpreter and the summary together.

Data flows one way: source → frame → filter → meaning → output line (and
summary). ``run_dump(options, out)`` runs it to the end; :class:`Dump` does
the same and its ``render`` renders single frames for callers that bring their own.

Two rooms do the work, as python-can's ``logger.py`` loop reads and its
``io`` writers write:

* :mod:`toecan.dump.cursor`, the reading loop: lines and blocks of a text log,
  or the frames of a python-can file or live bus; malformed lines (and damaged
  records of python-can's text logs, and lines of megabytes) are reported on
  ``err`` with their line number and skipped;
* :mod:`toecan.dump.writers`, one writer per output mode: the default view
  (candump's own line, then ``  :: `` and the meaning), ``-L`` (candump's log
  line and nothing else, a well-formed input line copied byte for byte),
  ``--json`` (one JSON object per frame) and the summary alone.

Input that cannot be a CAN log (lines but not one frame, binary data, a
truncated last line, a broken gzip or python-can file, a bus that fails) ends
the run with exit status 1. An empty input is the log of an idle bus (status
0); Ctrl-C ends the run with status 130 after the summary.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence, TextIO

from toecan import protocol
from toecan.dump.cursor import Cursor, Fatal
from toecan.dump.filters import FilterSet
from toecan.dump.sources import MessageSource, SourceError, TextSource, open_source
from toecan.dump.summary import Summary
from toecan.dump.writers import Render, Writer, make_writer
from toecan.errors import ToecanError

if TYPE_CHECKING:  # imported when a run interprets frames: cantools costs ~0.15 s to import
    from toecan.dump.interpret import Interpreter, Meaning

__all__ = ["DumpOptions", "Dump", "DumpError", "run_dump", "DEFAULT_LOAD_BITRATE", "INTERRUPTED"]

INTERRUPTED = 130  # the exit status after Ctrl-C (or SIGTERM on a live bus), as a shell gives 128 + SIGINT

DEFAULT_LOAD_BITRATE = protocol.BITRATE  # 500 kbit/s, the bus load's default


class DumpError(ToecanError, ValueError):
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
        self.writer: Writer = make_writer(options, self.filters, self.summary, self._summarise,
                                          self._meaning if self._interpret else None, self.out, self.err,
                                          self.color)
        self.render: Render = self.writer.render
        self.cursor = Cursor(self.writer, self.summary, self.out, self.err, options.count, options.max_reports,
                             self._output_only())

    @property
    def frames_out(self) -> int:
        """Frames written (or counted, with the summary alone) so far."""
        return self.cursor.frames_out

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
        eds: dict[int, str | Path] = dict(default_eds())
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

    def _output_only(self) -> bool:
        """Nothing computed per frame (no meaning, summary, filters, count): blocks of
        canonical lines can be printed by numpy alone (blockscan)."""
        o = self.options
        return (not self._interpret and not o.json and self.filters.passes_all and o.count is None
                and not o.ascii and o.timestamps in (None, "a"))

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
                self.cursor.run_text(source)
            else:
                self.cursor.run_messages(source)
        except (Fatal, SourceError) as exc:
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

    def _finish(self, live: bool) -> None:
        o = self.options
        if o.summary == "only" or (self._summarise and not live):
            if live:
                import time
                self.summary.end_time = time.time()
            self.writer.write_summary(self.frames_out)
        if self.interpreter is not None:
            for problem in self.interpreter.objects.errors:
                self.err.write(f"toecan dump: warning: {problem}\n")
        self.out.flush()


def run_dump(options: DumpOptions, out: TextIO | None = None, err: TextIO | None = None) -> int:
    """Run a dump to the end; returns the exit status (0 fine, 1 the input failed, 130 interrupted)."""
    return Dump(options, out, err).run()
