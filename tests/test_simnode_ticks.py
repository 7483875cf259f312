"""Nodes without a sample thread of their own (``sample_thread=False``) and the runner's one tick thread.

What a node shows must not depend on how often it is ticked: the node-level
tests drive ``WheelSensorNode`` on a fake clock with a scripted source (yaw
a ramp of 0.0001° per sample k, so a value says which sample it is) and
compare a node ticked at every sample with one ticked every 0.37 s. The
runner tests use ``SimulatedSensors`` on python-can's virtual bus.
"""

from __future__ import annotations

import itertools
import math
import struct
import threading
import time
from collections.abc import Iterator
from functools import partial
from typing import Any

import can
import canopen
import numpy as np
import pytest

from toecan import testing
from toecan.geometry import mean_euler
from toecan.node import WheelSensorNode
from toecan.protocol import EULER_DEG_PER_LSB, data_path
from toecan.simnode import SimulatedSensorNode, SimulatedSensors
from toecan.testing.bus import BusConfig, FrameWatcher

SENSOR_EDS = str(data_path("eds/toe_sensor.eds"))
RATE_HZ = 100.0
RAMP_DEG = 0.001  # yaw of sample k: RAMP_DEG · k (20 samples span 0.02°, within the stationarity limit)
_channels = itertools.count(1)


wait_until = partial(testing.wait_until, timeout_s=10.0, poll_s=0.01)  # this file's default


class RampSource:
    """Samples k = 1, 2, … at 100 Hz: yaw RAMP_DEG·k, pitch 1°, roll −2°; ``faulty`` and ``clipped`` are sets of k."""

    rate_hz = RATE_HZ

    def __init__(self) -> None:
        self.faulty: set[int] = set()
        self.clipped: set[int] = set()
        self.reads = 0
        self._k = 1

    def read_until(self, t_s: float) -> Any:
        self.reads += 1
        k_last = int(math.floor(t_s * self.rate_hz + 1e-9))
        ks = np.arange(self._k, k_last + 1)
        self._k = max(self._k, k_last + 1)
        block = type("Block", (), {})()
        block.t_s = ks / self.rate_hz
        block.euler_deg = np.column_stack([RAMP_DEG * ks, np.full(len(ks), 1.0), np.full(len(ks), -2.0)])
        block.accel_g = np.array([[0.0, 0.0, 17.0 if int(k) in self.clipped else 1.0] for k in ks]).reshape(-1, 3)
        block.fault = np.array([int(k) in self.faulty for k in ks], dtype=bool)
        return block

    def close(self) -> None:
        pass


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class NodeOnFakeClock:
    """A ``sample_thread=False`` node on a fake clock; a client network and a frame watcher beside it."""

    def __init__(self) -> None:
        self.config = BusConfig("virtual", f"test-ticks-{next(_channels)}")
        self.clock = FakeClock()
        self.source = RampSource()
        self.watch = FrameWatcher(self.config)
        self.server = canopen.Network(self.config.open())
        self.client = canopen.Network(self.config.open())
        for net in (self.server, self.client):
            net.NOTIFIER_CYCLE = 0.1
            net.connect()
        self.remote = self.client.add_node(1, SENSOR_EDS)
        self.remote.sdo.RESPONSE_TIMEOUT = 2.0
        self.node = WheelSensorNode(1, self.source, clock=self.clock, sample_thread=False)
        self.node.start(self.server)

    def advance(self, seconds: float, tick_every_s: float | None) -> None:
        """Let fake time pass, ticking the node every ``tick_every_s`` (None: never)."""
        end = self.clock.t + seconds
        if tick_every_s is not None:
            while self.clock.t + tick_every_s <= end + 1e-9:
                self.clock.t += tick_every_s
                self.node.tick()
        self.clock.t = end

    def close(self) -> None:
        self.node.stop()
        self.client.disconnect()
        self.server.disconnect()
        self.watch.close()


@pytest.fixture
def fake() -> Iterator[NodeOnFakeClock]:
    rig = NodeOnFakeClock()
    yield rig
    rig.close()


def yaw_of_tpdo1(msg: can.Message) -> float:
    return struct.unpack_from("<h", bytes(msg.data))[0] * EULER_DEG_PER_LSB


