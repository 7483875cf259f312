"""Where frames come from: candump text (a ``-L`` log or the default view; a
file, gzip-compressed or not, or stdin), python-can's log formats, or a live
bus through python-can.

Everything streams: text is read line by line, python-can readers message by
message, so memory stays flat on a log of millions of frames.
"""

from __future__ import annotations

import gzip
import io
import logging
import sys
import time
import zlib
from pathlib import Path
from typing import Any, BinaryIO, Iterator, Mapping, NamedTuple, TextIO

from toecan.buslog import BusFaults
from toecan.dump.candump import BRS, ERROR, ESI, EXTENDED, FD, REMOTE, Frame
from toecan.errors import ToecanError

__all__ = ["SourceError", "TextSource", "LongLine", "MessageSource", "LogReaderSource", "BusSource", "open_source",
           "PYTHON_CAN_SUFFIXES", "frame_from_message", "interface_name", "Damaged"]

#: suffixes python-can's LogReader reads (``.log``, candump's own, has a faster reader here)
PYTHON_CAN_SUFFIXES = (".asc", ".blf", ".csv", ".db", ".mf4", ".trc")


class SourceError(ToecanError):
    """A source that cannot be opened or read further (the message says why)."""


class TextSource:
    """candump text: a path (``.gz`` decompressed on the fly) or ``-`` for stdin.

    Read as bytes in blocks of whole lines (:meth:`blocks`); the reader decodes
    them (UTF-8, undecodable bytes kept as surrogates) where it needs text.
    """

    kind = "text"
    block_size = 1 << 20

    def __init__(self, path: str | Path, stream: BinaryIO | TextIO | None = None) -> None:
        self.name = str(path)
        self._stream = stream

    def open_binary(self) -> BinaryIO:
        if self._stream is not None:
            if isinstance(self._stream, io.TextIOBase):
                return _EncodedText(self._stream)  # type: ignore[return-value]
            return self._stream  # type: ignore[return-value]
        if self.name == "-":
            return sys.stdin.buffer
        try:
            if self.name.lower().endswith(".gz"):
                return gzip.open(self.name, "rb")  # type: ignore[return-value]
            return open(self.name, "rb")
        except FileNotFoundError:
            raise SourceError(f"{self.name}: no such file") from None
        except IsADirectoryError:
            raise SourceError(f"{self.name}: is a directory") from None
        except OSError as exc:
            raise SourceError(f"{self.name}: {exc.strerror or exc}") from None

    def blocks(self, stream: BinaryIO, max_line: int) -> Iterator[bytes | LongLine]:
        """Blocks of whole lines, each ending with a newline, except perhaps the last
        (a file whose last line has none). A "line" longer than ``max_line`` bytes is
        not kept: it comes as one :class:`LongLine` in its place, so what follows it
        is read on (memory stays bounded by ``max_line``)."""
        carry = b""
        skipped = 0  # > 0: inside a long line, this many bytes of it dropped so far
        head = b""
        # read1: what is there now (a pipe from candump trickles), at most a block; for
        # gzip one compressed chunk at a time, so a damaged file still yields what precedes it
        read = getattr(stream, "read1", stream.read)
        while True:
            chunk = read(self.block_size)
            if not chunk:
                break
            if skipped:
                end = chunk.find(b"\n")
                if end < 0:
                    skipped += len(chunk)
                    continue
                yield LongLine(skipped + end, head, True)
                skipped, chunk = 0, chunk[end + 1:]
                if not chunk:
                    continue
            if carry:
                chunk = carry + chunk
            cut = chunk.rfind(b"\n") + 1
            if cut == 0:
                carry = chunk
                if len(carry) > max_line:
                    skipped, head, carry = len(carry), carry[:80], b""
                continue
            carry = chunk[cut:]
            yield chunk if not carry else chunk[:cut]
        if skipped:
            yield LongLine(skipped, head, False)
        elif carry:
            yield carry


class LongLine(NamedTuple):
    """A "line" too long to be text of a CAN log, left out of :meth:`TextSource.blocks`:
    its length in bytes, its first bytes, and whether a newline ended it."""

    length: int
    head: bytes
    terminated: bool


