"""Sending a simulator's frames on python-can's ``udp_multicast`` cheaply, from a socket its bus does not hear.

``UdpFrameSender`` (made by ``open_frame_sender`` for a udp_multicast bus on Linux)
sends TPDOs, EMCYs and periodic frames (heartbeats) as python-can's own datagrams,
a SYNC's answers in one ``sendmmsg``; a socket filter keeps the bus from hearing
them back.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import math
import os
import socket
import struct
import sys
import threading
import time
from typing import Any, Iterator

__all__ = ["open_frame_sender", "UdpFrameSender", "PeriodicFrame"]

log = logging.getLogger(__name__)

#: Linux SO_ATTACH_FILTER / SO_DETACH_FILTER (asm-generic/socket.h).
SO_ATTACH_FILTER = 26
SO_DETACH_FILTER = 27


class UdpFrameSender:
    """Sends many CAN frames on a python-can ``udp_multicast`` bus cheaply, and keeps the bus from hearing them.

    Why: on udp_multicast every datagram a process sends loops back to its
    own socket, so a ``toecan sim`` of four sensors at 100 Hz SYNC received
    its own 800 TPDOs a second, each unpacked, made a ``can.Message`` and
    dispatched by the Notifier thread (about 65 µs of CPU each), and sending
    each went through ``can.Message`` and a msgpack dict of its own (about
    30 µs above the system call). This sender sends from a socket of its own
    (an ephemeral port, same group, port, TTL and interface as the bus), puts
    a socket filter on the bus's socket that drops the datagrams from that
    port (the bus then behaves as every other interface with
    ``receive_own_messages=False``), and builds each datagram from a template
    python-can's own ``pack_message`` made for that CAN-ID and length: the
    bytes on the wire are the ones ``bus.send`` would send (the receivers
    overwrite the timestamp with their receive time).

    Only the frames sent here are muted: what goes through ``bus.send``
    (canopen's SDO answers, NMT boot-up) is heard as before; ``toecan sim``
    also sends its heartbeats here (``send_periodic``) and a SYNC's TPDOs in
    one ``sendmmsg`` (``batch``). Another host whose sender happens to use
    the same ephemeral port number is muted too; such a sender sends only
    that process's PDOs, EMCYs and heartbeats, never what a sensor has to
    answer (python-can sends from the group's port).
    """

    def __init__(self, bus: Any, destination: tuple[Any, ...]) -> None:
        import can

        self._bus = bus
        self._destination = destination
        self._templates: dict[tuple[int, int], tuple[bytes, bytes]] = {}
        self._can = can
        bus_sock = socket.socket(fileno=os.dup(bus.fileno()))
        try:
            family = bus_sock.family
            tx = socket.socket(family, socket.SOCK_DGRAM)
            try:
                if family == socket.AF_INET6:
                    for opt in (socket.IPV6_MULTICAST_HOPS, socket.IPV6_MULTICAST_IF):
                        tx.setsockopt(socket.IPPROTO_IPV6, opt, bus_sock.getsockopt(socket.IPPROTO_IPV6, opt))
                    tx.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_LOOP, 1)
                    tx.bind(("::", 0))
                else:
                    tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL,
                                  bus_sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL))
                    tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF,
                                  bus_sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, 4))
                    tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
                    tx.bind(("", 0))
                self.port = int(tx.getsockname()[1])
                _attach_source_port_filter(bus_sock, self.port)
            except BaseException:
                tx.close()
                raise
        finally:
            bus_sock.close()
        self._tx = tx
        self._local = threading.local()  # .frames: the datagrams of the open batch() on this thread
        self._mmsg: _MultiMessage | None = None
        self._connected = False
        try:
            tx.connect(destination)  # connected: the kernel keeps the route instead of looking it up per datagram
            self._connected = True
            self._mmsg = _MultiMessage.open(tx.fileno())
        except OSError as exc:
            log.debug("udp_multicast: datagrams sent one by one (%s)", exc)
        self._failures = 0
        self._failure_logged_s = -math.inf
        self._closed = False
        self._periodic: list[PeriodicFrame] = []
        self._periodic_lock = threading.Lock()
        self._periodic_wake = threading.Event()
        self._periodic_thread: threading.Thread | None = None

    def _template(self, can_id: int, n: int) -> tuple[bytes, bytes]:
        """What python-can's ``pack_message`` makes of a frame with this id and length, split around its data."""
        import msgpack
        from can.interfaces.udp_multicast.utils import pack_message

        zeros = bytes(n)
        packed = pack_message(self._can.Message(arbitration_id=can_id, data=zeros, is_extended_id=can_id > 0x7FF))
        marker = msgpack.packb("data") + msgpack.packb(zeros, use_bin_type=True)
        if packed.count(marker) != 1:
            raise ValueError(f"python-can's udp_multicast format has no single data field for 0x{can_id:X}")
        at = packed.index(marker) + len(marker) - n
        pair = (packed[:at], packed[at + n:])
        self._templates[(can_id, n)] = pair
        return pair

    def encode(self, can_id: int, data: bytes) -> bytes:
        """The datagram of one frame (the bytes ``bus.send`` would send for canopen's ``can.Message``)."""
        pair = self._templates.get((can_id, len(data))) or self._template(can_id, len(data))
        return pair[0] + bytes(data) + pair[1]

    def send(self, frames: Any) -> None:
        """Send ``(can_id, data)`` frames in order; ``can.CanOperationError`` when the socket refuses one.

        Inside ``batch()`` on this thread they are only queued, and go out in order when it ends."""
        templates = self._templates
        datagrams = []
        for can_id, data in frames:
            pair = templates.get((can_id, len(data))) or self._template(can_id, len(data))
            datagrams.append((pair[0] + bytes(data) + pair[1], can_id))
        queued = getattr(self._local, "frames", None)
        if queued is not None:
            queued.extend(datagrams)
            return
        self._send_now(datagrams)

    @contextlib.contextmanager
    def batch(self) -> Iterator[None]:
        """Queue what this thread sends meanwhile and send it in one system call at the end (``sendmmsg``).

        Why: a SYNC makes every simulated sensor send its TPDOs; sent one by one, each datagram
        costs a system call and its own pass through the kernel's send path. The datagrams stay
        separate (python-can's udp_multicast format is one frame per datagram, every receiver reads
        them as before) and keep their order; only frames this sender sends are batched (canopen's
        SDO answers and heartbeats go through the bus at once). A failure is logged (rate-limited:
        at most one line a second, with the count since), since it happens after the caller has
        moved on. Nested batches send at the outermost end.
        """
        local = self._local
        if getattr(local, "frames", None) is not None:
            yield
            return
        queued: list[tuple[bytes, int]] = []
        local.frames = queued
        try:
            yield
        finally:
            local.frames = None
            if queued:
                try:
                    self._send_now(queued)
                except self._can.CanOperationError as exc:
                    self._failed(exc)

    def _send_now(self, datagrams: list[tuple[bytes, int]]) -> None:
        mmsg = self._mmsg
        try:
            if mmsg is not None and len(datagrams) > 1:
                mmsg.send([d for d, _ in datagrams])
                return
            if self._connected:
                for datagram, _ in datagrams:
                    self._tx.send(datagram)
            else:
                for datagram, _ in datagrams:
                    self._tx.sendto(datagram, self._destination)
        except OSError as exc:
            ids = ", ".join(f"0x{c:03X}" for _, c in datagrams)
            raise self._can.CanOperationError(f"udp_multicast: cannot send {ids}: {exc}") from exc

    def _failed(self, exc: Exception) -> None:
        self._failures += 1
        now = time.monotonic()
        if now - self._failure_logged_s >= 1.0:
            log.error("%s (%d failed batch(es) since the last line)", exc, self._failures)
            self._failures, self._failure_logged_s = 0, now

    def send_periodic(self, can_id: int, data: bytes, period: float, remote: bool = False) -> "PeriodicFrame":
        """canopen's ``Network.send_periodic`` through this sender: the frame now and every ``period`` s.

        Why: python-can runs a thread per periodic frame on udp_multicast, and the bus heard its own
        frames back: four simulated sensors' heartbeats every 100 ms were 40 thread wake-ups and 40
        datagrams unpacked and dropped a second. All of a sender's periodic frames share one thread
        (started with the first), sent from its own socket; the task has canopen's ``update`` and
        ``stop``. A frame with the period of one already running takes that one's phase after its
        first frame (sent at once, as always): its second comes up to a period early, and from then
        on they share a wake-up and a ``sendmmsg`` (four sensors' heartbeats at 100 ms were 40
        wake-ups a second, each dearer than the frames it sent).
        """
        if remote:
            raise ValueError("udp_multicast frame sender: no remote frames")
        task = PeriodicFrame(self, can_id, bytes(data), float(period))
        with self._periodic_lock:
            task.join = next((t for t in self._periodic if not t.stopped and t.join is None and t.period == task.period),
                             None)
            self._periodic.append(task)
            if self._periodic_thread is None:
                self._periodic_thread = threading.Thread(target=self._run_periodic, name="toecan-periodic-frames",
                                                         daemon=True)
                self._periodic_thread.start()
        self._periodic_wake.set()
        return task

    def _run_periodic(self) -> None:
        """Send every periodic frame when due (in the order they fall due), until ``close``."""
        while not self._closed:
            self._periodic_wake.clear()
            now = time.monotonic()
            with self._periodic_lock:
                tasks = [t for t in self._periodic if not t.stopped]
                self._periodic = tasks
            due = [t for t in tasks if t.due_s <= now]
            frames = []
            for t in sorted(due, key=lambda t: t.due_s):
                frames.append((t.can_id, t.data))
                t.due_s += t.period
                if t.due_s < now - t.period:  # this thread was held up: do not send the missed ones in a burst
                    t.due_s = now + t.period
            for t in due:
                peer, t.join = t.join, None
                if peer is not None and not peer.stopped:
                    t.due_s = peer.due_s  # in (now, now + period]: the peer was sent above or is still to come
            if frames:
                try:
                    self._send_now([(self.encode(c, d), c) for c, d in frames])
                except self._can.CanOperationError as exc:
                    if self._closed:
                        return
                    self._failed(exc)
            wait = min((t.due_s for t in tasks if not t.stopped), default=now + 1.0) - time.monotonic()
            self._periodic_wake.wait(max(wait, 0.0))

    def close(self) -> None:
        """Let the bus hear everything again and close the sending socket."""
        self._closed = True
        self._periodic_wake.set()
        thread = self._periodic_thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2)
        try:
            if self._bus.fileno() >= 0:
                with socket.socket(fileno=os.dup(self._bus.fileno())) as s:
                    s.setsockopt(socket.SOL_SOCKET, SO_DETACH_FILTER, 0)
        except (OSError, ValueError):
            pass  # the bus is closed already
        self._mmsg = None  # first: its file descriptor number is about to be free for reuse
        self._tx.close()


class PeriodicFrame:
    """A frame ``UdpFrameSender`` sends every ``period`` s (first at once), as canopen's ``PeriodicMessageTask``."""

    def __init__(self, sender: UdpFrameSender, can_id: int, data: bytes, period: float) -> None:
        if not (period > 0 and math.isfinite(period)):
            raise ValueError(f"period must be a positive number of s, got {period!r}")
        self._sender = sender
        self.can_id, self.data, self.period = can_id, data, period
        self.due_s = time.monotonic()
        self.stopped = False
        self.join: PeriodicFrame | None = None  # a frame of the same period whose phase this one takes after its first

    def update(self, data: bytes) -> None:
        """The next frames carry ``data`` (the period goes on undisturbed)."""
        self.data = bytes(data)

    def stop(self) -> None:
        self.stopped = True
        self._sender._periodic_wake.set()


class _Iovec(ctypes.Structure):
    _fields_ = [("base", ctypes.c_void_p), ("len", ctypes.c_size_t)]


class _Msghdr(ctypes.Structure):
    _fields_ = [("name", ctypes.c_void_p), ("namelen", ctypes.c_uint32), ("iov", ctypes.POINTER(_Iovec)),
                ("iovlen", ctypes.c_size_t), ("control", ctypes.c_void_p), ("controllen", ctypes.c_size_t),
                ("flags", ctypes.c_int)]


class _Mmsghdr(ctypes.Structure):
    _fields_ = [("hdr", _Msghdr), ("len", ctypes.c_uint)]


class _MultiMessage:
    """Linux ``sendmmsg(2)`` on a connected datagram socket, through ctypes (Python's socket module lacks it):
    up to ``slots`` datagrams of at most ``size`` bytes per call, from one buffer allocated once.

    Slot i is ``size`` bytes at offset i·size; a call copies all its datagrams in with one
    ``memmove`` (each padded to its slot) and sets the lengths only when they changed: a SYNC's
    TPDOs have the same lengths every time, and each ctypes call costs a microsecond or two.
    """

    def __init__(self, fd: int, sendmmsg: Any, slots: int = 32, size: int = 256) -> None:
        self._fd, self._sendmmsg, self.slots, self.size = fd, sendmmsg, slots, size
        self._lock = threading.Lock()
        self._buffer = ctypes.create_string_buffer(slots * size)
        self._iov = (_Iovec * slots)()
        self._msgs = (_Mmsghdr * slots)()
        self._lengths: list[int] = [0] * slots
        base = ctypes.addressof(self._buffer)
        for i in range(slots):
            self._iov[i].base = base + i * size
            self._msgs[i].hdr.iov = ctypes.pointer(self._iov[i])
            self._msgs[i].hdr.iovlen = 1

    @classmethod
    def open(cls, fd: int) -> "_MultiMessage | None":
        """None where the C library has no ``sendmmsg`` (the caller sends one datagram per call)."""
        try:
            fn = ctypes.CDLL(None, use_errno=True).sendmmsg
        except (OSError, AttributeError):
            return None
        fn.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_uint, ctypes.c_int]
        fn.restype = ctypes.c_int
        return cls(fd, fn)

    def send(self, datagrams: list[bytes]) -> None:
        """Send them in order (several calls if they do not fit); ``OSError`` as ``sendmmsg`` reports it.

        One caller at a time: the buffer is shared (the SYNC answers, the tick thread's and the
        periodic frames' thread all send)."""
        with self._lock:
            self._send(datagrams)

    def _send(self, datagrams: list[bytes]) -> None:
        start, size = 0, self.size
        while start < len(datagrams):
            chunk = datagrams[start:start + self.slots]
            n = 0
            for d in chunk:
                if len(d) > size:
                    break
                n += 1
            if n == 0:  # larger than a slot: on its own, the plain way
                os.write(self._fd, chunk[0])
                start += 1
                continue
            chunk = chunk[:n]
            packed = b"".join(d.ljust(size, b"\0") for d in chunk)
            ctypes.memmove(self._buffer, packed, len(packed))
            lengths = self._lengths
            for i, d in enumerate(chunk):
                if lengths[i] != len(d):
                    lengths[i] = self._iov[i].len = len(d)
            sent = self._sendmmsg(self._fd, ctypes.addressof(self._msgs), n, 0)
            if sent < 0:
                err = ctypes.get_errno()
                raise OSError(err, os.strerror(err))
            if sent == 0:  # not on a blocking socket; never spin on it
                raise OSError(0, "sendmmsg sent nothing")
            start += sent