# ------------------------------------------------------------------------------------------- node level
def test_a_node_without_a_sample_thread_starts_none() -> None:
    rig = NodeOnFakeClock()
    try:
        assert rig.node.sample_thread is False
        assert not [t for t in threading.enumerate() if t.name == "toecan-node-1"]
        assert rig.source.reads == 0  # nothing reads the source until a tick, a SYNC or an SDO request
    finally:
        rig.close()


def test_a_tick_skips_the_read_only_within_its_period_of_the_last_one(fake: NodeOnFakeClock) -> None:
    """``tick(skip_within_s)``: nothing is read when a SYNC or SDO read happened less than that long ago,
    and it reads what is due once that time has passed (what the runner's 25 Hz ticks do beside SYNC)."""
    fake.node.tick(skip_within_s=0.04)
    assert fake.source.reads == 1  # never read before: reads
    fake.clock.t += 0.03
    fake.node.tick(skip_within_s=0.04)
    assert fake.source.reads == 1  # read 0.03 s ago
    fake.clock.t += 0.011
    fake.node.tick(skip_within_s=0.04)
    assert fake.source.reads == 2  # 0.041 s since the last read
    fake.clock.t += 0.001
    fake.node.tick()
    assert fake.source.reads == 3  # no skip asked for: always reads
    assert fake.node._last_sample_t == pytest.approx(0.04)  # nothing lost: every sample due by now (k = 4) read


def capture_pose(tick_every_s: float) -> Any:
    """CAPTURE of 20 samples commanded at fake time 1.005 s after start, the node ticked as given."""
    rig = NodeOnFakeClock()
    try:
        rig.node.sdo[0x2100][4].raw = 20  # local access: the command path only, no SDO-request read
        rig.advance(1.005, tick_every_s)
        rig.node.sdo[0x2100][1].raw = 2  # CAPTURE
        rig.advance(0.6, tick_every_s)
        assert rig.node.sdo[0x2100][2].raw == 2  # captured
        return rig.node.poses[0]
    finally:
        rig.close()


def test_a_capture_gets_the_same_samples_read_one_by_one_or_in_batches() -> None:
    one_by_one = capture_pose(0.01)
    batched = capture_pose(0.37)  # samples from before the command are still unread when it comes
    assert batched == one_by_one
    # the first 20 samples stamped after the command (t = k/100 > 1.005 s): k = 101..120, mean k = 110.5
    assert batched.samples == 20
    expected = mean_euler(np.column_stack([RAMP_DEG * np.arange(101, 121), np.ones(20), -2 * np.ones(20)]))
    assert batched.euler_deg == pytest.approx(tuple(expected), abs=1e-9)
    assert batched.euler_deg[0] == pytest.approx(RAMP_DEG * 110.5, abs=1e-9)


def test_a_sync_reads_the_due_samples_first(fake: NodeOnFakeClock) -> None:
    fake.advance(0.1, 0.1)  # one tick: samples 1..10
    fake.client.nmt.send_command(1)  # NMT start all
    wait_until(lambda: fake.node.nmt_state == 5, "OPERATIONAL")
    fake.advance(0.4, None)  # no tick for 0.4 s: samples 11..50 are due but unread
    fake.client.sync.transmit()
    msg = fake.watch.wait_for(0x181)
    # sample 50 (0.05° = 9 counts of 180/32768°), not sample 10 (0.01° = 2 counts) from the last tick
    assert round(yaw_of_tpdo1(msg) / EULER_DEG_PER_LSB) == 9


def test_an_sdo_request_reads_the_due_samples_first(fake: NodeOnFakeClock) -> None:
    fake.advance(0.2, 0.2)  # one tick: samples 1..20
    fake.advance(1.8, None)  # samples up to 200 due, unread
    raw = fake.remote.sdo[0x2000][1].raw  # yaw, INTEGER16 counts
    assert raw == 36  # sample 200: 0.2° / (180/32768°) = 36.4 counts (sample 20 would be 4)


def test_only_sdo_requests_for_sampled_objects_read_the_source(fake: NodeOnFakeClock) -> None:
    """0x1017 (heartbeat time) says nothing about the samples: no read; 0x2002 (status) and 0x2100 do."""
    fake.advance(0.2, 0.2)
    reads = fake.source.reads
    fake.advance(0.5, None)
    assert fake.remote.sdo[0x1017].raw == 100
    assert fake.source.reads == reads
    fake.remote.sdo[0x2002].raw
    assert fake.source.reads == reads + 1
    fake.remote.sdo[0x2100][2].raw
    assert fake.source.reads == reads + 2


