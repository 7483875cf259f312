"""The output of ``toecan dump``: one writer per output mode.

Like python-can's ``Printer`` and ``CanutilsLogWriter`` beside the readers
of ``io/``, a writer knows nothing of where frames come from: the cursor
(:mod:`toecan.dump.cursor`) hands it each frame, and it returns the line to
print. The modes:

* :class:`ViewWriter`, the default view: candump's own line, then ``  :: ``
  and the meaning (``cantools decode`` reads these lines too);
* :class:`LogWriter`, ``-L``: candump's log line and nothing else (a
  well-formed input line is copied byte for byte);
* :class:`JsonWriter`, ``--json``: one JSON object per frame;
* :class:`SummaryWriter`, ``--summary``: no frame lines, the summary only.

``render(frame, raw line)`` is a closure built once per run (the hot path:
a PDO in the default view costs one dict look-up and one generated function
call). It returns the output line, "" (counted, nothing to print) or None
(filtered out). Each writer also writes the summary at the end, where its mode
wants it.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TextIO

from toecan.dump.candump import (
    BRS,
    ERROR,
    ESI,
    EXTENDED,
    FD,
    REMOTE,
    Frame,
    format_log,
    format_view,
    ts_micros,
    view_timestamp,
)
from toecan.dump.filters import FilterSet
from toecan.dump.summary import Summary

if TYPE_CHECKING:  # imported when a run interprets frames: cantools costs ~0.15 s to import
    from toecan.dump.interpret import Meaning
    from toecan.dump.tool import DumpOptions

__all__ = ["JsonWriter", "LogWriter", "Render", "SummaryWriter", "ViewWriter", "Writer", "make_writer"]

Render = Callable[[tuple, str | None], str | None]
MeaningOf = Callable[[int, int], "Meaning"]

MAX_WIDTH = 16  # the interface column pads to the longest name up to this (Linux: IFNAMSIZ 16);
# a longer name is printed in full on its own line and widens no other
SEPARATOR = "  :: "

_RED, _GREEN, _YELLOW, _CYAN, _RESET = "\x1b[1;31m", "\x1b[32m", "\x1b[33m", "\x1b[36m", "\x1b[0m"


class Writer:
    """What every output mode shares: the options, the filters, the summary and the
    meaning of a frame (None when the run interprets nothing)."""

    wants_raw = False  # the cursor passes the input line of a canonical frame (for -L's copy)

    def __init__(self, options: DumpOptions, filters: FilterSet, summary: Summary, summarise: bool,
                 meaning: MeaningOf | None, out: TextIO, err: TextIO) -> None:
        self.options = options
        self.filters = filters
        self.summary = summary
        self.summarise = summarise
        self.meaning = meaning
        self.out = out
        self.err = err
        self.render: Render = self._make_render()

    def _make_render(self) -> Render:
        raise NotImplementedError

    def print_run(self, scanner: Any, block: bytes, starts: Any, ends: Any) -> str:
        """Canonical lines printed by numpy (blockscan), when nothing is computed per frame."""
        raise NotImplementedError(f"{type(self).__name__} does not print blocks")

    def write_summary(self, frames_out: int) -> None:
        """The summary after the frames (on stdout)."""
        prefix = "\n" if frames_out else ""
        self.out.write(prefix + self.summary.render() + "\n")


class ViewWriter(Writer):
    """The default view. Per 11-bit id a "slot" caches the line head and the compiled
    meaning, so the next frame of that id skips formatting."""

    def __init__(self, options: DumpOptions, filters: FilterSet, summary: Summary, summarise: bool,
                 meaning: MeaningOf | None, out: TextIO, err: TextIO, color: bool) -> None:
        self.color = color
        self._width = 0  # candump pads interface names to the longest seen
        # per 11-bit data-frame id: (channel, length, line up to the data, meaning text function or None, meaning)
        self._slots: dict[int, tuple[str, int, str, Any, Meaning | None]] = {}
        self._indent_sff = False
        self._ref_us: int | None = None
        self._first_us: int | None = None
        super().__init__(options, filters, summary, summarise, meaning, out, err)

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

    def _make_render(self) -> Render:
        o = self.options
        filters = None if self.filters.passes_all else self.filters
        add = self.summary.load.adder() if self.summarise else None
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
                    return f"{line}{SEPARATOR}{paint(slot[4], text) if paint and slot[4] is not None else text}\n"
            return line + "\n"
        return render_view

    def _render_view(self, frame: tuple) -> str:
        """The default view of any frame (remote, error, CAN FD, 29-bit, ASCII, a new id or
        interface); it also fills the fast path's slot for the next frame of this id."""
        ts, channel, can_id, flags, data, _dlc = frame
        if self._width < len(channel) <= MAX_WIDTH:
            self._width = len(channel)  # candump pads interface names to the longest seen
            self._slots.clear()
        if flags & EXTENDED and not self._indent_sff:
            self._indent_sff = True  # and indents 11-bit ids once it has seen a 29-bit one
            self._slots.clear()
        m = self.meaning(can_id, flags) if self.meaning is not None else None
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
                return f"{line}{SEPARATOR}{self._paint(m, text) if self.color else text}\n"
        return line + "\n"

    def print_run(self, scanner: Any, block: bytes, starts: Any, ends: Any) -> str:
        if self._width < len(scanner.channel) <= MAX_WIDTH:
            self._width = len(scanner.channel)
            self._slots.clear()
        return scanner.view(block, starts, ends, self._width, self._indent_sff,
                            self.options.timestamps == "a").decode("ascii")


