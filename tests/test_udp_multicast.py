"""Across processes without vcan: python-can's udp_multicast, isolated per group, from the plain install.

Each test takes its own multicast group and port (python-can's configuration
``CAN_CONFIG='{"port": …}'`` for the child processes), so parallel test runs on
the shared machine never hear each other.
"""

from __future__ import annotations

import json
import os
import random
import sys
import threading
from pathlib import Path

import can
import pytest

from toecan.alignment import WHEELS, truth_result
from toecan.canbus import open_bus
from toecan.sim import Vehicle
from toecan.testing.processes import CanProcess
from toecan.testing.waiting import wait_until

REPO = Path(__file__).resolve().parents[1]
CAR = REPO / "examples" / "car.json"
# Every process on udp_multicast receives every frame, its own included, in Python: on the shared 2-core
# machine a 100 Hz bus with 100 ms heartbeats starves the sensors' process (SDO answers after > 1 s,
# heartbeats late). The slower bus the README gives for loaded machines keeps the test about the path.
LOAD_TOLERANT = ("--sync-hz", "25", "--heartbeat-ms", "500")


def _group_and_port() -> tuple[str, str, int]:
    r = random.Random(os.getpid() ^ int.from_bytes(os.urandom(4), "little"))
    a, b = r.randrange(1, 255), r.randrange(1, 255)
    return f"239.74.{a}.{b}", f"239.74.{a}.{b % 254 + 1}", r.randrange(40000, 49000)


