"""The master on a live virtual bus: boot-up handling, NMT, a shared canopen Network, injected bad frames."""

from __future__ import annotations

import time
from pathlib import Path

import can
import canopen
import numpy as np
import pytest

from test_master_rig import Rig, fast_config
from toecan.alignment import WHEELS
from toecan.calibration import sensor_frame
from toecan.master import AlignmentMaster, ConfigError, NodeNotFoundError
from toecan.protocol import NmtState
from toecan.simnode import SimulatedSensors
from toecan.testing import wait_until

pytestmark = pytest.mark.slow


def test_sensors_booting_after_the_master_are_configured_and_started(tmp_path: Path) -> None:
    ch = f"test-master-boot-{id(tmp_path)}"
    master = AlignmentMaster.open("virtual", ch, config=fast_config())
    events: list[str] = []
    master.on_event(lambda e: events.append(f"{e.kind.value}:{e.wheel}"))
    sensor_bus = can.Bus(interface="virtual", channel=ch)
    try:
        master.start(wait=False)
        # (by the end of this wait the master's start-up probes of the absent nodes are over)
        with pytest.raises(NodeNotFoundError, match=r"no answer from FL \(node 1\), FR \(node 2\)"):
            master.wait_for_nodes(timeout_s=2.0)
        with SimulatedSensors(sensor_bus, grade="navigation", state_dir=tmp_path):
            master.wait_for_nodes(timeout_s=10.0)
            for w in WHEELS:
                assert f"node-boot:{w}" in events and f"node-configured:{w}" in events
                info = master.node(w)
                assert info.alive and info.configured and info.boots == 1
            # heartbeat period written (0x1017) and the nodes OPERATIONAL: samples flow for every wheel
            assert master.sdo_read("RR", 0x1017, 0, "H") == 100
            r = master._engine.wait_for(lambda r: all(lw.samples > 20 for lw in r.wheels.values()), 5.0)
            assert all(lw.alive for lw in r.wheels.values())
            assert all(master.node(w).nmt_state == NmtState.OPERATIONAL for w in WHEELS)
    finally:
        master.close()
        sensor_bus.shutdown()


def test_start_returns_once_the_stored_calibrations_are_in_effect(tmp_path: Path, repo_root: Path) -> None:
    rig = Rig(tmp_path, start=False)
    try:
        # each sensor holds a calibration (0x2200, written in PRE-OPERATIONAL before any master runs)
        frame = sensor_frame((0.01, -0.02, 1.0))
        net = canopen.Network()
        net.connect(interface="virtual", channel=rig.channel)
        try:
            for w in WHEELS:
                node = canopen.RemoteNode(rig.master.config.node_id(w), str(repo_root / "eds" / "toe_sensor.eds"))
                net.add_node(node)
                for sub, v in enumerate([*frame.k, *frame.i, 0.001], start=1):
                    node.sdo[0x2200][sub].raw = float(v)
                node.sdo[0x2200][8].raw = 1
        finally:
            net.disconnect()
        m = rig.master
        engine_notify = m._engine._notify

        def busy_worker(*args: object) -> None:  # the readings worker takes each node's calibration late
            time.sleep(0.3)
            engine_notify(*args)  # type: ignore[arg-type]

        m._engine._notify = busy_worker  # type: ignore[method-assign]
        m.start()  # wait=True
        assert m.needs_calibration() == ()  # at once, with no polling
        for w in WHEELS:
            k = m._engine.tracks[w].frame.k  # type: ignore[union-attr]
            assert np.allclose(k, frame.k, atol=1e-6)  # REAL32 on the bus
    finally:
        rig.close()


