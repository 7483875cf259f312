"""Opening a python-can bus for toecan: python-can's own bus, with udp_multicast channels isolated per group.

python-can's ``udp_multicast`` interface binds its socket to ``("", port)``
(any address, default port 43113) and joins the channel's multicast group.
Linux (``IP_MULTICAST_ALL``, on by default) then delivers to that socket the
datagrams of *every* group some socket on the host joined on that port, so a
master on 239.0.0.2 would hear, and configure, sensors on 239.0.0.1. BSD
stacks (macOS) deliver a group's datagrams only to sockets that joined it.

:func:`open_bus` opens ``can.Bus(**kwargs)`` unchanged (same channel, same
port, same wire format: any python-can client given the same channel, and
the same port where one is given, sees the same traffic) and on Linux turns
``IP_MULTICAST_ALL`` (``IPV6_MULTICAST_ALL``) off on the bus's socket, so the
bus receives only its own group, and asks for a larger receive buffer
(:data:`RECEIVE_BUFFER_BYTES`; the kernel caps it at ``net.core.rmem_max``
unless the process is root): a Python receiver on a loaded machine falls
behind for a few hundred milliseconds at a time, and the default 208 KiB
holds only about a fifth of a second of a four-sensor bus, after which the
kernel drops datagrams (the frames are lost: udp_multicast is lossy). It
also receives each frame in one system call (:class:`BlockingReceive`) where
python-can makes two. Every other interface is returned as opened.
A python-can client that is not toecan still hears every group on its port
(python-can's behaviour); give distinct ports (``port`` in python-can's
configuration) where such clients share a host.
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
from typing import TYPE_CHECKING, Any, Iterator

if TYPE_CHECKING:
    import can

__all__ = ["open_bus", "prepare_udp_multicast", "standard_frames_only", "BlockingReceive", "UdpReceiver", "decode_udp_frame",
           "is_junk_datagram", "open_frame_sender",
           "UdpFrameSender", "PeriodicFrame", "RECEIVE_BUFFER_BYTES", "IP_MULTICAST_ALL", "IPV6_MULTICAST_ALL"]

log = logging.getLogger(__name__)

#: Linux socket options (linux/in.h, linux/in6.h); Python's socket module does not name them.
IP_MULTICAST_ALL = 49
IPV6_MULTICAST_ALL = 29
SO_RCVBUFFORCE = 33

#: Receive buffer asked for on a udp_multicast socket: several seconds of a four-sensor bus at 100 Hz.
RECEIVE_BUFFER_BYTES = 8 * 1024 * 1024


def open_bus(**kwargs: Any) -> can.BusABC:
    """``can.Bus(**kwargs)`` (python-can's configuration fills what is not given), group-isolated on udp_multicast."""
    import errno

    import can

    try:
        bus = can.Bus(**kwargs)
    except can.CanInitializationError as exc:
        cause = exc.__cause__
        if isinstance(cause, OSError) and cause.errno in (errno.ENODEV, errno.ENETUNREACH, errno.EADDRNOTAVAIL):
            # udp_multicast joins its group on the interface of the route to it: a machine without a
            # network (no default route) has none
            raise can.CanInitializationError(
                f"{exc}: {cause.strerror} — no network interface carries multicast here; on a machine without "
                "a network add a route over the loopback (IPv4 groups): Linux 'ip route add 224.0.0.0/4 dev lo', "
                "macOS 'route add -net 224.0.0.0/4 -interface lo0'"
            ) from exc
        raise
    try:
        if prepare_udp_multicast(bus):
            BlockingReceive.install(bus)
    except BaseException:
        bus.shutdown()
        raise
    return bus


def standard_frames_only(network: Any) -> None:
    """Have a canopen ``Network`` (before ``connect``) hand only 11-bit frames to its nodes and services.

    Why: canopen's listener passes a frame's id on whatever its format, so a CAN 2.0B frame whose 29-bit
    id has the value 0x000 (another protocol's, on a shared bus) was obeyed as an NMT command, and one
    of 0x600 + id was answered as an SDO request. toecan's devices use 11-bit COB-IDs only (29-bit ones
    are refused with 0x06090030), so 29-bit frames are not theirs."""
    from canopen.network import MessageListener

    class StandardFrames(MessageListener):
        def on_message_received(self, msg: Any) -> None:
            if not msg.is_extended_id:
                super().on_message_received(msg)

    network.listeners = [StandardFrames(network) if type(li) is MessageListener else li for li in network.listeners]


def is_junk_datagram(exc: BaseException) -> bool:
    """Whether a receive error is python-can's udp_multicast refusing one datagram (``BlockingReceive`` and
    python-can's own receive say "could not unpack received message"): the bus works, a sender on the
    group sent something that is not a frame."""
    import can

    return isinstance(exc, can.CanOperationError) and str(exc).startswith("could not unpack received message")


class BlockingReceive:
    """A python-can ``UdpMulticastBus``'s ``_recv_internal`` as one blocking ``recvmsg`` with ``SO_RCVTIMEO``.

    python-can waits in ``select`` and then reads with ``recvmsg``: two system
    calls per frame, each a few tens of microseconds on a busy machine's cold
    caches, and a simulator or master receives a frame per SYNC and sensor.
    This reads the same datagram, with the same kernel timestamp, checks and
    errors (``unpack_message(check=True)``, ``CanOperationError``), in one call
    that the socket's receive timeout ends. Where that cannot hold it leaves
    python-can's own receive in charge: a send with a timeout made the socket
    non-blocking (python-can's ``settimeout``), a poll (timeout 0), or no
    nanosecond timestamps (not Linux).
    """

    def __init__(self, bus: Any, fallback: Any) -> None:
        mc = bus._multicast  # python-can 4.6's (pinned) GeneralPurposeUdpMulticastBus
        self._bus, self._fallback = bus, fallback
        self._sock: socket.socket = mc._socket
        self._max, self._anc = int(mc.max_buffer), int(mc.received_ancillary_buffer_size)
        self._stamp = str(mc.received_timestamp_struct)
        self._timeout: float | None = None  # what SO_RCVTIMEO is set to (None: not set yet)

    @classmethod
    def install(cls, bus: Any) -> bool:
        """Give ``bus`` this receive (True), or leave it as it is where python-can's internals differ (False)."""
        try:
            if not bus._multicast.timestamp_nanosecond:
                return False
            bus._recv_internal = cls(bus, bus._recv_internal)
        except AttributeError:
            log.debug("udp_multicast: python-can's receive kept (its internals differ)")
            return False
        return True

    def __call__(self, timeout: float | None) -> "tuple[can.Message | None, bool]":
        import can
        from can.interfaces.udp_multicast.bus import SO_TIMESTAMPNS
        from can.interfaces.udp_multicast.utils import unpack_message

        sock = self._sock
        if timeout is not None and timeout <= 0 or sock.gettimeout() is not None:
            return self._fallback(timeout)
        wait = 0.0 if timeout is None else max(timeout, 1e-6)  # SO_RCVTIMEO 0: wait for ever
        try:
            if wait != self._timeout:
                sec = int(wait)
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, struct.pack("ll", sec, int((wait - sec) * 1e6)))
                self._timeout = wait
            data, ancillary, _, _ = sock.recvmsg(self._max, self._anc)
        except BlockingIOError:
            return None, False  # the timeout ran out
        except OSError as exc:
            raise can.CanOperationError(f"Failed to receive from the IP/UDP socket: {exc}", exc.errno) from exc
        if len(ancillary) != 1 or ancillary[0][0] != socket.SOL_SOCKET or ancillary[0][1] != SO_TIMESTAMPNS:
            raise can.CanOperationError("received control message type that was not requested")
        seconds, nanoseconds = struct.unpack(self._stamp, ancillary[0][2])
        if nanoseconds >= 1_000_000_000:
            raise can.CanOperationError(f"Timestamp nanoseconds field was out of range: {nanoseconds} not less than 1e9")
        try:
            msg = unpack_message(data, replace={"timestamp": seconds + nanoseconds * 1.0e-9}, check=True)
        except Exception as exc:
            raise can.CanOperationError("could not unpack received message") from exc
        if msg.is_fd and not self._bus.protocol == can.CanProtocol.CAN_FD:
            return None, False
        return msg, False


