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
also receives each frame in one system call (``toecan.udpreceive.BlockingReceive``)
where python-can makes two. Every other interface is returned as opened.
A python-can client that is not toecan still hears every group on its port
(python-can's behaviour); give distinct ports (``port`` in python-can's
configuration) where such clients share a host. :func:`standard_frames_only`
keeps 29-bit frames from a canopen network's nodes.
"""

from __future__ import annotations

import logging
import os
import socket
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import can

__all__ = ["open_bus", "prepare_udp_multicast", "standard_frames_only", "RECEIVE_BUFFER_BYTES", "IP_MULTICAST_ALL",
           "IPV6_MULTICAST_ALL"]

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
            from toecan.udpreceive import BlockingReceive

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