def test_nmt_stop_and_start_and_the_readings_follow(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    try:
        m = rig.master
        m.nmt_stop("RL")
        r = rig.wait_reading(lambda r: "no samples" in r.wheels["RL"].reasons, 5.0)
        assert r.wheels["RL"].alive  # its heartbeat goes on: stopped, not lost
        deadline = time.monotonic() + 3.0
        while m.node("RL").nmt_state != NmtState.STOPPED and time.monotonic() < deadline:
            time.sleep(0.02)
        assert m.node("RL").nmt_state == NmtState.STOPPED
        n = r.wheels["RL"].samples
        m.nmt_start("RL")
        rig.wait_reading(lambda r: r.wheels["RL"].samples > n + 10 and "no samples" not in r.wheels["RL"].reasons, 5.0)
        assert "node-lost" not in rig.kinds()
    finally:
        rig.close()


def test_nmt_pre_operational_stops_the_samples_and_sdo_goes_on(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    try:
        m = rig.master
        m.nmt_pre_operational()  # every wheel
        r = rig.wait_reading(lambda r: all("no samples" in lw.reasons for lw in r.wheels.values()), 5.0)
        assert all(lw.alive for lw in r.wheels.values())  # heartbeats go on: pre-operational, not lost
        wait_until(lambda: all(m.node(w).nmt_state == NmtState.PRE_OPERATIONAL for w in WHEELS),
                   "PRE-OPERATIONAL heartbeats of every wheel", 5.0)
        assert m.sdo_read("FR", 0x1017, 0, "H") == 100  # SDO is served in PRE-OPERATIONAL
        n = {w: r.wheels[w].samples for w in WHEELS}
        m.nmt_start(["FL", "RR"])  # any iterable of wheels
        rig.wait_reading(lambda r: all(r.wheels[w].samples > n[w] + 10 for w in ("FL", "RR")), 5.0)
        assert m.node("FR").nmt_state == NmtState.PRE_OPERATIONAL
        assert "no samples" in m.reading().wheels["RL"].reasons  # type: ignore[union-attr]
        assert "node-lost" not in rig.kinds() and "node-boot" not in rig.kinds()
    finally:
        rig.close()


def test_nmt_reset_reboots_the_node_and_the_master_configures_it_again(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    try:
        m = rig.master
        assert m.node("RR").boots == 0 and m.node("RL").boots == 0  # adopted: they ran before the master
        for wheel, communication_only in (("RR", False), ("RL", True)):
            after = len(rig.events)
            m.nmt_reset(wheel, communication_only=communication_only)
            boot = rig.wait_event("node-boot", wheel, after=after)
            assert boot.data["bogus"] is False  # a real boot-up, followed by PRE-OPERATIONAL
            rig.wait_event("node-configured", wheel, after=after)
            m.wait_for_nodes([wheel])
            info = m.node(wheel)
            assert info.boots == 1 and info.configured and info.alive
            wait_until(lambda: m.node(wheel).nmt_state == NmtState.OPERATIONAL, f"{wheel} started again", 5.0)
            n = m.reading().wheels[wheel].samples  # type: ignore[union-attr]
            rig.wait_reading(lambda r: r.wheels[wheel].samples > n + 10, 5.0)
        assert m.node("FL").boots == 0 and m.node("FR").boots == 0  # only the wheels named were reset
    finally:
        rig.close()


def test_bad_frames_are_counted_and_ignored_and_the_master_keeps_working(tmp_path: Path) -> None:
    """What the vcan tests do with cansend: wrong lengths, unknown ids, a bogus boot-up, an SDO to a missing object."""
    rig = Rig(tmp_path)
    try:
        m = rig.master
        before = m.stats()
        rig.inject([
            (0x181, bytes(3)),  # FL TPDO1 3 bytes long
            (0x282, bytes(5)),  # FR TPDO2 5 bytes long
            (0x123, b"\xde\xad"),  # an id nobody uses
            (0x705, b"\x00"),  # boot-up of a node the master does not expect
            (0x701, b"\x00"),  # a bogus boot-up of FL, which stays OPERATIONAL
            (0x603, bytes.fromhex("40FFFF0000000000")),  # a third party's SDO read of a missing object of RL
        ])
        rig.wait_event("node-boot", "FL")
        ev = next(e for e in rig.events if e.kind.value == "node-boot" and e.wheel == "FL")
        assert ev.data["bogus"] is True
        time.sleep(0.3)
        st = m.stats()
        assert st.ingest.malformed_ids[0x181] == before.ingest.malformed_ids.get(0x181, 0) + 1
        assert st.ingest.malformed_ids[0x282] == 1
        assert st.ingest.unknown_ids[0x123] == 1 and st.ingest.unknown_ids[0x705] == 1
        assert st.ingest.errors == 0
        fl = m.node("FL")
        assert fl.bogus_boots == 1 and fl.boots == 0 and fl.configured and fl.alive
        # the SDO client of RL got the node's abort answer to someone else's request; its own requests still work
        assert m.sdo_read("RL", 0x1017, 0, "H") == 100
        # and the readings go on for every wheel, FL included
        r = m.reading()
        n = {w: r.wheels[w].samples for w in WHEELS}
        r2 = rig.wait_reading(lambda x: all(x.wheels[w].samples > n[w] + 10 for w in WHEELS), 5.0)
        assert all(lw.alive and "rebooting" not in lw.reasons for lw in r2.wheels.values())
        assert "node-lost" not in rig.kinds()
    finally:
        rig.close()


def test_the_master_shares_an_integrators_canopen_network(tmp_path: Path) -> None:
    ch = f"test-master-net-{id(tmp_path)}"
    sensor_bus = can.Bus(interface="virtual", channel=ch)
    network = canopen.Network(can.Bus(interface="virtual", channel=ch, receive_own_messages=True))
    network.connect()
    notifier = network.notifier
    try:
        with SimulatedSensors(sensor_bus, grade="navigation", state_dir=tmp_path):
            with AlignmentMaster(network=network, config=fast_config()) as master:
                assert network.notifier is notifier  # one Notifier per bus: the network's own is shared
                assert master.sync_mode == "observed"
                sets: list = []
                master.on_sample_set(sets.append)
                r = master._engine.wait_for(lambda r: all(lw.samples > 20 for lw in r.wheels.values()), 5.0)
                assert r.epoch > 20
                complete = [s for s in sets if set(s.samples) == set(WHEELS)]
                assert len(complete) > 10
                epochs = [s.epoch for s in sets]
                assert epochs == sorted(epochs) and len(set(epochs)) == len(epochs)  # one set per epoch, in order
                assert all(s.samples[w].epoch == s.epoch for s in complete for w in WHEELS)
            # closing the master leaves the integrator's network running
            assert network.notifier is notifier and network.bus is not None
            assert all(nid not in network for nid in (1, 2, 3, 4))
    finally:
        network.disconnect()
        sensor_bus.shutdown()


def test_bad_arguments_are_refused_before_anything_is_sent() -> None:
    with pytest.raises(ConfigError, match="exactly one"):
        AlignmentMaster()
    with pytest.raises(ConfigError, match="no bus"):
        AlignmentMaster(network=canopen.Network())
    with can.Bus(interface="virtual", channel="test-master-args") as bus:
        with pytest.raises(ConfigError, match="sync_mode"):
            AlignmentMaster(bus, sync_mode="guess")  # type: ignore[arg-type]
        m = AlignmentMaster(bus)
        with pytest.raises(ConfigError, match="start"):
            m.node("FL")
        with pytest.raises(ConfigError, match="fmt must be one of"):
            m.sdo_read("FL", 0x1000, 0, "x")
