"""The reading loop of ``toecan dump``: a cursor over the lines (or blocks) of a
text log, or over the frames of a python-can source, that hands each frame to a
writer (:mod:`toecan.dump.writers`) and buffers what it returns.

Like the main loop of python-can's ``logger.py`` (read a message, give it to
the writer), but text is read in blocks of whole lines: numpy (``blockscan``)
marks the lines of candump's canonical shape, which skip parsing (their layout
is known) or, when nothing is computed per frame, are printed by numpy too;
any other line takes the per-line parser (``candump.parse_line``).

The cursor keeps the line number, the last good line and the frames written;
it reports malformed lines (and damaged records) on ``err`` and skips them,
and raises :class:`Fatal` for input that cannot be a CAN log.
"""

from __future__ import annotations

import gzip
import zlib
from typing import Any, TextIO

from toecan.dump.candump import MAX_LINE, LineError, is_log_form, log_fields, parse_line
from toecan.dump.sources import (
    Damaged,
    LogReaderSource,
    LongLine,
    MessageSource,
    SourceError,
    TextSource,
)
from toecan.dump.summary import Summary
from toecan.dump.writers import Writer
from toecan.errors import ToecanError

__all__ = ["Cursor", "Fatal", "peek_binary"]

_FLUSH_LINES = 4096
_BINARY_LINES = 8  # binary lines (and more than half of all lines) before giving up
_BAD_RUN = 1000  # consecutive malformed lines before giving up


class Fatal(ToecanError):
    """The input is not a CAN log (or broke off): the run ends with status 1."""


def _line_is_binary(line: str) -> bool:
    if "\x00" in line:
        return True
    odd = sum(1 for c in line if (c < " " and c not in "\t\r\n") or "\udc80" <= c <= "\udcff")
    return odd * 10 > len(line) * 3


def peek_binary(path: str) -> bool:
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