class _Collector:
    """Every frame a bus receives, in a thread."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.frames: list[can.Message] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            m = self.bus.recv(timeout=0.05)
            if m is not None:
                self.frames.append(m)

    def ids(self) -> list[int]:
        return [m.arbitration_id for m in list(self.frames)]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.bus.shutdown()


def test_msgpack_is_a_dependency_of_the_plain_install() -> None:
    """udp_multicast needs msgpack: the demo install (pip install -e .) must bring it, not only the test extra."""
    from importlib.metadata import requires

    unconditional = [r for r in requires("toecan") or [] if "extra ==" not in r]
    assert any(r.startswith("msgpack") for r in unconditional), unconditional


@pytest.mark.parametrize("family", ["ipv4", "ipv6"])
def test_two_groups_on_one_port_do_not_hear_each_other(family: str) -> None:
    g1, g2, port = _group_and_port()
    if family == "ipv6":
        g1, g2 = "ff15::" + g1.split(".", 2)[2].replace(".", ":"), "ff15::" + g2.split(".", 2)[2].replace(".", ":")
    a = _Collector(open_bus(interface="udp_multicast", channel=g1, port=port))
    b = _Collector(open_bus(interface="udp_multicast", channel=g2, port=port))
    plain = _Collector(can.Bus(interface="udp_multicast", channel=g1, port=port))  # python-can alone, same channel
    try:
        with open_bus(interface="udp_multicast", channel=g1, port=port) as tx1, \
                open_bus(interface="udp_multicast", channel=g2, port=port) as tx2:
            tx1.send(can.Message(arbitration_id=0x181, data=b"\x01", is_extended_id=False))
            wait_until(lambda: 0x181 in a.ids() and 0x181 in plain.ids(), timeout_s=10,
                       what="the frame on group 1 at group 1's receivers")
            # Once group 1's receivers have it, group 2's socket had it queued too if it were delivered there.
            tx2.send(can.Message(arbitration_id=0x702, data=b"\x05", is_extended_id=False))
            wait_until(lambda: 0x702 in b.ids(), timeout_s=10, what="the frame on group 2 at group 2's receiver")
        assert 0x181 not in b.ids(), "group 2 received group 1's frame (python-can binds ('', port))"
        assert 0x702 not in a.ids(), "group 1 received group 2's frame"
    finally:
        for c in (a, b, plain):
            c.close()


def test_the_receive_buffer_holds_seconds_of_traffic_not_a_fifth_of_one() -> None:
    """A Python receiver on a loaded machine falls behind; with the default 208 KiB the kernel dropped frames."""
    import socket

    from toecan.canbus import RECEIVE_BUFFER_BYTES

    g, _, port = _group_and_port()
    with open_bus(interface="udp_multicast", channel=g, port=port) as bus, \
            socket.socket(fileno=os.dup(bus.fileno())) as sock:
        size = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    rmem_max = int(Path("/proc/sys/net/core/rmem_max").read_text()) if Path("/proc/sys/net/core/rmem_max").exists() else 0
    # root may force the size; anyone else gets at most net.core.rmem_max (the kernel doubles what it grants)
    wanted = RECEIVE_BUFFER_BYTES if os.geteuid() == 0 else min(RECEIVE_BUFFER_BYTES, 2 * rmem_max)
    assert size >= wanted, (size, wanted)


def test_a_machine_without_a_network_gets_the_route_to_add(tmp_path: Path) -> None:
    """No default route: python-can says only "could not create or configure socket"; toecan says what to do.

    Runs in a network namespace of its own with only the loopback (``unshare -n``, root), then adds the route.
    """
    import shutil
    import subprocess

    assert os.geteuid() == 0 and shutil.which("unshare") and shutil.which("ip"), \
        "this test needs root, unshare (util-linux) and ip (iproute2) for a network namespace without a network"
    probe = tmp_path / "probe.py"
    probe.write_text(
        "import can\n"
        "from toecan.canbus import open_bus\n"
        "try:\n"
        "    with open_bus(interface='udp_multicast', channel='239.74.9.9') as a, \\\n"
        "            open_bus(interface='udp_multicast', channel='239.74.9.9') as b:\n"
        "        a.send(can.Message(arbitration_id=0x123, data=b'\\x01', is_extended_id=False))\n"
        "        print('received', b.recv(5.0) is not None)\n"
        "except can.CanInitializationError as exc:\n"
        "    print('error', exc)\n", encoding="utf-8")
    script = (f"ip link set lo up && {sys.executable} {probe} && ip route add 224.0.0.0/4 dev lo && "
              f"{sys.executable} {probe}")
    proc = subprocess.run(["unshare", "-n", "sh", "-c", script], capture_output=True, text=True, timeout=120)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith(("error", "received"))]
    assert len(lines) == 2, proc.stdout + proc.stderr
    assert lines[0].startswith("error") and "ip route add 224.0.0.0/4 dev lo" in lines[0], lines[0]
    assert lines[1] == "received True", proc.stdout + proc.stderr  # and the route it names is enough


def test_a_bus_that_is_not_udp_multicast_is_left_alone() -> None:
    from toecan.canbus import prepare_udp_multicast

    with can.Bus(interface="virtual", channel="test-canbus-virtual") as bus:
        assert prepare_udp_multicast(bus) is False


def _recv_past_errors(bus: can.BusABC) -> can.Message | None:
    """The next frame, past datagrams python-can cannot unpack (a plain bus hears the test's junk too)."""
    for _ in range(10):
        try:
            return bus.recv(timeout=5.0)
        except can.CanOperationError:
            continue
    return None


def test_a_bus_receives_each_frame_in_one_call_with_python_cans_checks_and_timestamps() -> None:
    """``BlockingReceive``: what python-can's receive gives (frames, kernel timestamps, the timeout's None,
    a malformed datagram's CanOperationError and the next frame after it), also after python-can's own
    send made the socket non-blocking, and a closed bus's error says the bus is gone."""
    import socket
    import time

    from toecan.udpreceive import BlockingReceive
    from toecan.master.ingest import Ingest

    group, _, port = _group_and_port()
    bus = open_bus(interface="udp_multicast", channel=group, port=port)
    plain = can.Bus(interface="udp_multicast", channel=group, port=port)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
    try:
        assert isinstance(bus._recv_internal, BlockingReceive)  # type: ignore[attr-defined]
        for round_ in ("blocking", "after a send with a timeout"):
            before = time.time()
            plain.send(can.Message(arbitration_id=0x181, data=bytes([1, 2, 3]), is_extended_id=False))
            m = bus.recv(timeout=5.0)
            assert m is not None and m.arbitration_id == 0x181 and bytes(m.data) == b"\x01\x02\x03", round_
            assert before - 0.5 < m.timestamp < time.time() + 0.5  # the kernel's receive time, on the wall clock
            t0 = time.monotonic()
            assert bus.recv(timeout=0.3) is None  # nothing sent: the timeout ends the wait
            assert time.monotonic() - t0 >= 0.25
            raw.sendto(b"\xc1 not msgpack", (group, port))
            with pytest.raises(can.CanOperationError, match="could not unpack"):
                bus.recv(timeout=5.0)
            plain.send(can.Message(arbitration_id=0x281, data=b"", is_extended_id=False))
            m = bus.recv(timeout=5.0)
            assert m is not None and m.arbitration_id == 0x281  # the bad datagram cost nothing after it
            bus.send(can.Message(arbitration_id=0x701, data=b"\x05", is_extended_id=False), timeout=0.5)
            assert _recv_past_errors(plain) is not None  # (python-can's send set a socket timeout: the fallback)
            own = bus.recv(timeout=5.0)  # python-can's udp_multicast hears its own frames
            assert own is not None and own.arbitration_id == 0x701
    finally:
        raw.close()
        plain.shutdown()
        bus.shutdown()
    closed = open_bus(interface="udp_multicast", channel=group, port=port)
    closed.shutdown()
    with pytest.raises(can.CanOperationError) as failure:
        closed._recv_internal(timeout=0.1)  # type: ignore[attr-defined]
    assert Ingest._bus_gone(failure.value)


def _python_cans_verdict(datagram: bytes) -> tuple[int, bytes] | None | str:
    """What python-can's own receive makes of a datagram, put as ``decode_udp_frame`` puts it (``"refused"``)."""
    from can.interfaces.udp_multicast.utils import unpack_message

    try:
        m = unpack_message(datagram, replace={"timestamp": 1.0}, check=True)
    except Exception:
        return "refused"
    if m.is_remote_frame or m.is_error_frame or m.is_fd or m.is_extended_id:  # not for an 11-bit CANopen device
        return None
    return m.arbitration_id, bytes(m.data)


def test_a_datagram_is_judged_as_python_can_judges_it() -> None:
    """``decode_udp_frame`` against python-can's ``unpack_message(check=True)``: frames python-can makes and
    every way a datagram can fail its checks, each with python-can's verdict (its refusal as ValueError);
    what an 11-bit CANopen device does not take (remote, error, FD, 29-bit frames) is None."""
    import msgpack
    from can.interfaces.udp_multicast.utils import pack_message

    from toecan.udpreceive import decode_udp_frame

    def frame(**fields: object) -> bytes:
        d = msgpack.unpackb(pack_message(can.Message(arbitration_id=0x181, data=b"\x01\x02", is_extended_id=False)))
        d.update(fields)
        return bytes(msgpack.packb(d, use_bin_type=True))

    made = [pack_message(m) for m in (
        can.Message(arbitration_id=0x80, data=b"", is_extended_id=False),
        can.Message(arbitration_id=0x601, data=bytes(range(8)), is_extended_id=False),
        can.Message(arbitration_id=0x1FFFFFFF, data=b"\xff", is_extended_id=True),
        can.Message(arbitration_id=0x181, is_remote_frame=True, dlc=2, is_extended_id=False),
        can.Message(arbitration_id=0x181, is_error_frame=True, is_extended_id=False),
        can.Message(arbitration_id=0x181, data=bytes(12), is_fd=True, is_extended_id=False),
    )]
    broken = [
        b"\xc1 not msgpack", b"", msgpack.packb([1, 2, 3]), msgpack.packb({"nonsense": 1}),
        frame(arbitration_id=0x800), frame(arbitration_id=-1), frame(arbitration_id=0x20000000, is_extended_id=True),
        frame(dlc=9), frame(dlc=3), frame(dlc=-1), frame(data="text"), frame(is_remote_frame=True, is_error_frame=True),
        frame(bitrate_switch=True), frame(error_state_indicator=True), frame(is_remote_frame=True, is_fd=True),
        frame(data=bytes(9), dlc=9), frame(data=2**64 - 1), frame(data=-1), frame(data=3, dlc=3),
        frame(is_remote_frame=True, data=b"\x01", dlc=1),  # python-can drops a remote frame's data
    ]
    for datagram in made + broken + [frame(), frame(dlc=None), frame(channel="vcan9", is_rx=False)]:
        expected = _python_cans_verdict(datagram)
        if expected == "refused":
            with pytest.raises(ValueError):
                decode_udp_frame(datagram)
        else:
            got = decode_udp_frame(datagram)
            assert (got if got is None else (got[0], bytes(got[1]))) == expected, datagram
    assert decode_udp_frame(made[5], fd=True) == (0x181, bytearray(12))  # CAN FD on an FD bus: a frame
    with pytest.raises(ValueError):  # stricter than python-can, which takes 384.0 for 0x180
        decode_udp_frame(frame(arbitration_id=384.0))


def test_a_simulated_sensor_outlives_junk_datagrams_and_a_master_keeps_sending(caplog: pytest.LogCaptureFixture) -> None:
    """One datagram on the group that is not a frame ended python-can's Notifier thread in ``toecan sim``
    (deaf from then on: no SDO answer, no TPDO) and left canopen's ``send_message`` raising that error in
    the master's network for ever. Now the sensors count it and answer on; the master's network sends on."""
    import logging
    import socket

    import canopen

    from toecan.udpreceive import UdpReceiver
    from toecan.master.ingest import Ingest
    from toecan.simnode import SimulatedSensors

    group, _, port = _group_and_port()
    sims = SimulatedSensors(interface="udp_multicast", channel=group, bus_kwargs={"port": port}, wheels="FL")
    network = canopen.Network(open_bus(interface="udp_multicast", channel=group, port=port))
    ingest = Ingest({"FL": 1}, on_sample_set=lambda s: None)
    network.listeners.append(ingest)  # type: ignore[arg-type]
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
    try:
        sims.start()
        network.connect()
        ingest.notifier = network.notifier
        receiver = sims.network.notifier  # type: ignore[union-attr]
        assert isinstance(receiver, UdpReceiver)
        remote = network.add_node(canopen.RemoteNode(1, canopen.ObjectDictionary()))
        remote.sdo.RESPONSE_TIMEOUT = 5.0
        assert remote.sdo.upload(0x1017, 0) == (100).to_bytes(2, "little")
        with caplog.at_level(logging.WARNING, logger="toecan"):
            for _ in range(50):
                raw.sendto(b"\xc1 junk", (group, port))
            wait_until(lambda: receiver.malformed == 50 and ingest.errors == 50, timeout_s=10.0,
                       what="both ends to count the junk")
            network.check()  # python-can's stored error was cleared: canopen sends again
            assert remote.sdo.upload(0x1017, 0) == (100).to_bytes(2, "little")  # the sensor still answers
        warned = [r for r in caplog.records if "not a CAN frame" in r.getMessage()]
        assert 1 <= len(warned) <= 3 and all(r.levelno == logging.WARNING for r in warned)  # rate-limited
        assert not [r for r in caplog.records if r.levelno >= logging.ERROR]  # bus-caused: no ERROR line
    finally:
        raw.close()
        network.disconnect()
        sims.stop()
    assert receiver.exception is None


def test_toecan_dump_live_on_udp_multicast_skips_a_junk_datagram_and_shows_the_next_frame(
        caplog: pytest.LogCaptureFixture) -> None:
    """It ended with "could not unpack received message" at the first junk datagram on the group."""
    import logging
    import socket

    from toecan.dump.sources import BusSource

    group, _, port = _group_and_port()
    source = BusSource(interface="udp_multicast", channel=group, config={"port": port}, duration=20.0)
    plain = can.Bus(interface="udp_multicast", channel=group, port=port)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
    try:
        frames = source.frames()
        assert next(frames) is None  # open, nothing yet
        with caplog.at_level(logging.WARNING, logger="toecan.dump"):
            for _ in range(3):
                raw.sendto(b"\xc1 junk", (group, port))
            plain.send(can.Message(arbitration_id=0x181, data=b"\x01", is_extended_id=False))
            got = next(f for f in frames if f is not None)
        assert got.can_id == 0x181 and source.junk == 3
        assert [r.levelno for r in caplog.records if "not a CAN frame" in r.getMessage()] == [logging.WARNING]
    finally:
        source.stop = True
        raw.close()
        plain.shutdown()
        source.close()


def _child_env(port: int) -> dict[str, str]:
    return {"CAN_CONFIG": json.dumps({"port": port})}


@pytest.mark.slow
def test_sim_and_master_as_two_processes_over_udp_multicast_with_the_example_car(tmp_path: Path) -> None:
    """The README's cross-process path: toecan sim and toecan master --operator sim --quick, the example car."""
    group, _, port = _group_and_port()
    vehicle = Vehicle.from_json(CAR)
    truth = truth_result(vehicle.toe_deg, vehicle.camber_deg)
    # a python-can client that is not toecan, given the same channel and port, hears the same bus
    listener = _Collector(can.Bus(interface="udp_multicast", channel=group, port=port))
    sim = CanProcess(
        [sys.executable, "-m", "toecan", "sim", "-i", "udp_multicast", "-c", group, "--vehicle", str(CAR),
         "--seed", "7", "--state-dir", str(tmp_path / "state")],
        name="toecan sim", env=_child_env(port), ready=r"toecan sim: 4 sensors up", ready_timeout_s=60.0,
    )
    try:
        with sim:
            master = CanProcess(
                [sys.executable, "-m", "toecan", "master", "-i", "udp_multicast", "-c", group, "--operator", "sim",
                 "--quick", "--json", "--spec", "demo", *LOAD_TOLERANT],
                name="toecan master", env=_child_env(port),
            )
            with master:
                rc = master.wait(timeout_s=300.0)
                output = master.output
    finally:
        listener.close()
    assert rc == 0, output + "\n" + sim.describe()
    d = json.loads(next(line for line in output.splitlines() if line.startswith("{")))
    for w in WHEELS:  # the sensors were given the example car's truth (navigation grade from the file)
        assert d["truth"]["toe_deg"][w] == pytest.approx(vehicle.toe_deg[w], abs=1e-5)
        assert d["measured"]["toe_deg"][w] == pytest.approx(vehicle.toe_deg[w], abs=0.02)
        assert d["measured"]["camber_deg"][w] == pytest.approx(vehicle.camber_deg[w], abs=0.02)
    for a in ("front", "rear"):
        assert d["measured"]["total_toe_deg"][a] == pytest.approx(truth.total_toe_deg[a], abs=0.02)
    ids = set(listener.ids())
    assert {0x80, 0x181, 0x184, 0x390, 0x710} <= ids, sorted(hex(i) for i in ids)  # SYNC, sensor and master PDOs


@pytest.mark.slow
def test_a_master_on_another_group_does_not_find_sensors_on_the_same_port(tmp_path: Path) -> None:
    """The issue's case: a master on .124 configured sensors on .123. Now it finds none and says so."""
    group, other, port = _group_and_port()
    sim = CanProcess(
        [sys.executable, "-m", "toecan", "sim", "-i", "udp_multicast", "-c", group, "--seed", "1"],
        name="toecan sim", env=_child_env(port), ready=r"toecan sim: 4 sensors up", ready_timeout_s=60.0,
    )
    with sim:
        master = CanProcess(
            [sys.executable, "-m", "toecan", "master", "-i", "udp_multicast", "-c", other, "--operator", "sim",
             "--quick", "--boot-timeout", "3", *LOAD_TOLERANT],
            name="toecan master", env=_child_env(port),
        )
        with master:
            rc = master.wait(timeout_s=120.0)
            output = master.output
        # and the sensors on their own group were never configured by it: still no master on their group
        assert sim.running, sim.describe()
    assert rc == 1, output
    assert "no answer from FL (node 1)" in output, output
