"""The simulated wheel sensor over SDO: technician objects, calibration against the truth, world persistence."""

from __future__ import annotations

import os
import struct
from pathlib import Path

import can
import canopen
import numpy as np
import pytest

from toecan.calibration import estimate_z_axis, theorem1_z_axis
from toecan.geometry import angle_between_deg
from toecan.protocol import data_path
from toecan.simnode import SimulatedSensorNode, SimulatedSensors
from toecan.testing import wait_until
from toecan.testing.bus import BusConfig, FrameWatcher
from toecan.testing.fixtures import SimSensorsHandle

SIM_EDS = str(data_path("eds/toe_sensor_sim.eds"))


def remote(network: canopen.Network, node_id: int = 1) -> canopen.RemoteNode:
    node = network.add_node(node_id, SIM_EDS)
    node.sdo.RESPONSE_TIMEOUT = 2.0
    return node


def act(node: canopen.RemoteNode, code: int, angle: float = 0.0, duration_s: float = 0.3, wobble: float = 0.0) -> int:
    """Play the technician (0x5F00): parameters first, then the code; wait until the motion is over."""
    node.sdo[0x5F00][2].raw = angle
    node.sdo[0x5F00][3].raw = duration_s
    node.sdo[0x5F00][5].raw = wobble
    node.sdo[0x5F00][1].raw = code
    wait_until(lambda: node.sdo[0x5F00][4].raw != 1, "the motion to end")
    return node.sdo[0x5F00][4].raw


def capture(node: canopen.RemoteNode) -> int:
    node.sdo[0x2100][1].raw = 2
    wait_until(lambda: node.sdo[0x2100][2].raw != 1, "the capture")
    return node.sdo[0x2100][2].raw


def test_z_axis_calibration_by_sdo_only_finds_the_true_misalignment(sim_sensors, canopen_network) -> None:
    sims: SimSensorsHandle = sim_sensors("FL", grade="paper", seed=3)  # 0.01° white noise per Euler sample, no drift
    node = remote(canopen_network)
    node.sdo[0x2100][4].raw = 50  # 0.5 s per pose
    node.sdo[0x2100][1].raw = 1  # ZERO
    assert capture(node) == 2
    for turn in (45.0, -90.0, 180.0):  # poses at +45°, −45°, +135° from the start
        assert act(node, 2, turn) == 0
        assert capture(node) == 2
    assert node.sdo[0x2100][3].raw == 4
    poses = np.array([[node.sdo[0x2110 + i][s].raw * 1e-4 for s in (1, 2, 3)] for i in range(4)])
    assert [node.sdo[0x2110 + i][5].raw for i in range(4)] == [50] * 4
    assert np.all(np.array([node.sdo[0x2110 + i][4].raw for i in range(4)]) * 1e-4 < 0.03)  # ~0.01° per sample
    sigma_pose = max(node.sdo[0x2110 + i][4].raw * 1e-4 / np.sqrt(node.sdo[0x2110 + i][5].raw) for i in range(4))
    est = estimate_z_axis(poses, sigma_deg=sigma_pose)  # the sensor's own noise figure: std dev / √samples
    k_true = np.array([node.sdo[0x5F02][s].raw for s in (1, 2, 3)])
    assert sims.runner is not None
    np.testing.assert_allclose(k_true, sims.runner.sensor("FL").k_true, atol=1e-7)  # 0x5F02 is the truth (REAL32)
    assert node.sdo[0x5F02][7].raw > 0.1  # there is a misalignment to find
    error = float(angle_between_deg(est.k, k_true))
    # k's error is 2-D with 1σ per axis sigma_deg: beyond 3.5σ happens 0.2 % of the time.
    assert error < 3.5 * est.sigma_deg, (error, est.sigma_deg)
    assert est.sigma_deg < 0.01
    # Theorem 1 as published, from the first counter-clockwise and clockwise poses (ZERO made pose 0 ≈ G0).
    k1 = theorem1_z_axis(poses[1], poses[2])
    assert float(angle_between_deg(k1, k_true)) < 0.15