class Cursor:
    """One pass over one source. ``output_only``: nothing is computed per frame (no
    meaning, summary, filters, count), so blocks of canonical lines go to the writer's
    ``print_run`` whole."""

    def __init__(self, writer: Writer, summary: Summary, out: TextIO, err: TextIO, count: int | None,
                 max_reports: int, output_only: bool) -> None:
        self.writer = writer
        self.render = writer.render
        self.summary = summary
        self.out = out
        self.err = err
        self.count = count
        self.max_reports = max_reports
        self.output_only = output_only
        self.frames_out = 0
        self.name = "?"
        self.lineno = 0
        self.last_good = 0
        self._buf: list[str] = []
        self._reported = 0
        self._binary_lines = 0
        self._scanner: Any = None  # blockscan.BlockScanner of the log's interface, once known

    # -- text: lines and blocks ---------------------------------------------------------------

    def run_text(self, source: TextSource) -> None:
        if source.name != "-" and peek_binary(source.name):
            raise Fatal(f"{source.name}: binary data, not a CAN log in text form")
        try:
            stream = source.open_binary()
        except SourceError as exc:
            raise Fatal(str(exc)) from None
        name = "stdin" if source.name == "-" else source.name
        self.name = name
        self.lineno = 0
        self.last_good = 0
        self._buf = []
        try:
            interactive = source.name == "-"
            for block in source.blocks(stream, 4 * source.block_size):
                if isinstance(block, LongLine):  # megabytes without a newline: skipped, not kept
                    self.lineno += 1
                    self._bad_line(name, self.lineno, block.head.decode("utf-8", "surrogateescape"),
                                   LineError(f"line of {block.length} bytes, not a CAN frame"))
                    continue
                if not block.endswith(b"\n"):  # the last line, without its newline
                    text = block.decode("utf-8", "surrogateescape")
                    self.lineno += 1
                    self._slow_line(text, terminated=False)
                elif self._scan_block(block):
                    break  # -n reached
                if self._buf:
                    self.out.write("".join(self._buf))
                    self._buf.clear()
                    if interactive:
                        self.out.flush()
        except (EOFError, zlib.error, gzip.BadGzipFile) as exc:
            raise Fatal(f"{name}: broken or truncated gzip data after line {self.lineno}: {exc}") from None
        except SourceError as exc:
            raise Fatal(str(exc)) from None
        except OSError as exc:
            raise Fatal(f"{name}: read error after line {self.lineno}: {exc}") from None
        finally:
            if self._buf:
                self.out.write("".join(self._buf))
                self._buf.clear()
            if source.name != "-":
                stream.close()
        if not self.last_good and self.summary.malformed_lines:
            raise Fatal(f"{self.name}: not a CAN log: not one of its lines is a CAN frame "
                        f"({self.summary.malformed_lines} malformed)")

    def _bad_line(self, name: str, lineno: int, line: str, exc: Exception, terminated: bool = True) -> None:
        """Report and count one malformed line; raise Fatal when the input is not a log at all."""
        self.summary.malformed_lines += 1
        if not terminated:  # only the last line can lack its end: the file was cut
            raise Fatal(f"{name}: line {lineno}: truncated last line {line.rstrip(chr(13))[:60]!r} ({exc})")
        if _line_is_binary(line):
            self._binary_lines += 1
            if self._binary_lines >= _BINARY_LINES and self._binary_lines * 2 > lineno:
                raise Fatal(f"{name}: binary data (line {lineno}), not a CAN log in text form")
        if self._reported < self.max_reports:
            self._reported += 1
            self.err.write(f"toecan dump: line {lineno}: {exc} \u2014 skipped\n")
            if self._reported == self.max_reports:
                self.err.write("toecan dump: further malformed lines are counted, not reported\n")

    def _lines(self, text: str) -> bool:
        """The per-line path for a block of whole lines; True when the count (-n) is reached."""
        render = self.render
        fields = log_fields
        out = self.out
        buf = self._buf
        app = buf.append
        count = self.count
        shown = self.frames_out
        lineno = self.lineno
        lines = text.split("\n")
        lines.pop()  # the block ends with a newline: nothing after it
        reached = False
        try:
            for line in lines:
                lineno += 1
                frame = fields(line)
                if frame is None:
                    self.lineno = lineno
                    text_out = self._slow_line(line)
                    if text_out is None:
                        continue
                else:
                    self.last_good = lineno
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
            self.lineno = lineno
            self.frames_out = shown
        return reached

    def _slow_line(self, line: str, terminated: bool = True) -> str | None:
        """A line the fast parser did not take: parse it fully, or report it.
        Returns the output line ("" if nothing to print), or None (skipped or filtered)."""
        lineno = self.lineno
        if len(line) > MAX_LINE:
            self._bad_line(self.name, lineno, line[:200], LineError(f"line of {len(line)} characters"), terminated)
            return None
        if not line.strip():
            return None
        try:
            frame = parse_line(line)
        except LineError as exc:
            self._bad_line(self.name, lineno, line, exc, terminated)
            if lineno - self.last_good >= _BAD_RUN:
                raise Fatal(f"{self.name}: {_BAD_RUN} malformed lines in a row (line {lineno}): "
                            "not a CAN log?") from None
            return None
        self.last_good = lineno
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
        output_only = self.output_only
        text = "" if output_only else block.decode("latin-1")  # one character per byte: offsets hold
        ids = None if output_only else scanner.ids(block, starts)
        lineno = self.lineno
        i = 0
        for k in bad + [len(ok)]:
            if k > i:  # canonical lines i .. k-1
                if output_only:
                    self._buf.append(self.writer.print_run(scanner, block, starts[i:k], ends[i:k]))
                    self.frames_out += k - i
                    self.last_good = lineno + k
                else:
                    self.lineno = lineno + i
                    if self._run(scanner, text, starts[i:k], ends[i:k], ids[i:k]):  # type: ignore[index]
                        return True
            if k < len(ok):
                self.lineno = lineno + k + 1
                line = block[int(starts[k]):int(ends[k])].decode("utf-8", "surrogateescape")
                out = self._slow_line(line)
                if out is not None:
                    if out:
                        self._buf.append(out)
                    self.frames_out += 1
                    if self.count is not None and self.frames_out >= self.count:
                        return True
            i = k + 1
        self.lineno = lineno + len(ok)
        return False

    def _run(self, scanner: Any, text: str, starts: Any, ends: Any, ids: Any) -> bool:
        """Canonical lines through the renderer, without parsing: the layout is known.
        Returns True when the count (-n) is reached."""
        render = self.render
        fromhex = bytes.fromhex
        prefix = scanner.prefix
        channel = scanner.channel
        raw_wanted = self.writer.wants_raw
        buf = self._buf
        app = buf.append
        out = self.out
        count = self.count
        shown = self.frames_out
        lineno = self.lineno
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
            self.lineno = lineno
            self.last_good = lineno

    # -- python-can sources: files and the live bus ---------------------------------------------

    def _damaged(self, source: MessageSource, damage: Damaged) -> None:
        """Report and count one damaged record of a python-can log; a cut-off last line
        ends the run (as a truncated candump text does)."""
        self.summary.malformed_lines += 1
        if damage.truncated:
            raise Fatal(f"{source.name}: {damage.where}: truncated last line ({damage.why})")
        if self._reported < self.max_reports:
            self._reported += 1
            self.err.write(f"toecan dump: {damage.where}: {damage.why} \u2014 skipped\n")
            if self._reported == self.max_reports:
                self.err.write("toecan dump: further damaged records are counted, not reported\n")

    def run_messages(self, source: MessageSource) -> None:
        render = self.render
        out = self.out
        buf: list[str] = []
        count = self.count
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
        if isinstance(source, LogReaderSource) and not source.frames_read and source.damaged:
            raise Fatal(f"{source.name}: not a CAN log: not one of its records is a whole frame "
                        f"({source.damaged} damaged)")
