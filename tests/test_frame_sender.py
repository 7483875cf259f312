"""The simulator's cheap paths (issue 14, the sim's CPU): they change no byte on the wire and no status bit.

- ``toecan.udpsend.UdpFrameSender``: the datagrams are byte for byte what python-can's own ``bus.send``
  sends for canopen's frames, a plain python-can bus on the group receives them, and the sending
  process no longer hears its own TPDOs (it received and unpacked each of them before).
"""

from __future__ import annotations

import os
import random
import threading
import time

import can
import numpy as np
import pytest
from can.interfaces.udp_multicast.utils import pack_message

from toecan.canbus import open_bus
from toecan.udpsend import UdpFrameSender, open_frame_sender
from toecan.simnode import SimulatedSensors
from toecan.testing import wait_until


def _group(family: str) -> tuple[str, int]:
    r = random.Random(os.getpid() ^ int.from_bytes(os.urandom(4), "little"))
    a, b = r.randrange(1, 255), r.randrange(1, 255)
    group = f"239.74.{a}.{b}" if family == "ipv4" else f"ff15:7079:7468:6f6e:6465:6d6f:{a:x}:{b:x}"
    return group, r.randrange(40000, 49000)


@pytest.mark.parametrize("family", ["ipv4", "ipv6"])
def test_the_datagrams_are_python_cans_own_and_a_plain_bus_receives_them(family: str) -> None:
    group, port = _group(family)
    bus = open_bus(interface="udp_multicast", channel=group, port=port)
    plain = can.Bus(interface="udp_multicast", channel=group, port=port)  # a third party: python-can only
    sender = open_frame_sender(bus)
    try:
        assert isinstance(sender, UdpFrameSender)
        rng = random.Random(7)
        frames = [(cob, bytes(rng.randrange(256) for _ in range(n)))
                  for cob in (0x080, 0x181, 0x2FF, 0x701, 0x7FF) for n in range(9)]
        for cob, data in frames:
            assert sender.encode(cob, data) == pack_message(
                can.Message(arbitration_id=cob, data=data, is_extended_id=False)), (hex(cob), data)
        sender.send(frames)
        got = []
        deadline = time.monotonic() + 10
        while len(got) < len(frames) and time.monotonic() < deadline:
            m = plain.recv(0.2)
            if m is not None:
                got.append((m.arbitration_id, bytes(m.data)))
        assert got == frames
        assert bus.recv(0.3) is None  # the sending bus does not hear them back
        plain.send(can.Message(arbitration_id=0x601, data=b"\x40\x00\x10\x00\x00\x00\x00\x00", is_extended_id=False))
        m = bus.recv(5.0)
        assert m is not None and m.arbitration_id == 0x601  # but it hears everyone else
    finally:
        if sender is not None:
            sender.close()
        plain.shutdown()
        bus.shutdown()


def test_every_other_bus_gets_no_sender() -> None:
    with can.Bus(interface="virtual", channel=f"no-sender-{os.getpid()}") as bus:
        assert open_frame_sender(bus) is None


