"""The simulated wheel sensor as a separate ``toecan sim`` process on real SocketCAN (vcan).

The same flows as on the virtual bus, across processes and through the kernel
(heartbeat via the broadcast manager): SDO read of the whole object
dictionary, SYNC → TPDOs decoded with cantools (and seen by can-utils'
candump), a short z-axis calibration by SDO, the intrinsic procedure (0x2212)
by SDO with its NVM round trip, and persistence across a
``kill -9`` and a restart with the same state directory. Inside User-Mode
Linux frames are slow (~1,600/s), so one sensor and generous SDO timeouts.
"""

from __future__ import annotations

import re
import struct
import time
from functools import partial

import canopen
import cantools
import numpy as np
import pytest

from toecan import testing
from toecan.calibration import estimate_z_axis
from toecan.geometry import angle_between_deg
from toecan.protocol import data_path
from toecan.testing.bus import FrameWatcher
from toecan.testing.processes import ProcessGroup

pytestmark = pytest.mark.vcan

SENSOR_EDS = str(data_path("eds/toe_sensor.eds"))
SIM_EDS = str(data_path("eds/toe_sensor_sim.eds"))
DBC = cantools.database.load_file(str(data_path("dbc/toecan.dbc")))


wait_until = partial(testing.wait_until, timeout_s=20.0, poll_s=0.05)  # this file's default


def client_node(network: canopen.Network, eds: str = SIM_EDS, node_id: int = 1) -> canopen.RemoteNode:
    node = network.add_node(node_id, eds)
    node.sdo.RESPONSE_TIMEOUT = 3.0
    return node


def act(node: canopen.RemoteNode, code: int, angle: float = 0.0, duration_s: float = 0.3) -> int:
    node.sdo[0x5F00][2].raw = angle
    node.sdo[0x5F00][3].raw = duration_s
    node.sdo[0x5F00][1].raw = code
    wait_until(lambda: node.sdo[0x5F00][4].raw != 1, "the motion to end")
    return node.sdo[0x5F00][4].raw


def capture(node: canopen.RemoteNode) -> int:
    node.sdo[0x2100][1].raw = 2
    wait_until(lambda: node.sdo[0x2100][2].raw != 1, "the capture")
    return node.sdo[0x2100][2].raw


def test_sdo_reads_the_whole_dictionary_of_a_sim_process(vcan_channel: str, sim_sensors, canopen_network) -> None:
    sims = sim_sensors("FL", seed=4, grade="industrial")
    assert sims.process is not None and re.search(rf"1 sensor up on socketcan:{vcan_channel} \(FL=1\)", sims.process.output)
    node = client_node(canopen_network, SENSOR_EDS)
    dynamic = {(0x2000, 1), (0x2000, 2), (0x2000, 3), (0x2001, 1), (0x2001, 2), (0x2001, 3), (0x2002, 0), (0x1018, 4)}
    read = 0
    for obj in node.object_dictionary.values():
        variables = [obj] if isinstance(obj, canopen.objectdictionary.ODVariable) else list(obj.values())
        for var in variables:
            if not var.readable:
                continue
            sdo = node.sdo[var.index] if isinstance(obj, canopen.objectdictionary.ODVariable) else node.sdo[var.index][var.subindex]
            value = sdo.raw
            read += 1
            if (var.index, var.subindex) not in dynamic:
                assert value == var.default, f"0x{var.index:04X} sub{var.subindex}"
    assert read > 100
    assert node.sdo[0x1018][4].raw == 4 * 1000 + 1  # the simulated serial number: seed·1000 + node id
    accel = [node.sdo[0x2001][s].phys for s in (1, 2, 3)]
    assert abs(np.linalg.norm(accel) - 1.0) < 0.05  # at rest on the platform: 1 g
    with pytest.raises(canopen.SdoAbortedError) as info:
        node.sdo.upload(0x3000, 0)
    assert info.value.code == 0x06020000
    assert node.sdo[0x1000].raw == 0  # still serving