def test_a_fault_and_a_clipped_sample_inside_a_batch_raise_and_clear_their_emcy(fake: NodeOnFakeClock) -> None:
    """Samples 15 (IMU fault flag) and 17 (17 g) read in one block of 30: EMCY 0x5000 and 0xFF00, each
    followed by its error reset (0x0000), as sample-by-sample reading would send them."""
    fake.advance(0.1, 0.1)
    fake.source.faulty = {15}
    fake.source.clipped = {17}
    fake.advance(0.3, 0.3)  # one tick: samples 11..40
    wait_until(lambda: len(fake.watch.frames(0x81)) >= 4, "four EMCY frames")
    codes = [struct.unpack_from("<H", bytes(m.data))[0] for m in fake.watch.frames(0x81)]
    assert codes == [0xFF00, 0x0000, 0x5000, 0x0000]
    assert fake.node.error_register == 0
    assert [h & 0xFFFF for h in fake.node.error_history] == [0x5000, 0xFF00]  # newest first


# ------------------------------------------------------------------------------------------- the runner
@pytest.fixture
def bus_config() -> BusConfig:
    return BusConfig("virtual", f"test-ticks-runner-{next(_channels)}")


def test_the_runner_drives_all_its_nodes_from_one_tick_thread(bus_config: BusConfig) -> None:
    with bus_config.open() as bus:
        sims = SimulatedSensors(bus, wheels="FL,FR,RL,RR", grade="paper").start()
        try:
            names = [t.name for t in threading.enumerate()]
            assert names.count("toecan-sim-tick") == 1
            assert not [n for n in names if n.startswith("toecan-node-")]
            assert all(not node.sample_thread for node in sims.nodes.values())
            wait_until(lambda: all(node._have_sample for node in sims.nodes.values()), "samples in every node")
        finally:
            sims.stop()
        assert "toecan-sim-tick" not in [t.name for t in threading.enumerate()]


def test_the_runner_refuses_a_bad_tick_rate() -> None:
    for bad in (0, -1.0, float("nan"), True, "25"):
        with pytest.raises(ValueError, match="tick_hz must be a number"):
            SimulatedSensors(wheels="FL", tick_hz=bad)  # type: ignore[arg-type]


def test_tpdos_follow_a_turn_however_rarely_the_runner_ticks(bus_config: BusConfig) -> None:
    """Ticks every 5 s; the sensor turns 90° over 2 s; SYNC every 0.2 s meanwhile: each TPDO1 has a larger
    yaw (a TPDO from the last tick's sample would repeat it)."""
    with bus_config.open() as bus, FrameWatcher(bus_config, [0x181]) as watch:
        sims = SimulatedSensors(bus, wheels="FL", grade="paper", tick_hz=0.2).start()
        client = canopen.Network(bus_config.open())
        try:
            client.NOTIFIER_CYCLE = 0.1
            client.connect()
            remote = client.add_node(1, str(data_path("eds/toe_sensor_sim.eds")))
            remote.sdo.RESPONSE_TIMEOUT = 2.0
            client.nmt.send_command(1)
            wait_until(lambda: sims["FL"].nmt_state == 5, "OPERATIONAL")
            remote.sdo[0x5F00][2].raw = 90.0
            remote.sdo[0x5F00][3].raw = 2.0
            remote.sdo[0x5F00][1].raw = 2  # turn
            for _ in range(6):
                n = len(watch.frames(0x181))
                client.sync.transmit()
                wait_until(lambda: len(watch.frames(0x181)) > n, "TPDO1")
                time.sleep(0.2)
            yaws = [yaw_of_tpdo1(m) for m in watch.frames(0x181)]
            assert len(yaws) == 6
            # a minimum-jerk turn: slow at first, but every 0.2 s far more than the 0.01° noise
            assert np.all(np.diff(yaws) > 0.1), yaws
        finally:
            client.disconnect()
            sims.stop()