class _Heard:
    """What the sim's socket delivers (``UdpReceiver`` judges every datagram with ``decode_udp_frame``),
    before canopen's dispatch drops what nobody subscribed to."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        import toecan.udpreceive

        self.ids: list[int] = []
        decode = toecan.udpreceive.decode_udp_frame

        def heard(datagram: bytes, fd: bool = False) -> tuple[int, bytearray] | None:
            frame = decode(datagram, fd)
            if frame is not None:
                self.ids.append(frame[0])
            return frame

        monkeypatch.setattr(toecan.udpreceive, "decode_udp_frame", heard)


def test_toecan_sim_on_udp_multicast_does_not_hear_its_own_tpdos(monkeypatch: pytest.MonkeyPatch) -> None:
    """Four sensors at 25 Hz SYNC: a plain python-can bus gets every TPDO; the sim's own socket none of them
    (it received, unpacked and filtered out 800 a second at 100 Hz)."""
    group, port = _group("ipv4")
    heard = _Heard(monkeypatch)
    sims = SimulatedSensors(interface="udp_multicast", channel=group, bus_kwargs={"port": port}).start()
    plain = can.Bus(interface="udp_multicast", channel=group, port=port)
    try:
        assert sims.network is not None
        plain.send(can.Message(arbitration_id=0x000, data=b"\x01\x00", is_extended_id=False))  # NMT start all
        wait_until(lambda: all(n.nmt_state == 0x05 for n in sims.nodes.values()), "the sensors OPERATIONAL", 20)
        tpdos: list[int] = []
        deadline = time.monotonic() + 60
        while len(tpdos) < 200 and time.monotonic() < deadline:
            plain.send(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False))
            t_end = time.monotonic() + 0.04
            while (left := t_end - time.monotonic()) > 0:
                m = plain.recv(left)
                if m is not None and 0x181 <= m.arbitration_id <= 0x284:
                    tpdos.append(m.arbitration_id)
        assert len(tpdos) >= 200 and set(tpdos) == {0x181, 0x182, 0x183, 0x184, 0x281, 0x282, 0x283, 0x284}
        assert 0x080 in heard.ids  # the sim hears the bus ...
        assert not [i for i in heard.ids if 0x181 <= i <= 0x284], "the sim received its own TPDOs"  # ... not itself
    finally:
        plain.shutdown()
        sims.stop()


def test_a_batch_goes_out_at_its_end_in_order_and_periodic_frames_keep_their_period_and_data() -> None:
    """``batch()`` queues this thread's frames and sends them in one ``sendmmsg``, the same datagrams in the
    same order (more than fit one call too); ``send_periodic`` sends at once, then every period, carries
    what ``update`` gave it, and ends with ``stop``."""
    group, port = _group("ipv4")
    bus = open_bus(interface="udp_multicast", channel=group, port=port)
    plain = can.Bus(interface="udp_multicast", channel=group, port=port)
    sender = open_frame_sender(bus)
    try:
        assert isinstance(sender, UdpFrameSender)
        frames = [(0x181 + i % 4, bytes([i % 256]) * (i % 9)) for i in range(70)]  # over two sendmmsg calls

        def received(n: int, timeout: float = 10.0) -> list[tuple[int, bytes]]:
            got: list[tuple[int, bytes]] = []
            deadline = time.monotonic() + timeout
            while len(got) < n and time.monotonic() < deadline:
                m = plain.recv(0.2)
                if m is not None:
                    got.append((m.arbitration_id, bytes(m.data)))
            return got

        with sender.batch():
            sender.send(frames[:40])
            with sender.batch():  # nested: sent at the outer end
                sender.send(frames[40:])
            assert plain.recv(0.3) is None  # nothing before the batch ends
        assert received(len(frames)) == frames

        task = sender.send_periodic(0x701, b"\x7f", 0.1)
        first = received(1, 2.0)
        t0 = time.monotonic()
        assert first == [(0x701, b"\x7f")]
        task.update(b"\x05")
        later = received(5, 5.0)
        assert len(later) == 5 and later[-1] == (0x701, b"\x05") and set(later) <= {(0x701, b"\x7f"), (0x701, b"\x05")}
        assert time.monotonic() - t0 >= 0.35  # every 0.1 s, not in a burst
        task.stop()
        time.sleep(0.3)
        while plain.recv(0.05) is not None:
            pass
        assert plain.recv(0.5) is None  # stopped
        assert bus.recv(0.2) is None  # the sending bus heard none of it
    finally:
        if sender is not None:
            sender.close()
        plain.shutdown()
        bus.shutdown()


def test_periodic_frames_of_one_period_share_a_phase_after_their_first_frame() -> None:
    """Heartbeats of four nodes that start 30 ms apart: each first frame goes out at once, then they come
    together (one wake-up, one sendmmsg), each still every period."""
    group, port = _group("ipv4")
    bus = open_bus(interface="udp_multicast", channel=group, port=port)
    plain = can.Bus(interface="udp_multicast", channel=group, port=port)
    sender = open_frame_sender(bus)
    tasks = []
    try:
        assert isinstance(sender, UdpFrameSender)
        for k in range(4):
            tasks.append(sender.send_periodic(0x701 + k, b"\x05", 0.2))
            time.sleep(0.03)
        heard: dict[int, list[float]] = {0x701 + k: [] for k in range(4)}
        deadline = time.monotonic() + 10
        while min(len(v) for v in heard.values()) < 6 and time.monotonic() < deadline:
            m = plain.recv(0.2)
            if m is not None and m.arbitration_id in heard:
                heard[m.arbitration_id].append(m.timestamp)  # the kernel's receive time, not when read here
        assert min(len(v) for v in heard.values()) >= 6
        starts = [v[0] for v in heard.values()]
        assert max(starts) - min(starts) >= 0.06  # the first frames at once, as the nodes started
        # from the third frame on (the second may come early) all four go out together, a period apart
        for n in (2, 3, 4):
            at = [v[n] for v in heard.values()]
            assert max(at) - min(at) < 0.05, (n, at)
        for v in heard.values():
            gaps = np.diff(v[2:6])
            assert np.all((gaps > 0.1) & (gaps < 0.3)), gaps
    finally:
        for t in tasks:
            t.stop()
        sender.close()
        plain.shutdown()
        bus.shutdown()


def test_batches_of_several_threads_at_once_arrive_whole() -> None:
    """The SYNC answers, the tick thread and the periodic frames send at the same time: every datagram arrives
    intact (the sendmmsg buffers are shared), each thread's frames in their order."""
    group, port = _group("ipv4")
    bus = open_bus(interface="udp_multicast", channel=group, port=port)
    receiver = open_bus(interface="udp_multicast", channel=group, port=port)  # its large buffer: the burst fits
    sender = open_frame_sender(bus)
    try:
        assert isinstance(sender, UdpFrameSender)
        n_threads, rounds = 4, 100

        def hammer(k: int) -> None:
            for r in range(rounds):
                with sender.batch():
                    sender.send([(0x181 + k, bytes([r, k, 1])), (0x281 + k, bytes([r, k, 2, 3, 4, 5, 6, 7]))])

        threads = [threading.Thread(target=hammer, args=(k,)) for k in range(n_threads)]
        for t in threads:
            t.start()
        got: list[tuple[int, bytes]] = []
        deadline = time.monotonic() + 20
        while len(got) < 2 * n_threads * rounds and time.monotonic() < deadline:
            m = receiver.recv(0.2)  # a datagram mixed from two batches would not unpack: CanOperationError
            if m is not None:
                got.append((m.arbitration_id, bytes(m.data)))
        for t in threads:
            t.join()
        for k in range(n_threads):
            mine = [g for g in got if g[0] in (0x181 + k, 0x281 + k)]
            assert mine == [f for r in range(rounds)
                            for f in ((0x181 + k, bytes([r, k, 1])), (0x281 + k, bytes([r, k, 2, 3, 4, 5, 6, 7])))]
    finally:
        if sender is not None:
            sender.close()
        receiver.shutdown()
        bus.shutdown()