def test_sync_tpdos_decode_with_cantools_and_candump_sees_them(
    vcan_channel: str, sim_sensors, canopen_network, can_utils, can_processes: ProcessGroup
) -> None:
    sim_sensors("FL", grade="ideal", seed=1)  # no noise: the values hold still between SYNC and SDO read
    node = client_node(canopen_network, SENSOR_EDS)
    candump = can_processes.start([can_utils.candump, "-L", f"{vcan_channel},181:7FF,281:7FF"], name="candump")
    frames: dict[int, list[bytes]] = {0x181: [], 0x281: []}
    for cob in frames:
        canopen_network.subscribe(cob, lambda can_id, data, ts: frames[can_id].append(bytes(data)))
    node.nmt.state = "OPERATIONAL"
    time.sleep(0.2)
    for i in range(5):
        canopen_network.sync.transmit()
        wait_until(lambda: len(frames[0x181]) > i and len(frames[0x281]) > i, "the TPDOs of a SYNC")
    counters = [DBC.decode_message(0x181, f)["Counter"] for f in frames[0x181]]
    assert counters == [1, 2, 3, 4, 5] and [DBC.decode_message(0x281, f)["Counter"] for f in frames[0x281]] == counters
    raw = DBC.decode_message(0x181, frames[0x181][-1], scaling=False)
    assert [raw["Yaw"], raw["Pitch"], raw["Roll"]] == [node.sdo[0x2000][s].raw for s in (1, 2, 3)]
    accel = DBC.decode_message(0x281, frames[0x281][-1])
    assert [accel["AccelX"], accel["AccelY"], accel["AccelZ"]] == pytest.approx([node.sdo[0x2001][s].phys for s in (1, 2, 3)])
    assert node.sdo[0x2003].raw == 5
    wait_until(lambda: len([ln for ln in candump.lines if "#" in ln]) >= 10, "candump's lines")
    logged = [ln.split()[2] for ln in candump.lines if "#" in ln]
    assert {line.split("#")[0] for line in logged} == {"181", "281"}
    assert bytes.fromhex(logged[0].split("#")[1]) in frames[0x181] + frames[0x281]


def test_short_calibration_by_sdo_across_processes(sim_sensors, canopen_network) -> None:
    sim_sensors("FL", grade="paper", seed=6)
    node = client_node(canopen_network)
    node.sdo[0x2100][4].raw = 30
    node.sdo[0x2100][1].raw = 1
    assert capture(node) == 2
    for turn in (60.0, -120.0):
        assert act(node, 2, turn) == 0
        assert capture(node) == 2
    poses = [[node.sdo[0x2110 + i][s].raw * 1e-4 for s in (1, 2, 3)] for i in range(3)]
    # The noise of an averaged pose from the sensor's own figures: std dev / √samples (3 poses are too few to estimate it).
    sigma_pose = max(node.sdo[0x2110 + i][4].raw * 1e-4 / np.sqrt(node.sdo[0x2110 + i][5].raw) for i in range(3))
    est = estimate_z_axis(poses, sigma_deg=sigma_pose)
    k_true = [node.sdo[0x5F02][s].raw for s in (1, 2, 3)]
    assert float(angle_between_deg(est.k, k_true)) < 3.5 * est.sigma_deg


def test_stored_calibration_and_the_world_survive_kill_9(sim_sensors, canopen_network, can_bus_config) -> None:
    sims = sim_sensors("FR", grade="paper", seed=2)
    node = client_node(canopen_network, node_id=2)
    values = (0.01, -0.02, 0.99975, 0.99995, 0.0, -0.01, 0.02)
    k = np.array(values[:3]) / np.linalg.norm(values[:3])
    x = np.array([1.0, 0.0, -k[0] / k[2]])
    x /= np.linalg.norm(x)
    for sub, v in zip(range(1, 8), (*k, *x, 0.02)):
        node.sdo[0x2200][sub].raw = float(v)
    node.sdo[0x2200][8].raw = 1
    node.sdo[0x1010][1].raw = 0x65766173
    stored = [node.sdo[0x2200][s].raw for s in range(1, 8)]
    assert act(node, 2, 25.0) == 0
    sims.kill()  # SIGKILL: no clean shutdown
    assert sims.process is not None and sims.process.returncode == -9
    with FrameWatcher(can_bus_config, [0x702, 0x82]) as watch:
        sims.restart()
        watch.wait_for(0x702, timeout_s=30)
        assert bytes(watch.wait_for(0x702).data) == b"\x00"  # boot-up
        # then the producer heartbeat (0x1017 = 100 ms, sent by the kernel's broadcast manager), PRE-OPERATIONAL
        wait_until(lambda: len(watch.frames(0x702)) >= 4, "heartbeats")
        assert {bytes(m.data) for m in watch.frames(0x702)[1:]} == {b"\x7f"}
    assert [node.sdo[0x2200][s].raw for s in range(1, 8)] == stored
    assert node.sdo[0x2200][8].raw == 1 and node.sdo[0x2002].raw & 0x02
    assert node.sdo[0x1001].raw == 0  # the state file was intact
    assert node.sdo[0x5F00][6].raw == 1  # still on the platform …
    wait_until(lambda: abs(node.sdo[0x2000][1].phys) < 0.1, "yaw ≈ 0: a new G0 where it was left")
    assert struct.unpack("<f", node.sdo.upload(0x5F02, 7))[0] > 0.1  # … the same misaligned unit