#: The fields of python-can's udp_multicast datagram (a msgpack map of ``can.Message``'s arguments).
_FRAME_FIELDS = frozenset({"timestamp", "arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "channel",
                           "dlc", "data", "is_fd", "is_rx", "bitrate_switch", "error_state_indicator"})


def decode_udp_frame(datagram: bytes, fd: bool = False) -> tuple[int, bytearray] | None:
    """A python-can udp_multicast datagram as ``(can_id, data)`` of an 11-bit data frame; None for a frame
    a CANopen device here does not take (remote, error, CAN FD on a classic bus, and 29-bit frames: the
    devices use 11-bit COB-IDs, and on other buses the simulator's filters pass only those);
    ``ValueError`` for a datagram that ``unpack_message(check=True)`` would refuse (not msgpack, unknown
    fields, an id, DLC or flag ``can.Message`` would not take) or whose id or DLC is not an integer.

    The same verdicts as python-can's, without building a ``can.Message`` (``UdpReceiver``)."""
    import msgpack

    try:
        d = msgpack.unpackb(datagram, raw=False)
    except Exception as exc:  # msgpack raises several kinds for bytes that are not one msgpack object
        raise ValueError(f"not a msgpack frame ({type(exc).__name__})") from None
    if not isinstance(d, dict) or not d.keys() <= _FRAME_FIELDS:
        raise ValueError("not python-can's frame format")
    can_id, data = d.get("arbitration_id", 0), d.get("data")
    extended, remote, error = d.get("is_extended_id", True), d.get("is_remote_frame", False), d.get("is_error_frame", False)
    is_fd, brs, esi = d.get("is_fd", False), d.get("bitrate_switch", False), d.get("error_state_indicator", False)
    if type(can_id) is not int or not 0 <= can_id < (0x20000000 if extended else 0x800):
        raise ValueError(f"arbitration id {can_id!r} out of range")
    try:
        payload = bytearray() if data is None or remote else bytearray(data)
    except (TypeError, ValueError):
        raise ValueError("data is not bytes") from None
    dlc = d.get("dlc")
    dlc = len(payload) if dlc is None else dlc
    if type(dlc) is not int or not 0 <= dlc <= (64 if is_fd else 8):
        raise ValueError(f"DLC {dlc!r} out of range")
    if remote and (error or is_fd or data):
        raise ValueError("a remote frame with an error flag, CAN FD or data")
    if not remote and dlc != len(payload):
        raise ValueError(f"DLC {dlc} for {len(payload)} data bytes")
    if not is_fd and (brs or esi):
        raise ValueError("CAN FD flags on a classic frame")
    if remote or error or extended or (is_fd and not fd):
        return None
    return can_id, payload


