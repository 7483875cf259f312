"""Receiving python-can's ``udp_multicast`` frames: in one system call, and past datagrams that are no frame.

``BlockingReceive`` is a bus's own receive in one ``recvmsg`` (``toecan.canbus.open_bus``
installs it). ``UdpReceiver`` is the receive thread of a process that owns its
bus (``toecan sim``): it hands frames straight to canopen. ``decode_udp_frame``
judges a datagram as python-can would, and ``is_junk_datagram`` tells a receive
error that is one bad datagram (anyone on the group can send one) from a bus
that failed.
"""

from __future__ import annotations

import logging
import socket
import struct
import sys
import threading
import time
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import can

from toecan.buslog import BusFaults

__all__ = ["BlockingReceive", "UdpReceiver", "decode_udp_frame", "is_junk_datagram"]

log = logging.getLogger(__name__)


def _set_receive_timeout(sock: socket.socket, seconds: float) -> None:
    """``SO_RCVTIMEO``: a blocking receive ends after ``seconds`` with ``BlockingIOError`` (0: waits for ever)."""
    sec = int(seconds)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, struct.pack("ll", sec, int((seconds - sec) * 1e6)))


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
                _set_receive_timeout(sock, wait)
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
    if type(data) is int and not 0 <= data <= 64:  # bytearray(n) is n zero bytes (python-can takes it): not 2**64
        raise ValueError(f"data {data!r} is not bytes")
    try:
        payload = bytearray() if data is None or remote else bytearray(data)  # a remote frame's data: dropped, as
    except (TypeError, ValueError, OverflowError, MemoryError):            # can.Message drops it
        raise ValueError("data is not bytes") from None
    dlc = d.get("dlc")
    dlc = len(payload) if dlc is None else dlc
    if type(dlc) is not int or not 0 <= dlc <= (64 if is_fd else 8):
        raise ValueError(f"DLC {dlc!r} out of range")
    if remote and (error or is_fd):
        raise ValueError("a remote frame with an error flag or CAN FD")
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
    is counted (``malformed``) and logged at most once a second (``faults``: anyone on the group can send one); a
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
        self.faults = BusFaults(log, "udp_multicast", interval_s=1.0)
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
            _set_receive_timeout(sock, self._cycle_s)
            while not self._stopped:
                try:
                    datagram, ancillary, _, _ = sock.recvmsg(size, anc)
                except (BlockingIOError, TimeoutError):  # SO_RCVTIMEO (or a socket timeout python-can's send set)
                    continue
                try:
                    frame = decode_udp_frame(datagram, fd)
                except Exception as exc:  # ValueError as a rule; whatever else a datagram makes of it, it is junk
                    self.faults.note("junk", "a datagram that is not a CAN frame ignored (%s)", exc)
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

    @property
    def malformed(self) -> int:
        """Datagrams received that were no frame."""
        return self.faults.count("junk")

    def stop(self, timeout: float | None = None) -> None:
        """End the thread (it notices within one receive cycle)."""
        self._stopped = True
        if self._thread is not threading.current_thread():
            self._thread.join(timeout if timeout is not None else 5.0)