def test_toecan_sim_heartbeats_go_out_from_its_sender_and_it_does_not_hear_them(monkeypatch: pytest.MonkeyPatch) -> None:
    group, port = _group("ipv4")
    heard = _Heard(monkeypatch)
    sims = SimulatedSensors(interface="udp_multicast", channel=group, bus_kwargs={"port": port}, wheels="FL,FR").start()
    plain = can.Bus(interface="udp_multicast", channel=group, port=port)
    try:
        assert sims.network is not None
        beats: list[tuple[int, bytes]] = []
        deadline = time.monotonic() + 30
        while len(beats) < 10 and time.monotonic() < deadline:
            m = plain.recv(0.5)
            if m is not None and m.arbitration_id in (0x701, 0x702):
                beats.append((m.arbitration_id, bytes(m.data)))
        assert {b[0] for b in beats} == {0x701, 0x702} and {b[1] for b in beats} == {b"\x7f"}  # PRE-OPERATIONAL
        plain.send(can.Message(arbitration_id=0x000, data=b"\x01\x01", is_extended_id=False))  # NMT start node 1
        wait_until(lambda: sims["FL"].nmt_state == 0x05, "FL OPERATIONAL", 20)
        deadline = time.monotonic() + 30
        states = set()
        while (0x701, b"\x05") not in states and time.monotonic() < deadline:
            m = plain.recv(0.5)
            if m is not None and m.arbitration_id == 0x701:
                states.add((m.arbitration_id, bytes(m.data)))
        assert (0x701, b"\x05") in states  # the heartbeat follows the NMT state
        assert not [i for i in heard.ids if 0x701 <= i <= 0x77F], "the sim received its own heartbeats"
    finally:
        plain.shutdown()
        sims.stop()