def _attach_source_port_filter(sock: socket.socket, port: int) -> None:
    """A classic BPF socket filter: drop UDP datagrams whose source port is ``port`` (offset 0 of the UDP
    header, where a UDP socket's filter starts), accept every other."""
    program = [
        (0x28, 0, 0, 0),  # ldh [0]: the UDP source port
        (0x15, 0, 1, port),  # jeq #port, then drop, else accept
        (0x06, 0, 0, 0),  # ret #0: drop
        (0x06, 0, 0, 0xFFFFFFFF),  # ret: the whole datagram
    ]
    code = ctypes.create_string_buffer(b"".join(struct.pack("HBBI", *ins) for ins in program))
    sock.setsockopt(socket.SOL_SOCKET, SO_ATTACH_FILTER, struct.pack("@HP", len(program), ctypes.addressof(code)))


def open_frame_sender(bus: Any) -> UdpFrameSender | None:
    """A ``UdpFrameSender`` for a python-can ``udp_multicast`` bus on Linux; None for every other bus (send
    with ``bus.send`` then), or when the bus does not expose what the sender needs (logged at debug)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        from can.interfaces.udp_multicast import UdpMulticastBus
    except ImportError:  # pragma: no cover - python-can always ships it
        return None
    if not isinstance(bus, UdpMulticastBus):
        return None
    destination = getattr(getattr(bus, "_multicast", None), "_send_destination", None)  # python-can 4.x
    if not (isinstance(destination, tuple) and len(destination) >= 2):
        log.debug("udp_multicast: no send destination found on %r: frames go through bus.send", bus)
        return None
    try:
        return UdpFrameSender(bus, destination)
    except (OSError, ValueError) as exc:
        log.debug("udp_multicast: no own sender (%s): frames go through bus.send", exc)
        return None