def test_world_state_survives_a_crash_and_the_gyro_restarts(sim_sensors, canopen_network) -> None:
    sims = sim_sensors("FR", seed=5, grade="paper")
    node = remote(canopen_network, 2)
    assert act(node, 2, 30.0) == 0
    wait_until(lambda: abs(node.sdo[0x2000][1].phys - 30.0) < 0.1, "yaw ≈ 30°")
    assert sims.runner is not None
    before = sims.runner.sensor("FR")
    R_SG = before.R_SG
    sims.kill()
    n_boot = 0
    with FrameWatcher(sims.bus_config, [0x702]) as watch:
        sims.restart()
        watch.wait_for(0x702)
        n_boot = len(watch.frames(0x702))
    after = sims.runner.sensor("FR")
    assert after is not before and n_boot >= 1
    np.testing.assert_array_equal(after.R_SG, R_SG)  # the same unit
    assert after.place.heading_deg == 30.0 and after.heading_deg == pytest.approx(30.0, abs=1e-9)  # where it was left
    wait_until(lambda: abs(node.sdo[0x2000][1].phys) < 0.05, "yaw ≈ 0 (new G0)")
    assert node.sdo[0x5F00][6].raw == 1  # on the platform


def test_steering_sweep_actions_move_both_front_wheels(sim_sensors, canopen_network) -> None:
    """Action 13 steers the wheel named in 0x5F06 sub5; the other front wheel follows (Ackermann);
    14/15 lock and unlock the head; 0x5F07 reads the truth; the 0x5F06 defaults come from the vehicle."""
    sim_sensors("FL,FR,RL", seed=5)
    fl, fr, rl = remote(canopen_network, 1), remote(canopen_network, 2), remote(canopen_network, 3)
    assert [fl.sdo[0x5F06][s].raw for s in (1, 2, 3)] == pytest.approx([5.9, 12.8, 1.49], abs=1e-6)  # demo
    assert fl.sdo[0x5F06][5].raw == 1 and rl.sdo[0x5F06][1].raw == 0.0
    assert act(fl, 13, 10.0) == 0x80  # not on a wheel yet
    for node in (fl, fr, rl):
        assert act(node, 4) == 0
    assert act(fl, 14) == 0 and fl.sdo[0x5F07][3].raw == 1 and fr.sdo[0x5F07][3].raw == 0
    for node in (fl, fr):
        assert act(node, 13, 20.0) == 0  # "turn until the left wheel is at 20° out"
    assert fl.sdo[0x5F07][1].raw == pytest.approx(20.0, abs=1e-5)
    assert fr.sdo[0x5F07][1].raw == pytest.approx(18.51, abs=1e-4)  # the outer wheel, toe-out on turns 1.49°
    assert fl.sdo[0x5F07][2].raw > 20.0  # the knuckle turns further about the tilted axis
    assert act(rl, 13, 10.0) == 0x80  # a rear wheel does not steer
    assert act(fl, 13, 60.0) == 0x81  # beyond the simulator's ±45°
    fr.sdo[0x5F06][5].raw = 2
    assert act(fr, 13, -10.0) == 0 and fr.sdo[0x5F07][1].raw == pytest.approx(-10.0, abs=1e-5)
    assert act(fl, 15) == 0 and fl.sdo[0x5F07][3].raw == 0


def test_technician_actions_placements_and_their_errors(sim_sensors, canopen_network) -> None:
    sims = sim_sensors("RL", seed=2)
    node = remote(canopen_network, 3)
    assert node.sdo[0x5F00][6].raw == 1  # starts on the platform
    assert [node.sdo[0x5F01][s].raw for s in (1, 2, 3, 4)] == pytest.approx([3, 0.12, -1.10, 0.20], abs=1e-6)  # demo RL
    node.sdo[0x5F00][3].raw = 0.6
    node.sdo[0x5F00][1].raw = 3  # into the fixture
    assert node.sdo[0x5F00][4].raw == 1 and node.sdo[0x5F00][6].raw == 0  # moving, in the hand
    wait_until(lambda: node.sdo[0x5F00][4].raw == 0, "the transfer")
    assert node.sdo[0x5F00][6].raw == 2
    assert act(node, 2, 10.0) == 0x80  # no turning in the fixture
    assert act(node, 1, 15.0) == 0  # back on the platform, heading 15°
    assert sims.runner is not None and sims.runner.sensor("RL").place.heading_deg == 15.0  # type: ignore[union-attr]
    node.sdo[0x5F01][2].raw = 0.3  # the technician's truth for the mount
    assert act(node, 4) == 0 and node.sdo[0x5F00][6].raw == 3
    truth = sims.runner.sensor("RL").wheel_truth
    assert truth is not None and truth.wheel == "RL" and truth.toe_deg == pytest.approx(0.3, abs=1e-6)
    assert truth.camber_deg == pytest.approx(-1.1, abs=1e-6)
    assert act(node, 5, 180.0) == 0 and sims.runner.sensor("RL").wheel_truth.alpha_deg == pytest.approx(180.0)  # type: ignore[union-attr]
    assert act(node, 2, 10.0) == 0x80  # no turning on a wheel
    assert act(node, 6, -1.0) == 0x81  # a bump of negative size
    assert act(node, 6, 0.05, duration_s=0.1) == 0  # a proper one
    assert act(node, 10) == 0x80  # no tipping over onto a face on a wheel (the intrinsic calibration's faces)
    for code in (11, 0x11, 99):  # a code within the range but not an action (yet), two beyond it
        with pytest.raises(canopen.SdoAbortedError) as info:
            node.sdo[0x5F00][1].raw = code
        assert info.value.code == 0x06090030
    assert act(node, 16, 0.05, duration_s=0.2) == 0  # adjust the toe (a tie-rod turn)
    assert node.sdo[0x5F08][1].raw == pytest.approx(0.35, abs=1e-6) and node.sdo[0x5F08][2].raw == pytest.approx(0.05)
    with pytest.raises(canopen.SdoAbortedError) as info:
        node.sdo[0x5F00][3].raw = 61.0
    assert info.value.code == 0x06090030
    with pytest.raises(canopen.SdoAbortedError) as info:
        node.sdo[0x5F02][1].raw = 0.0
    assert info.value.code == 0x06010002
    assert node.sdo[0x5F00][1].raw == 16  # reads the last action