def test_intrinsic_procedure_by_sdo_across_processes_and_its_nvm_round_trip(sim_sensors, canopen_network) -> None:
    """0x2212 driven by SDO through the kernel: the quick faces procedure (TIP = action 10 onto 0x5F04), the
    fit on the node, 0x2210/0x2211 written and stored, and back after a power cycle."""
    from toecan.intrinsic import faces_procedure

    sim_sensors("FL", grade="industrial", seed=8)
    node = client_node(canopen_network)
    node.sdo[0x2212][4].raw = 30  # 0.3 s per pose at 100 Hz

    def pose() -> int:
        node.sdo[0x2212][1].raw = 2
        wait_until(lambda: node.sdo[0x2212][2].raw != 2, "the pose")
        return node.sdo[0x2212][2].raw

    node.sdo[0x2212][1].raw = 1  # START
    assert pose() == 1
    for kind, arg in faces_procedure(90.0)[0]:
        if kind == "turn":
            assert act(node, 2, float(arg)) == 0
        else:
            for sub, v in zip((1, 2, 3), arg):
                node.sdo[0x5F04][sub].raw = float(v)
            assert act(node, 10) == 0
        assert pose() == 1
    assert node.sdo[0x2212][3].raw == 17 and node.sdo[0x2212][7].raw == 4 and node.sdo[0x2212][6].raw > 0.2
    node.nmt.state = "OPERATIONAL"
    time.sleep(0.3)
    with pytest.raises(canopen.SdoAbortedError) as info:
        node.sdo[0x2212][1].raw = 3  # FIT changes 0x2210: PRE-OPERATIONAL only
    assert info.value.code == 0x08000022
    node.nmt.state = "PRE-OPERATIONAL"
    time.sleep(0.3)
    node.sdo[0x2212][11].raw = 20261222
    node.sdo[0x2212][1].raw = 3
    wait_until(lambda: node.sdo[0x2212][2].raw != 3, "the fit", timeout_s=120.0)
    assert node.sdo[0x2212][2].raw == 4 and 0.3 < node.sdo[0x2212][8].raw < 3.0
    values = [node.sdo[0x2210][s].raw for s in range(1, 19)]
    sigmas = [node.sdo[0x2211][s].raw for s in range(1, 19)]
    assert node.sdo[0x2210][20].raw == 1 and node.sdo[0x2210][19].raw == 20261222
    assert max(abs(v - i) for v, i in zip(values, [1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 1, 1, 0, 0, 0])) < 0.01
    assert all(0 < s < 1e-3 for s in sigmas)
    node.sdo[0x1010][1].raw = 0x65766173
    node.sdo[0x5F00][1].raw = 9  # power cycle (answered before the reboot): the node boots from its NVM

    def rebooted() -> bool:
        try:  # the fit's state (4, done) is gone after a reset: 0 idle
            return node.sdo[0x2212][2].raw == 0 and node.sdo[0x2210][20].raw == 1
        except (canopen.SdoCommunicationError, canopen.SdoAbortedError):  # a request lost in the reboot
            return False

    wait_until(rebooted, "the reboot", timeout_s=60.0)  # a hang guard: under load inside UML it once took > 20 s
    assert [node.sdo[0x2210][s].raw for s in range(1, 19)] == values
    assert [node.sdo[0x2211][s].raw for s in range(1, 19)] == sigmas