# ------------------------------------------------------------------- SYNC off the Notifier thread
def test_a_late_sync_is_queued_for_the_tick_thread_and_answered_in_order(bus_config: BusConfig) -> None:
    """A SYNC handled late (the Notifier thread behind its receive queue), or behind queued ones, is only
    queued: the Notifier goes on to the next frame (an SDO request, say) at once, and the owner's thread
    answers the queued SYNCs in order. A SYNC on time with nothing queued is answered at once (issue 14:
    "no valid SDO answer from node 3" under load, when the Notifier answered every SYNC itself)."""
    with bus_config.open() as bus, FrameWatcher(bus_config, [0x181]) as watch:
        network = canopen.Network(bus)
        network.NOTIFIER_CYCLE = 0.1
        node = SimulatedSensorNode(1, "FL", grade="paper", sample_thread=False)
        network.add_node(node)
        network.connect()
        wakes: list[int] = []
        node.defer_syncs(lambda: wakes.append(1))
        try:
            node.start()
            node._on_nmt(0, bytearray([1, 0]), time.time())  # OPERATIONAL
            wait_until(lambda: node.nmt_state == 5, "OPERATIONAL")
            wait_until(lambda: (node.tick(), node._have_sample)[1], "a sample")
            node._on_sync(0x80, bytearray(), time.time() - 1.0)  # a second late
            node._on_sync(0x80, bytearray(), time.time())  # on time, but behind a queued one
            assert len(wakes) == 2 and watch.frames(0x181) == []  # nothing answered on this thread
            assert node.answer_syncs() == 2
            node._on_sync(0x80, bytearray(), time.time())  # on time, nothing queued: at once
            wait_until(lambda: len(watch.frames(0x181)) == 3, "three TPDO1s")
            assert len(wakes) == 2 and node.answer_syncs() == 0
            counters = [m.data[7] for m in watch.frames(0x181)]  # 0x2003, the last byte of TPDO1
            assert counters == [1, 2, 3]
        finally:
            node.stop()
            network.disconnect()


def test_an_sdo_request_sees_the_syncs_before_it(bus_config: BusConfig) -> None:
    """SYNC, then at once an SDO read of the counter 0x2003: the answer counts that SYNC (the order of events on
    the bus is kept although SYNCs are answered on another thread)."""
    with bus_config.open() as bus:
        sims = SimulatedSensors(bus, wheels="FL", grade="paper", tick_hz=0.2).start()
        client = canopen.Network(bus_config.open())
        try:
            client.NOTIFIER_CYCLE = 0.1
            client.connect()
            remote = client.add_node(1, str(data_path("eds/toe_sensor_sim.eds")))
            remote.sdo.RESPONSE_TIMEOUT = 5.0
            client.nmt.send_command(1)
            wait_until(lambda: sims["FL"].nmt_state == 5 and sims["FL"]._have_sample, "OPERATIONAL, sampling")
            for n in range(1, 6):
                client.sync.transmit()
                assert remote.sdo[0x2003].raw == n
        finally:
            client.disconnect()
            sims.stop()


def test_sdo_answers_stay_prompt_while_syncs_are_expensive(bus_config: BusConfig) -> None:
    """Four sensors whose every sample read costs 20 ms (a starved CPU), SYNC at 100 Hz: a SYNC's reading
    costs 80 ms, eight SYNC periods. Answered on the Notifier, the SYNCs piled up in its receive queue and
    an SDO request waited behind seconds of them; now SYNCs queued behind each other share one read, and
    every SDO answer comes well within the client's (generous) timeout."""
    with bus_config.open() as bus:
        sims = SimulatedSensors(bus, grade="paper", tick_hz=0.2).start()
        client = canopen.Network(bus_config.open())
        task = None
        try:
            for node in sims.nodes.values():
                real = node.sim_source.read_until

                def slow(t_s: float, real: Any = real) -> Any:
                    time.sleep(0.02)
                    return real(t_s)

                node.sim_source.read_until = slow  # type: ignore[method-assign]
            client.NOTIFIER_CYCLE = 0.1
            client.connect()
            remotes = [client.add_node(i, str(data_path("eds/toe_sensor_sim.eds"))) for i in (1, 2, 3, 4)]
            for r in remotes:
                r.sdo.RESPONSE_TIMEOUT = 1.5  # about ten times what an answer takes now
                r.sdo.MAX_RETRIES = 1  # one attempt (canopen: 0 would retry forever)
            client.nmt.send_command(1)
            wait_until(lambda: all(n.nmt_state == 5 for n in sims.nodes.values()), "OPERATIONAL")
            task = client.sync.start(0.01)
            deadline = time.monotonic() + 5.0  # the old backlog grew by 0.9 s per second
            while time.monotonic() < deadline:
                for r in remotes:
                    assert r.sdo[0x5F00][4].raw == 0  # idle; raises SdoCommunicationError if it comes too late
        finally:
            if task is not None:
                client.sync.stop()
            client.disconnect()
            sims.stop()