def test_injected_fault_and_power_cycle(sim_sensors, canopen_network, can_bus_config: BusConfig) -> None:
    sim_sensors("FL", grade="paper", seed=1)
    node = remote(canopen_network)
    with FrameWatcher(can_bus_config, [0x81, 0x701]) as watch:
        assert act(node, 7) == 0
        watch.wait_for(0x81)
        assert struct.unpack("<HB", bytes(watch.frames(0x81)[0].data[:3])) == (0x5000, 0x01)
        assert node.sdo[0x2002].raw & 0x08 and node.sdo[0x1001].raw == 0x01
        assert act(node, 8) == 0
        wait_until(lambda: len(watch.frames(0x81)) >= 2, "the EMCY reset")
        assert bytes(watch.frames(0x81)[1].data[:3]) == b"\x00\x00\x00"
        # A stored calibration, a pose and a turn; then the power cycle.
        for sub, v in zip(range(1, 8), (0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.01)):
            node.sdo[0x2200][sub].raw = v
        node.sdo[0x2200][8].raw = 1
        node.sdo[0x2100][4].raw = 20
        node.sdo[0x1010][1].raw = 0x65766173
        assert capture(node) == 2
        assert act(node, 2, 20.0) == 0
        wait_until(lambda: abs(node.sdo[0x2000][1].phys - 20.0) < 0.1, "yaw ≈ 20°")
        boots = len([m for m in watch.frames(0x701) if m.data[0] == 0])
        node.sdo[0x5F00][1].raw = 9  # answered before the reboot
        wait_until(lambda: len([m for m in watch.frames(0x701) if m.data[0] == 0]) > boots, "the boot-up")
    assert abs(node.sdo[0x2000][1].phys) < 0.05  # new G0 at the new heading
    assert node.sdo[0x2100][3].raw == 0 and node.sdo[0x2100][4].raw == 20  # poses gone, stored settings back
    assert node.sdo[0x2200][8].raw == 1 and node.sdo[0x2002].raw & 0x02  # calibration restored from NVM


def test_a_bump_during_a_capture_ends_in_0x81(sim_sensors, canopen_network) -> None:
    sim_sensors("FL", grade="paper", seed=4)
    node = remote(canopen_network)
    node.sdo[0x2100][4].raw = 50
    node.sdo[0x2100][1].raw = 2
    act(node, 6, 0.1, duration_s=0.2)
    wait_until(lambda: node.sdo[0x2100][2].raw != 1, "the capture")
    assert node.sdo[0x2100][2].raw == 0x81 and node.sdo[0x2100][3].raw == 0
    assert capture(node) == 2  # still again afterwards