class UdpReceiver:
    """The frames of a python-can ``udp_multicast`` bus handed to a canopen ``Network.notify``, on a thread of
    its own: the Notifier of a process that owns its bus (``toecan sim``); a ``can.Notifier`` stand-in
    (``stop``, ``exception``), so canopen's ``disconnect`` and ``check`` work as before.

    Why: python-can's Notifier thread ends at the first datagram it cannot unpack when no listener
    handles the error (canopen's does not), and one junk datagram on the group left a ``toecan sim``
    deaf: no SDO answer, no TPDO, until restarted. And each frame went through ``can.Message``,
    ``BusABC.recv`` and two listener layers, about a tenth of the simulator's CPU at 100 Hz SYNC. This
    reads each datagram as ``BlockingReceive`` does (one ``recvmsg``, the kernel's timestamp), judges it
    as python-can would (``decode_udp_frame``), and hands data frames on. A datagram that is not a frame
    is counted (``malformed``) and logged at most once a second (anyone on the group can send one); a
    receive error (the bus closed) ends the thread with one line, kept in ``exception``.
    """

    def __init__(self, network: Any, cycle_s: float = 0.1) -> None:
        import can

        bus = network.bus
        mc = bus._multicast  # python-can 4.6's (pinned) GeneralPurposeUdpMulticastBus, as BlockingReceive reads it
        if not mc.timestamp_nanosecond:
            raise ValueError("udp_multicast without nanosecond timestamps")
        self._network, self._sock = network, mc._socket
        self._max, self._anc = int(mc.max_buffer), int(mc.received_ancillary_buffer_size)
        self._stamp = struct.Struct(str(mc.received_timestamp_struct))
        self._fd = bus.protocol == can.CanProtocol.CAN_FD
        self._cycle_s = float(cycle_s)
        self.malformed = 0
        self._malformed_logged_s = -math.inf
        self._malformed_since_log = 0
        self.exception: BaseException | None = None
        self._stopped = False
        self._thread = threading.Thread(target=self._run, name="toecan-udp-receive", daemon=True)
        self._thread.start()

    @classmethod
    def attach(cls, network: Any) -> "UdpReceiver | None":
        """Receive ``network``'s udp_multicast bus with this (it becomes ``network.notifier``); None for any
        other bus, or where python-can's internals differ (connect the network as usual then)."""
        try:
            from can.interfaces.udp_multicast import UdpMulticastBus
        except ImportError:  # pragma: no cover - python-can always ships it
            return None
        if not (sys.platform.startswith("linux") and isinstance(network.bus, UdpMulticastBus)):
            return None
        try:
            receiver = cls(network)
        except (AttributeError, ValueError) as exc:
            log.debug("udp_multicast: python-can's Notifier kept (%s)", exc)
            return None
        network.notifier = receiver
        return receiver

    def _run(self) -> None:
        from can.interfaces.udp_multicast.bus import SO_TIMESTAMPNS

        sock, size, anc, stamp, fd = self._sock, self._max, self._anc, self._stamp.unpack, self._fd
        network = self._network
        try:
            sec = int(self._cycle_s)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, struct.pack("ll", sec, int((self._cycle_s - sec) * 1e6)))
            while not self._stopped:
                try:
                    datagram, ancillary, _, _ = sock.recvmsg(size, anc)
                except (BlockingIOError, TimeoutError):  # SO_RCVTIMEO (or a socket timeout python-can's send set)
                    continue
                try:
                    frame = decode_udp_frame(datagram, fd)
                except ValueError as exc:
                    self._malformed(exc)
                    continue
                if frame is None:
                    continue
                if len(ancillary) == 1 and ancillary[0][1] == SO_TIMESTAMPNS:
                    seconds, nanoseconds = stamp(ancillary[0][2])
                    timestamp = seconds + nanoseconds * 1.0e-9
                else:
                    timestamp = time.time()
                try:
                    network.notify(frame[0], frame[1], timestamp)
                except Exception:  # a callback's failure is its own (canopen's listener logs it the same way)
                    log.exception("udp_multicast: handling frame 0x%X failed", frame[0])
        except OSError as exc:
            if not self._stopped:
                self.exception = exc
                log.error("udp_multicast: receiving stopped (%s): this process hears the bus no more", exc)

    def _malformed(self, exc: ValueError) -> None:
        self.malformed += 1
        self._malformed_since_log += 1
        now = time.monotonic()
        if now - self._malformed_logged_s >= 1.0:
            log.warning("udp_multicast: a datagram that is not a CAN frame ignored (%s; %d since the last line, "
                        "%d in all)", exc, self._malformed_since_log, self.malformed)
            self._malformed_logged_s, self._malformed_since_log = now, 0

    def stop(self, timeout: float | None = None) -> None:
        """End the thread (it notices within one receive cycle)."""
        self._stopped = True
        if self._thread is not threading.current_thread():
            self._thread.join(timeout if timeout is not None else 5.0)


