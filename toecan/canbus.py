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
kernel drops datagrams (the frames are lost: udp_multicast is lossy). Every
other interface is returned as opened.
A python-can client that is not toecan still hears every group on its port
(python-can's behaviour); give distinct ports (``port`` in python-can's
configuration) where such clients share a host.
"""

from __future__ import annotations

import logging
import os
import socket
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import can

__all__ = ["open_bus", "prepare_udp_multicast", "open_frame_sender", "UdpFrameSender", "RECEIVE_BUFFER_BYTES",
           "IP_MULTICAST_ALL", "IPV6_MULTICAST_ALL"]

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
        prepare_udp_multicast(bus)
    except BaseException:
        bus.shutdown()
        raise
    return bus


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
    (canopen's SDO answers, heartbeats) is heard as before. Another host
    whose sender happens to use the same ephemeral port number is muted too;
    such a sender sends only that process's PDOs and EMCYs, never what a
    sensor has to answer (python-can sends from the group's port).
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
        """Send ``(can_id, data)`` frames in order; ``can.CanOperationError`` when the socket refuses one."""
        sendto, dest, templates = self._tx.sendto, self._destination, self._templates
        for can_id, data in frames:
            pair = templates.get((can_id, len(data))) or self._template(can_id, len(data))
            try:
                sendto(pair[0] + bytes(data) + pair[1], dest)
            except OSError as exc:
                raise self._can.CanOperationError(f"udp_multicast: cannot send 0x{can_id:03X}: {exc}") from exc

    def close(self) -> None:
        """Let the bus hear everything again and close the sending socket."""
        try:
            if self._bus.fileno() >= 0:
                with socket.socket(fileno=os.dup(self._bus.fileno())) as s:
                    s.setsockopt(socket.SOL_SOCKET, SO_DETACH_FILTER, 0)
        except (OSError, ValueError):
            pass  # the bus is closed already
        self._tx.close()


def _attach_source_port_filter(sock: socket.socket, port: int) -> None:
    """A classic BPF socket filter: drop UDP datagrams whose source port is ``port`` (offset 0 of the UDP
    header, where a UDP socket's filter starts), accept every other."""
    import ctypes
    import struct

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
