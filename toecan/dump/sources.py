"""Where frames come from: candump text (a ``-L`` log or the default view; a
file, gzip-compressed or not, or stdin), python-can's log formats, or a live
bus through python-can.

Everything streams: text is read line by line, python-can readers message by
message, so memory stays flat on a log of millions of frames.
"""

from __future__ import annotations

import gzip
import io
import sys
import time
from pathlib import Path
from typing import Any, BinaryIO, Iterator, NamedTuple, TextIO

from toecan.dump.candump import BRS, ERROR, ESI, EXTENDED, FD, REMOTE, Frame

__all__ = ["SourceError", "TextSource", "LongLine", "MessageSource", "LogReaderSource", "BusSource", "open_source",
           "PYTHON_CAN_SUFFIXES", "frame_from_message"]

#: suffixes python-can's LogReader reads (``.log``, candump's own, has a faster reader here)
PYTHON_CAN_SUFFIXES = (".asc", ".blf", ".csv", ".db", ".mf4", ".trc")


class SourceError(Exception):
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
    """A python-can ``Message`` as a candump frame."""
    flags = 0
    if msg.is_extended_id:
        flags |= EXTENDED
    if msg.is_remote_frame:
        flags |= REMOTE
    if msg.is_error_frame:
        flags |= ERROR | EXTENDED
    if msg.is_fd:
        flags |= FD
        if msg.bitrate_switch:
            flags |= BRS
        if msg.error_state_indicator:
            flags |= ESI
    data = bytes(msg.data or b"")
    ts = f"{msg.timestamp:.6f}" if msg.timestamp is not None else None
    name = channel if channel is not None else (str(msg.channel) if msg.channel is not None else "can0")
    if " " in name or not name:
        name = name.replace(" ", "_") or "can0"
    dlc = msg.dlc if msg.is_remote_frame else len(data)
    return tuple.__new__(Frame, (ts, name, msg.arbitration_id, flags, data, dlc))


class MessageSource:
    """Frames from something python-can reads."""

    kind = "messages"
    name = "?"

    def frames(self) -> Iterator[Frame]:
        raise NotImplementedError

    def close(self) -> None:
        pass


class LogReaderSource(MessageSource):
    """A log file python-can reads by its suffix (.asc .blf .csv .db .mf4 .trc, optionally .gz)."""

    def __init__(self, path: str | Path) -> None:
        self.name = str(path)

    def frames(self) -> Iterator[Frame]:
        import can

        path = Path(self.name)
        if not path.exists():
            raise SourceError(f"{self.name}: no such file")
        try:
            reader = can.LogReader(self.name)
        except Exception as exc:  # python-can raises assorted types for unreadable files
            raise SourceError(f"{self.name}: cannot open: {exc}") from None
        n = 0
        try:
            with reader:
                for msg in reader:
                    n += 1
                    yield frame_from_message(msg)
                # python-can's BLF reader stops quietly at a cut; its header knows the size
                expected = getattr(reader, "file_size", None)
                if isinstance(expected, int) and not self.name.lower().endswith(".gz"):
                    actual = path.stat().st_size
                    if actual < expected:
                        raise SourceError(f"{self.name}: truncated after {n} frames "
                                          f"(the header says {expected} bytes, the file has {actual})")
        except SourceError:
            raise
        except Exception as exc:
            raise SourceError(f"{self.name}: unreadable after {n} frames (truncated or corrupt?): "
                              f"{type(exc).__name__}: {exc}") from None


class BusSource(MessageSource):
    """A live bus: ``can.Bus(interface=…, channel=…)``; None lets python-can's
    configuration decide (~/.canrc, can.ini, CAN_INTERFACE/CAN_CHANNEL/CAN_BITRATE)."""

    kind = "bus"

    def __init__(self, interface: str | None = None, channel: str | None = None, bitrate: int | None = None,
                 idle_timeout: float | None = None, duration: float | None = None,
                 bus: Any = None) -> None:
        self.interface = interface
        self.channel = channel
        self.bitrate = bitrate
        self.idle_timeout = idle_timeout  # stop after this long without a frame (candump -T)
        self.duration = duration  # stop after this long
        self._bus = bus
        self._own_bus = bus is None
        self.name = f"{interface or '(config)'}:{channel or '(config)'}"
        self.stop = False  # set from another thread to end frames()

    def open(self) -> Any:
        if self._bus is None:
            import can

            kwargs: dict[str, Any] = {}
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
                self._bus = can.Bus(interface=self.interface, channel=self.channel, **kwargs)
            except Exception as exc:  # CanInterfaceNotImplementedError, CanInitializationError, ValueError, OSError
                raise SourceError(f"cannot open bus {self.name}: {exc}") from None
        return self._bus

    def frames(self) -> Iterator[Frame]:
        bus = self.open()
        channel = self.channel if self.channel is not None else getattr(bus, "channel", None)
        channel = str(channel) if channel is not None else None
        start = last = time.monotonic()
        while not self.stop:
            try:
                msg = bus.recv(timeout=0.1)
            except Exception as exc:
                raise SourceError(f"bus {self.name}: {exc}") from None
            now = time.monotonic()
            if msg is None:
                if self.idle_timeout is not None and now - last >= self.idle_timeout:
                    return
                if self.duration is not None and now - start >= self.duration:
                    return
                yield None  # type: ignore[misc]  # a pause: the consumer flushes its output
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
                duration: float | None = None) -> TextSource | MessageSource:
    """The source for a path (``-`` = stdin) or, without one, the live bus."""
    if path is None:
        return BusSource(interface, channel, bitrate, idle_timeout, duration)
    if path == "-":
        return TextSource("-")
    lower = path.lower()
    base = lower[:-3] if lower.endswith(".gz") else lower
    if base.endswith(PYTHON_CAN_SUFFIXES):
        return LogReaderSource(path)
    return TextSource(path)