def test_the_unit_comes_from_seed_and_node_id(tmp_path: Path) -> None:
    a = SimulatedSensorNode(1, "FL", seed=7)
    b = SimulatedSensorNode(1, "FL", seed=7)
    c = SimulatedSensorNode(2, "FR", seed=7)
    d = SimulatedSensorNode(1, "FL", seed=8, misalignment_deg=0.0)
    np.testing.assert_array_equal(a.sensor.R_SG, b.sensor.R_SG)
    assert float(angle_between_deg(a.sensor.k_true, c.sensor.k_true)) > 1e-3
    np.testing.assert_allclose(d.sensor.R_SG, np.eye(3), atol=1e-12)
    e = SimulatedSensorNode(4, "RR", state_dir=tmp_path, grade="industrial")
    assert (tmp_path / "node-4.world.json").exists() and e.sensor.grade.name == "industrial"
    with pytest.raises(ValueError, match="unknown wheel"):
        SimulatedSensorNode(1, "XX")
    with pytest.raises(ValueError, match="unknown IMU grade"):
        SimulatedSensorNode(1, "FL", grade="toy")


def test_runner_options_and_a_borrowed_bus(can_bus_config: BusConfig) -> None:
    with pytest.raises(ValueError, match="distinct"):
        SimulatedSensors(wheels="FL,FR", node_ids=[5, 5])
    with pytest.raises(ValueError, match="unknown wheel"):
        SimulatedSensors(wheels="FL,XY")
    with pytest.raises(ValueError, match="2 node ids for 1 wheels"):
        SimulatedSensors(wheels="RR", node_ids=[1, 2])
    with pytest.raises(ValueError, match="1..127"):
        SimulatedSensors(wheels="RR", node_ids={"RR": 200})
    with pytest.raises(ValueError, match="unknown IMU grade"):
        SimulatedSensors(grade="toy")
    bus = can_bus_config.open()
    try:
        with FrameWatcher(can_bus_config, [0x705, 0x709]) as watch:
            with SimulatedSensors(bus, wheels=["RR", "FL"], node_ids={"RR": 5, "FL": 9}) as sims:
                assert sims.describe() == f"2 sensors up on {sims.bus_label} (RR=5 FL=9)"
                assert sims["FL"].id == 9 and sims["FL"].wheel == "FL"
                watch.wait_for(0x705)
                watch.wait_for(0x709)
                # a 29-bit frame with the value of the NMT COB-ID is another protocol's: not obeyed. Frames are
                # taken in order, so once the 11-bit start after it shows, the 29-bit stop has been seen
                other = can_bus_config.open()  # another node on the bus (a bus does not hear its own frames)
                try:
                    other.send(can.Message(arbitration_id=0x000, data=b"\x02\x00", is_extended_id=True))  # stop all
                    other.send(can.Message(arbitration_id=0x000, data=b"\x01\x05", is_extended_id=False))  # start RR
                    wait_until(lambda: sims["RR"].nmt_state == 0x05, "RR OPERATIONAL")
                    assert sims["FL"].nmt_state == 0x7F  # still PRE-OPERATIONAL, not STOPPED
                finally:
                    other.shutdown()
        bus.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))  # still ours, still open
    finally:
        bus.shutdown()


def test_a_power_cycle_publishes_no_sample_from_before_it() -> None:
    """The simulator keeps the samples up to an action for the node (``SimSource.act``); after a power cycle
    the node that would have read them is reset, so its first Euler set is of the new power-on (yaw ≈ 0),
    never the heading before it, even when samples were due and unread at the power cycle."""
    node = SimulatedSensorNode(1, "FL", grade="paper", seed=1, sample_thread=False)
    network = canopen.Network(can.Bus(interface="virtual", channel=f"paths-power-{os.getpid()}"))
    network.add_node(node)
    network.connect()
    clock = [0.0]
    node.source_time_s = lambda: clock[0]  # type: ignore[method-assign]
    od = node.object_dictionary

    def write(sub: int, value: float) -> None:
        node.set_data(0x5F00, sub, od[0x5F00][sub].encode_raw(value))

    def yaw_deg() -> float:
        return int.from_bytes(node.get_data(0x2000, 1), "little", signed=True) * 180.0 / 32768

    try:
        node.start()
        write(2, 20.0)
        write(3, 0.3)
        write(1, 2)  # turn by 20° in 0.3 s
        for _ in range(100):
            clock[0] += 0.01
            node.tick()
        assert abs(yaw_deg() - 20.0) < 0.1
        clock[0] += 0.05  # five samples due and not read yet (nobody asked: a loaded machine's Notifier)
        write(1, 9)  # power cycle (after the SDO answer: on the next tick, at the same time)
        node.tick()
        assert abs(yaw_deg()) < 0.05
    finally:
        node.stop()
        network.disconnect()