class _EncodedText:
    """A text stream read as UTF-8 bytes, a piece at a time (for a caller's own text stream)."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream

    def read1(self, n: int) -> bytes:
        return self._stream.read(n).encode("utf-8", "surrogateescape")

    read = read1

    def close(self) -> None:
        pass


def frame_from_message(msg: Any, channel: str | None = None) -> Frame:
    """A python-can ``Message`` as a candump frame.

    More than 8 data bytes make a CAN FD frame even where the format keeps no FD flag
    (python-can's CSV); a classic 8-byte frame keeps a raw DLC of 9..15 (len8_dlc)."""
    flags = 0
    if msg.is_extended_id:
        flags |= EXTENDED
    if msg.is_remote_frame:
        flags |= REMOTE
    if msg.is_error_frame:
        flags |= ERROR | EXTENDED
    data = bytes(msg.data or b"")
    if msg.is_fd or len(data) > 8:
        flags |= FD
        if msg.bitrate_switch:
            flags |= BRS
        if msg.error_state_indicator:
            flags |= ESI
    ts = f"{msg.timestamp:.6f}" if msg.timestamp is not None else None
    name = channel if channel is not None else (str(msg.channel) if msg.channel is not None else "can0")
    if " " in name or not name:
        name = name.replace(" ", "_") or "can0"
    if msg.is_remote_frame:
        dlc = msg.dlc
    elif not flags & FD and len(data) == 8 and isinstance(msg.dlc, int) and 8 < msg.dlc <= 15:
        dlc = msg.dlc
    else:
        dlc = len(data)
    return tuple.__new__(Frame, (ts, name, msg.arbitration_id, flags, data, dlc))


def interface_name(channel: Any, one_based: bool = False) -> str:
    """The interface name candump would show for a python-can log's channel.

    python-can numbers the channels of ASC, BLF and MF4 from 0 (TRC from 1, as PEAK
    does); candump names the first interface ``can0``. A named channel keeps its name;
    a format without channels (CSV, SQLite) is ``can0``."""
    if channel is None:
        return "can0"
    if isinstance(channel, int) or (isinstance(channel, str) and channel.isdigit()):
        n = int(channel) - (1 if one_based else 0)
        return f"can{max(n, 0)}"
    return str(channel).replace(" ", "_") or "can0"


class Damaged(NamedTuple):
    """A record of a python-can log that is not a whole frame: where (``line 12``,
    ``record 7``), why, and whether it is the file's cut-off last line."""

    where: str
    why: str
    truncated: bool = False


class MessageSource:
    """Frames from something python-can reads."""

    kind = "messages"
    name = "?"

    def frames(self) -> Iterator[Frame | Damaged | None]:
        """The frames in order; a log's unreadable record comes as Damaged in its place, a live bus's pause as None."""
        raise NotImplementedError

    def close(self) -> None:
        pass


class _Lines:
    """A text file read line by line for a python-can reader, counting the lines (and
    taking back a line the reader must see again after a restart)."""

    def __init__(self, f: TextIO) -> None:
        self._f = f
        self.lineno = 0
        self.line = ""
        self.pushed: list[str] = []

    def __iter__(self) -> _Lines:
        return self

    def __next__(self) -> str:
        if self.pushed:
            return self.pushed.pop()
        line = self._f.readline()
        if not line:
            raise StopIteration
        self.lineno += 1
        self.line = line
        return line

    def close(self) -> None:
        self._f.close()


class _Warnings(logging.Handler):
    """python-can's reader warnings ("Failed to parse message …"), kept with the line
    being read when they came, instead of reaching the user without a line number."""

    def __init__(self, lines: _Lines) -> None:
        super().__init__(logging.WARNING)
        self.lines = lines
        self.seen: list[Damaged] = []

    def emit(self, record: logging.LogRecord) -> None:
        lines = self.lines
        self.seen.append(Damaged(f"line {lines.lineno}", f"python-can: {record.getMessage()}",
                                 not lines.line.endswith("\n")))


_TEXT_READERS = {".asc": "ASCReader", ".trc": "TRCReader", ".csv": "CSVReader"}
_BAD_RUN = 1000  # damaged records in a row: not this format at all


class LogReaderSource(MessageSource):
    """A log file python-can reads by its suffix (.asc .blf .csv .db .mf4 .trc, optionally .gz).

    Frames come with candump's interface names (:func:`interface_name`). The text
    formats (ASC, TRC, CSV) are read through a line counter: a record python-can
    cannot read, or reads short of its DLC, comes as :class:`Damaged` with its line
    number in place of a frame, and the reading goes on."""

    def __init__(self, path: str | Path) -> None:
        self.name = str(path)
        self.frames_read = 0
        self.damaged = 0

    def _suffix(self) -> str:
        lower = self.name.lower()
        return Path(lower[:-3] if lower.endswith(".gz") else lower).suffix

    def frames(self) -> Iterator[Frame | Damaged]:
        path = Path(self.name)
        if not path.exists():
            raise SourceError(f"{self.name}: no such file")
        if path.is_dir():
            raise SourceError(f"{self.name}: is a directory")
        suffix = self._suffix()
        if suffix in _TEXT_READERS:
            return self._text_frames(suffix)
        return self._binary_frames(path)

    def _text_frames(self, suffix: str) -> Iterator[Frame | Damaged]:
        import can

        try:
            if self.name.lower().endswith(".gz"):
                f = gzip.open(self.name, "rt", encoding="utf-8", errors="replace")
            else:
                f = open(self.name, encoding="utf-8", errors="replace")
        except OSError as exc:
            raise SourceError(f"{self.name}: {exc.strerror or exc}") from None
        lines = _Lines(f)
        kwargs = {"relative_timestamp": False} if suffix == ".asc" else {}  # ASC: the header's date
        try:
            reader = getattr(can, _TEXT_READERS[suffix])(lines, **kwargs)
        except Exception as exc:
            f.close()
            raise SourceError(f"{self.name}: cannot open: {exc}") from None
        warnings = _Warnings(lines)
        log = logging.getLogger("can.io")
        log.addHandler(warnings)
        propagate, log.propagate = log.propagate, False
        level = log.level
        log.setLevel(min(log.getEffectiveLevel(), logging.WARNING))  # its warnings are what is damaged
        one_based = suffix == ".trc"
        names: dict[Any, str] = {}
        run = 0
        try:
            records = iter(reader)
            while True:
                try:
                    msg = next(records)
                except StopIteration:
                    break
                except (KeyboardInterrupt, GeneratorExit):
                    raise
                except Exception as exc:  # python-can gave up on this line: report it, read on
                    warnings.seen.append(Damaged(f"line {lines.lineno}", f"{type(exc).__name__}: {exc}",
                                                 not lines.line.endswith("\n")))
                    # a fresh pass over the same reader: its header is read, the file goes on
                    reader._extract_header = lambda: None  # ASC, TRC
                    if suffix == ".csv":
                        lines.pushed.append("header\n")  # CSVReader skips one header line
                    records = iter(reader)
                    msg = None
                if warnings.seen:
                    for damage in warnings.seen:
                        self.damaged += 1
                        yield damage
                    run += len(warnings.seen)
                    warnings.seen.clear()
                    if run >= _BAD_RUN:
                        raise SourceError(f"{self.name}: {run} damaged records in a row (line {lines.lineno}): "
                                          f"not a {suffix[1:].upper()} log?")
                if msg is None:
                    continue
                why = _short(msg)
                if why is not None:
                    self.damaged += 1
                    run += 1
                    yield Damaged(f"line {lines.lineno}", why, not lines.line.endswith("\n"))
                    continue
                run = 0
                channel = names.get(msg.channel)
                if channel is None:
                    channel = names[msg.channel] = interface_name(msg.channel, one_based)
                self.frames_read += 1
                yield frame_from_message(msg, channel)
        except (OSError, EOFError, zlib.error) as exc:
            raise SourceError(f"{self.name}: unreadable after line {lines.lineno}: {exc}") from None
        finally:
            log.removeHandler(warnings)
            log.propagate = propagate
            log.setLevel(level)
            f.close()

    def _binary_frames(self, path: Path) -> Iterator[Frame | Damaged]:
        import can

        try:
            reader = can.LogReader(self.name)
        except Exception as exc:  # python-can raises assorted types for unreadable files
            raise SourceError(f"{self.name}: cannot open: {exc}") from None
        n = 0
        names: dict[Any, str] = {}
        try:
            with reader:
                for msg in reader:
                    n += 1
                    channel = names.get(msg.channel)
                    if channel is None:
                        channel = names[msg.channel] = interface_name(msg.channel)
                    why = _short(msg)
                    if why is not None:
                        self.damaged += 1
                        yield Damaged(f"record {n}", why)
                        continue
                    self.frames_read += 1
                    yield frame_from_message(msg, channel)
                # python-can's BLF reader stops quietly at a cut; its header knows the size
                expected = getattr(reader, "file_size", None)
                if isinstance(expected, int) and not self.name.lower().endswith(".gz"):
                    actual = path.stat().st_size
                    if actual < expected:
                        raise SourceError(f"{self.name}: truncated after record {n} "
                                          f"(the header says {expected} bytes, the file has {actual})")
        except SourceError:
            raise
        except Exception as exc:
            raise SourceError(f"{self.name}: unreadable after record {n} (truncated or corrupt?): "
                              f"{type(exc).__name__}: {exc}") from None


def _short(msg: Any) -> str | None:
    """Why a python-can message is not a whole frame (fewer data bytes than its DLC), or None."""
    if msg.is_remote_frame or msg.is_error_frame:
        return None
    n = len(msg.data or b"")
    dlc = msg.dlc
    if msg.is_fd or n > 8:
        from can.util import dlc2len

        if n == dlc or (isinstance(dlc, int) and 0 <= dlc <= 15 and n == dlc2len(dlc)):
            return None
    elif n == min(dlc, 8):
        return None
    return f"{n} data bytes for DLC {dlc}"


class BusSource(MessageSource):
    """A live bus: ``can.Bus(interface=…, channel=…)``; None lets python-can's
    configuration decide (~/.canrc, can.ini, CAN_INTERFACE/CAN_CHANNEL/CAN_BITRATE)."""

    kind = "bus"

    def __init__(self, interface: str | None = None, channel: str | None = None, bitrate: int | None = None,
                 idle_timeout: float | None = None, duration: float | None = None,
                 bus: Any = None, config: Mapping[str, Any] | None = None) -> None:
        self.interface = interface
        self.config = dict(config or {})  # more can.Bus keywords: fd, data_bitrate, timing, ...
        self.channel = channel
        self.bitrate = bitrate
        self.idle_timeout = idle_timeout  # stop after this long without a frame (candump -T)
        self.duration = duration  # stop after this long
        self._bus = bus
        self._own_bus = bus is None
        self.name = f"{interface or '(config)'}:{channel or '(config)'}"
        self.stop = False  # set from another thread to end frames()
        self.faults = BusFaults(logging.getLogger(__name__), f"bus {self.name}", interval_s=1.0)

    @property
    def junk(self) -> int:
        """Datagrams on a udp_multicast group that were no frame (skipped)."""
        return self.faults.count("junk")

    def open(self) -> Any:
        if self._bus is None:
            import can

            from toecan.canbus import open_bus

            kwargs: dict[str, Any] = dict(self.config)
            if self.bitrate is not None:
                kwargs["bitrate"] = self.bitrate
            if self.interface is None:
                try:
                    can.util.load_config()
                    configured = True
                except can.CanInterfaceNotImplementedError:  # python-can: "unknown interface None"
                    configured = False
                except Exception:  # a broken configuration file: let can.Bus say what is wrong
                    configured = True
                if not configured:
                    raise SourceError("no log file and no bus: python-can's configuration (~/.canrc, can.ini, "
                                      "CAN_INTERFACE) names no interface; give a file, - for stdin, or "
                                      "--interface/--channel")
            try:
                self._bus = open_bus(interface=self.interface, channel=self.channel, **kwargs)
            except Exception as exc:  # CanInterfaceNotImplementedError, CanInitializationError, ValueError, OSError
                raise SourceError(f"cannot open bus {self.name}: {exc}") from None
        return self._bus

    def frames(self) -> Iterator[Frame | None]:
        bus = self.open()
        channel = self.channel if self.channel is not None else getattr(bus, "channel", None)
        channel = str(channel) if channel is not None else None
        start = last = time.monotonic()
        while not self.stop:
            try:
                msg = bus.recv(timeout=0.1)
            except Exception as exc:
                from toecan.udpreceive import is_junk_datagram

                if not is_junk_datagram(exc):
                    raise SourceError(f"bus {self.name}: {exc}") from None
                # anyone on the group can send one: say so (once a second at most) and go on
                self.faults.note("junk", "a datagram that is not a CAN frame skipped (%d so far)", self.junk + 1)
                if self.duration is not None and time.monotonic() - start >= self.duration:
                    return  # junk more often than the receive timeout: the duration still ends the dump
                continue
            now = time.monotonic()
            if msg is None:
                if self.idle_timeout is not None and now - last >= self.idle_timeout:
                    return
                if self.duration is not None and now - start >= self.duration:
                    return
                yield None  # a pause: the consumer flushes its output
                continue
            last = now
            yield frame_from_message(msg, channel if msg.channel is None else None)
            if self.duration is not None and now - start >= self.duration:
                return

    def close(self) -> None:
        if self._bus is not None and self._own_bus:
            self._bus.shutdown()
            self._bus = None


def open_source(path: str | None, interface: str | None = None, channel: str | None = None,
                bitrate: int | None = None, idle_timeout: float | None = None,
                duration: float | None = None, bus_config: Mapping[str, Any] | None = None,
                ) -> TextSource | MessageSource:
    """The source for a path (``-`` = stdin) or, without one, the live bus
    (``bus_config``: further ``can.Bus`` keywords)."""
    if path is None:
        return BusSource(interface, channel, bitrate, idle_timeout, duration, config=bus_config)
    if path == "-":
        return TextSource("-")
    lower = path.lower()
    base = lower[:-3] if lower.endswith(".gz") else lower
    if base.endswith(PYTHON_CAN_SUFFIXES):
        return LogReaderSource(path)
    return TextSource(path)