def prepare_udp_multicast(bus: Any) -> bool:
    """Make a python-can ``UdpMulticastBus`` receive only its own group, with a larger receive buffer.

    True when the bus now hears only its group; False for any other bus.

    Uses only the bus's public ``fileno()``. On Linux a kernel without the
    option (IPv4 before 2.6.31, IPv6 before 4.20) leaves the bus as python-can
    made it, with a warning; elsewhere (macOS, BSD) the stack already isolates.
    """
    try:
        from can.interfaces.udp_multicast import UdpMulticastBus
    except ImportError:  # pragma: no cover - python-can always ships it
        return False
    if not isinstance(bus, UdpMulticastBus):
        return False
    sock = socket.socket(fileno=os.dup(bus.fileno()))  # the same socket: options set here apply to the bus's
    try:
        _enlarge_receive_buffer(sock)
        if not sys.platform.startswith("linux"):
            return True
        if sock.family == socket.AF_INET6:
            sock.setsockopt(socket.IPPROTO_IPV6, IPV6_MULTICAST_ALL, 0)
        else:
            sock.setsockopt(socket.IPPROTO_IP, IP_MULTICAST_ALL, 0)
    except OSError as exc:
        log.warning("udp_multicast %s: cannot restrict the socket to its own group (%s); it also receives the other "
                    "groups joined on this host on the same port: give each bus its own port", bus.channel_info, exc)
        return False
    finally:
        sock.close()
    return True


def _enlarge_receive_buffer(sock: socket.socket) -> None:
    """Ask for RECEIVE_BUFFER_BYTES (forced past rmem_max where the process may); keep what the kernel gives."""
    if sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) >= RECEIVE_BUFFER_BYTES:
        return
    if sys.platform.startswith("linux"):
        try:
            sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, RECEIVE_BUFFER_BYTES)  # needs CAP_NET_ADMIN
            return
        except OSError:
            pass
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
    except OSError as exc:  # macOS refuses sizes above kern.ipc.maxsockbuf: keep the default
        log.debug("udp_multicast: receive buffer left at %d bytes (%s)",
                  sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF), exc)


# ----------------------------------------------------------------------------------------------------------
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