class LogWriter(Writer):
    """``-L``: candump's log line; a well-formed input line is copied as it is."""

    wants_raw = True

    def _make_render(self) -> Render:
        filters = None if self.filters.passes_all else self.filters
        add = self.summary.load.adder() if self.summarise else None
        meaning = self.meaning
        warned = False

        def render_log(frame: tuple, raw: str | None) -> str | None:
            nonlocal warned
            ts, _channel, can_id, flags, data, _dlc = frame
            if filters is not None and not filters(can_id, flags):
                return None
            if add is not None:
                add(ts, len(data), flags)
                meaning(can_id, flags).text(data, ts)  # type: ignore[misc]
            if raw is not None:  # the input line (without its newline): copied as it is
                return raw + "\n"
            if ts is None and not warned:
                warned = True
                self.err.write("toecan dump: the input has no timestamps; -L lines get (0000000000.000000)\n")
            return format_log(tuple.__new__(Frame, frame)) + "\n"
        return render_log

    def print_run(self, scanner: Any, block: bytes, starts: Any, ends: Any) -> str:
        return block[int(starts[0]):int(ends[-1]) + 1].decode("ascii")

    def write_summary(self, frames_out: int) -> None:
        self.err.write(self.summary.render() + "\n")  # stdout stays a clean log


class JsonWriter(Writer):
    """``--json``: one object per frame, its meaning and decoded fields included."""

    def _make_render(self) -> Render:
        return self._render_json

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
        if self.summarise:
            self.summary.load.add(ts, len(data), flags)
        if self.meaning is not None:
            m = self.meaning(can_id, flags)
            text, fields = m.describe(data, ts)
            if self.options.decode:
                obj["service"] = m.service
                if m.node is not None:
                    obj["node"], obj["name"] = m.node, m.name
                obj["meaning"] = text
                obj.update(fields)
        return json.dumps(obj, ensure_ascii=False, default=str) + "\n"

    def write_summary(self, frames_out: int) -> None:
        self.out.write(json.dumps({"summary": self.summary.as_dict()}, ensure_ascii=False, default=str) + "\n")


class SummaryWriter(Writer):
    """``--summary``: every frame counts and is interpreted; none is printed."""

    def _make_render(self) -> Render:
        filters = None if self.filters.passes_all else self.filters
        add = self.summary.load.adder()
        meaning = self.meaning

        def render_summary_only(frame: tuple, raw: str | None) -> str | None:
            ts, _channel, can_id, flags, data, _dlc = frame
            if filters is not None and not filters(can_id, flags):
                return None
            add(ts, len(data), flags)
            meaning(can_id, flags).text(data, ts)  # type: ignore[misc]
            return ""
        return render_summary_only

    def write_summary(self, frames_out: int) -> None:
        if self.options.json:
            self.out.write(json.dumps({"summary": self.summary.as_dict()}, ensure_ascii=False, default=str) + "\n")
        else:
            self.out.write(self.summary.render() + "\n")


def make_writer(options: DumpOptions, filters: FilterSet, summary: Summary, summarise: bool,
                meaning: MeaningOf | None, out: TextIO, err: TextIO, color: bool) -> Writer:
    """The writer of the run's output mode (``--summary`` wins over ``--json``, which wins over ``-L``)."""
    if options.summary == "only":
        return SummaryWriter(options, filters, summary, summarise, meaning, out, err)
    if options.json:
        return JsonWriter(options, filters, summary, summarise, meaning, out, err)
    if options.log_format:
        return LogWriter(options, filters, summary, summarise, meaning, out, err)
    return ViewWriter(options, filters, summary, summarise, meaning, out, err, color)
