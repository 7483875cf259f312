"""The wheel-sensor node as a CiA 301 device, fed by a scripted sample source, on python-can's virtual bus.

The client side is what a third-party master has: a canopen RemoteNode built
from eds/toe_sensor.eds, cantools with dbc/toecan.dbc, and raw frames.
Expected numbers are worked out by hand in the comments (INTEGER16 Euler:
180/32768 ° per LSB, acceleration 16/32768 g per LSB).
"""

from __future__ import annotations

import math
import struct
import time
from functools import partial
from pathlib import Path
from typing import Callable, Iterator

import can
import canopen
import cantools
import numpy as np
import pytest

from toecan import testing
from toecan.node import WheelSensorNode
from toecan.testing.bus import BusConfig, FrameWatcher

ROOT = Path(__file__).resolve().parent.parent
SENSOR_EDS = str(ROOT / "eds" / "toe_sensor.eds")
DBC = cantools.database.load_file(str(ROOT / "dbc" / "toecan.dbc"))

EulerFn = Callable[[int], tuple[float, float, float]]


class ScriptedSource:
    """Samples on the 100 Hz grid with values from the test: constant, or a function of the sample number k."""

    rate_hz = 100.0

    def __init__(self, euler: tuple[float, float, float] | EulerFn = (10.0, 1.0, -2.0),
                 accel: tuple[float, float, float] = (0.1, -0.2, 0.98)) -> None:
        self.euler = euler
        self.accel = accel
        self.fault = False
        self.silent = False  # a driver that stopped delivering
        self.broken = False  # a driver that raises
        self.closed = False
        self._k = 1

    def read_until(self, t_s: float) -> object:
        if self.broken:
            raise OSError("I2C bus hung")
        k_last = int(math.floor(t_s * self.rate_hz + 1e-9))
        ks = np.arange(self._k, k_last + 1)
        self._k = max(self._k, k_last + 1)
        if self.silent:
            ks = ks[:0]
        n = len(ks)
        fn = self.euler if callable(self.euler) else (lambda k, e=self.euler: e)
        euler = np.array([fn(int(k)) for k in ks], dtype=float).reshape(n, 3)
        block = type("Block", (), {})()
        block.t_s = ks / self.rate_hz
        block.euler_deg = euler
        block.accel_g = np.tile(np.asarray(self.accel, dtype=float), (n, 1))
        block.fault = np.full(n, self.fault)
        return block

    def close(self) -> None:
        self.closed = True


wait_until = partial(testing.wait_until, timeout_s=5.0, poll_s=0.01)  # this file's default


class Rig:
    """A node on its own Bus object, a client Network + RemoteNode on another, a frame watcher on a third."""

    def __init__(self, config: BusConfig, state_dir: Path) -> None:
        self.config = config
        self.state_dir = state_dir
        self.watch = FrameWatcher(config)
        self.server = canopen.Network(config.open())
        self.client = canopen.Network(config.open())
        for net in (self.server, self.client):
            net.NOTIFIER_CYCLE = 0.1  # the Notifier's receive timeout: how long disconnect() waits
            net.connect()
        self.remote = self.client.add_node(1, SENSOR_EDS)
        self.remote.sdo.RESPONSE_TIMEOUT = 2.0  # canopen's 0.3 s is shorter than a loaded machine's stalls
        self.node: WheelSensorNode | None = None
        self.source: ScriptedSource | None = None

    def start(self, source: ScriptedSource | None = None, *, serial_number: int = 0x1234) -> WheelSensorNode:
        if self.node is not None:
            self.node.stop()
            del self.server[self.node.id]
        self.source = source or ScriptedSource()
        self.node = WheelSensorNode(1, self.source, state_dir=self.state_dir, serial_number=serial_number)
        n_boot = len(self.watch.frames(0x701))
        self.node.start(self.server)
        wait_until(lambda: len([m for m in self.watch.frames(0x701)[n_boot:] if bytes(m.data) == b"\x00"]) >= 1, "boot-up")
        wait_until(lambda: self.node is not None and self.node._have_sample, "the first sample")
        return self.node

    def read(self, index: int, sub: int = 0) -> int | float | str:
        obj = self.remote.object_dictionary[index]
        if isinstance(obj, canopen.objectdictionary.ODVariable):
            return self.remote.sdo[index].raw
        return self.remote.sdo[index][sub].raw

    def write(self, index: int, sub: int, value: int | float) -> None:
        obj = self.remote.object_dictionary[index]
        if isinstance(obj, canopen.objectdictionary.ODVariable):
            self.remote.sdo[index].raw = value
        else:
            self.remote.sdo[index][sub].raw = value

    def abort_code(self, fn: Callable[[], object]) -> int:
        with pytest.raises(canopen.SdoAbortedError) as info:
            fn()
        return info.value.code

    def nmt(self, command: int) -> None:
        self.client.send_message(0, bytes([command, 1]))

    def sync_and_collect(self, n: int = 1, ids: tuple[int, ...] = (0x181, 0x281)) -> list[list[can.Message]]:
        """Send n SYNCs (one at a time, waiting for the PDOs of each) and return the frames per SYNC."""
        out = []
        for _ in range(n):
            before = {i: len(self.watch.frames(i)) for i in ids}
            self.client.sync.transmit()
            wait_until(lambda: all(len(self.watch.frames(i)) > before[i] for i in ids), f"TPDOs {ids}")
            out.append([self.watch.frames(i)[before[i]] for i in ids])
        return out

    def close(self) -> None:
        if self.node is not None:
            self.node.stop()
        self.client.disconnect()
        self.server.disconnect()
        self.watch.close()


@pytest.fixture
def rig(can_bus_config: BusConfig, tmp_path: Path) -> Iterator[Rig]:
    r = Rig(can_bus_config, tmp_path)
    try:
        yield r
    finally:
        r.close()


def heartbeat_states(rig: Rig, after: int = 0) -> list[int]:
    return [m.data[0] for m in rig.watch.frames(0x701)[after:]]


# ------------------------------------------------------------------ the OD by SDO
def test_every_object_reads_its_documented_value(rig: Rig) -> None:
    rig.start(ScriptedSource((10.0, 1.0, -2.0), (0.1, -0.2, 0.98)), serial_number=0x1234)
    wait_until(lambda: rig.read(0x2002) & 0x01, "the stationary bit")  # 0.5 s window of a still sensor
    dynamic = {
        (0x2000, 1): 1820,  # 10° · 32768/180 = 1820.4
        (0x2000, 2): 182,  # 1° → 182.04
        (0x2000, 3): -364,  # −2° → −364.09
        (0x2001, 1): 205,  # 0.1 g · 2048 = 204.8
        (0x2001, 2): -410,  # −0.2 g → −409.6
        (0x2001, 3): 2007,  # 0.98 g → 2007.04
        (0x2002, 0): 0x01,  # stationary; no calibration, no capture, no fault, not saturated
        (0x2003, 0): 0,  # nothing transmitted yet
        (0x1018, 4): 0x1234,  # the serial number given to the node
    }
    od = rig.remote.object_dictionary
    checked = 0
    for obj in od.values():
        variables = [obj] if isinstance(obj, canopen.objectdictionary.ODVariable) else list(obj.values())
        for var in variables:
            if not var.readable:
                continue
            key = (var.index, var.subindex)
            value = rig.read(var.index, var.subindex)
            expected = dynamic.get(key, var.value if var.value is not None else var.default)
            if var.data_type == canopen.objectdictionary.REAL32:
                assert value == pytest.approx(expected, abs=0), key
            else:
                assert value == expected, f"0x{var.index:04X} sub{var.subindex}: {value!r} != {expected!r}"
            checked += 1
    assert checked > 100  # the whole dictionary: 0x1000..0x1A01 and 0x2000..0x2200
    assert rig.read(0x1014) == 0x81 and rig.read(0x1200, 1) == 0x601 and rig.read(0x1800, 1) == 0x181


def test_bad_sdo_requests_get_their_abort_codes_and_the_node_keeps_serving(rig: Rig) -> None:
    rig.start()
    sdo = rig.remote.sdo
    assert rig.abort_code(lambda: sdo.upload(0x3000, 0)) == 0x06020000  # no such object
    assert rig.abort_code(lambda: sdo.download(0x3000, 0, b"\x01")) == 0x06020000
    assert rig.abort_code(lambda: sdo.upload(0x2000, 9)) == 0x06090011  # no such sub-index
    assert rig.abort_code(lambda: sdo.download(0x2100, 1, b"\x01\x00")) == 0x06070010  # U8 written with 2 bytes
    assert rig.abort_code(lambda: sdo.download(0x2200, 1, b"\x00\x00")) == 0x06070010  # REAL32 with 2 bytes
    assert rig.abort_code(lambda: sdo.download(0x2000, 1, b"\x00\x00")) == 0x06010002  # read-only
    assert rig.abort_code(lambda: sdo.download(0x1A00, 1, struct.pack("<I", 0x20000110))) == 0x06010002  # static mapping
    assert rig.abort_code(lambda: sdo.download(0x1008, 0, b"x")) == 0x06010002  # const string
    assert rig.abort_code(lambda: rig.write(0x2100, 1, 7)) == 0x06090030  # command 7 does not exist
    assert rig.abort_code(lambda: rig.write(0x2100, 4, 5)) == 0x06090030  # samples per capture 10..6000
    assert rig.abort_code(lambda: rig.write(0x2100, 5, 0)) == 0x06090030  # stationarity limit 0.010..10.000°
    assert rig.abort_code(lambda: rig.write(0x1800, 2, 0)) == 0x06090030  # transmission type 1..240 only
    assert rig.abort_code(lambda: rig.write(0x1800, 2, 241)) == 0x06090030
    assert rig.abort_code(lambda: rig.write(0x1801, 2, 255)) == 0x06090030
    assert rig.abort_code(lambda: rig.write(0x1003, 0, 3)) == 0x06090030  # only 0 (clear) may be written
    assert rig.abort_code(lambda: rig.write(0x1005, 0, 0x40000080)) == 0x06090030  # it does not produce SYNC
    assert rig.abort_code(lambda: rig.write(0x1010, 1, 0x12345678)) == 0x08000020  # wrong "save" signature
    assert rig.abort_code(lambda: rig.write(0x1011, 1, 0x65766173)) == 0x08000020  # "save" is not "load"
    # Malformed frames: an SDO request must be 8 bytes; the answer is an abort "bad command".
    answers = lambda: [bytes(m.data) for m in rig.watch.frames(0x581)]  # noqa: E731
    rig.client.send_message(0x601, b"\x40\x00\x10")
    short = b"\x80\x00\x10\x00" + struct.pack("<I", 0x05040001)
    wait_until(lambda: short in answers(), "an answer to the short SDO frame")
    rig.client.send_message(0x601, b"")
    empty = b"\x80\x00\x00\x00" + struct.pack("<I", 0x05040001)
    wait_until(lambda: empty in answers(), "an answer to the empty SDO frame")
    while not sdo.responses.empty():  # those answers also reached the client's queue: not for its next request
        sdo.responses.get_nowait()
    assert rig.read(0x1000) == 0 and rig.read(0x1008) == "toecan wheel sensor"  # still serving
    assert rig.node is not None and rig.node.running


# --------------------------------------------------------------------------- NMT
def test_boot_up_heartbeat_and_nmt_states(rig: Rig) -> None:
    node = rig.start()
    assert bytes(rig.watch.frames(0x701)[0].data) == b"\x00"  # boot-up first
    wait_until(lambda: 0x7F in heartbeat_states(rig), "a PRE-OPERATIONAL heartbeat")
    assert rig.read(0x1017) == 100  # ms, the EDS default
    rig.write(0x1017, 0, 20)
    n = len(rig.watch.frames(0x701))
    wait_until(lambda: len(rig.watch.frames(0x701)) >= n + 5, "heartbeats at the new period")
    for command, state in ((0x01, 0x05), (0x02, 0x04), (0x80, 0x7F), (0x01, 0x05)):
        n = len(rig.watch.frames(0x701))
        rig.nmt(command)
        # heartbeats already on their way may carry the old state (20 ms period, a loaded machine)
        wait_until(lambda: heartbeat_states(rig, n)[-1:] == [state], f"a heartbeat with state {state:#04x}")
        m = len(rig.watch.frames(0x701))
        wait_until(lambda: len(rig.watch.frames(0x701)) >= m + 2, "heartbeats")
        assert set(heartbeat_states(rig, m)) == {state}  # and it stays
        assert node.nmt_state == state and node.nmt.state == node.nmt_state.canopen_name
    rig.write(0x1017, 0, 0)  # heartbeat off
    time.sleep(0.3)  # one may have been on its way
    n = len(rig.watch.frames(0x701))
    time.sleep(0.2)
    assert len(rig.watch.frames(0x701)) == n


def test_stopped_node_answers_no_sdo_and_sends_no_pdo(rig: Rig) -> None:
    rig.start()
    rig.nmt(0x01)
    rig.sync_and_collect(1)
    rig.nmt(0x02)
    wait_until(lambda: rig.node is not None and rig.node.nmt_state == 0x04, "STOPPED")
    n = len(rig.watch.frames(0x181))
    rig.client.sync.transmit()
    with pytest.raises(canopen.SdoCommunicationError):
        rig.read(0x1000)
    assert len(rig.watch.frames(0x181)) == n
    rig.nmt(0x80)
    assert rig.read(0x1000) == 0  # PRE-OPERATIONAL serves SDO again
    rig.client.sync.transmit()
    time.sleep(0.1)
    assert len(rig.watch.frames(0x181)) == n  # but no PDOs


def test_reset_node_restores_power_on_values_and_reset_communication_keeps_the_application(rig: Rig) -> None:
    node = rig.start(ScriptedSource((30.0, 0.0, 0.0)))
    rig.write(0x2100, 4, 10)
    rig.write(0x2100, 1, 2)  # CAPTURE
    wait_until(lambda: rig.read(0x2100, 2) == 2, "the capture")
    rig.write(0x1017, 0, 40)
    rig.write(0x2100, 1, 1)  # ZERO: yaw now reads 0
    assert rig.read(0x2000, 1) == 0
    rig.write(0x2100, 1, 2)
    wait_until(lambda: rig.read(0x2100, 2) == 2, "the capture")
    # Reset communication: 0x1017 back to its default, the pose table and the ZERO stay.
    n = len(rig.watch.frames(0x701))
    rig.nmt(0x82)
    wait_until(lambda: b"\x00" in [bytes(m.data) for m in rig.watch.frames(0x701)[n:]], "boot-up after reset communication")
    assert node.nmt_state == 0x7F
    assert rig.read(0x1017) == 100 and rig.read(0x2100, 4) == 10 and rig.read(0x2100, 3) == 1
    assert rig.read(0x2000, 1) == 0
    # Reset node: everything to power-on values (nothing was stored).
    rig.nmt(0x01)
    n = len(rig.watch.frames(0x701))
    rig.nmt(0x81)
    wait_until(lambda: b"\x00" in [bytes(m.data) for m in rig.watch.frames(0x701)[n:]], "boot-up after reset node")
    assert node.nmt_state == 0x7F  # PRE-OPERATIONAL after boot
    assert rig.read(0x2100, 4) == 200 and rig.read(0x2100, 3) == 0 and rig.read(0x2100, 2) == 0
    wait_until(lambda: rig.read(0x2000, 1) == 5461, "the IMU's own G0 again")  # 30° → 5461.3
    states = heartbeat_states(rig, n)  # may start with an OPERATIONAL heartbeat sent just before the reset
    boot = states.index(0x00)
    assert states[boot + 1:] and set(states[boot + 1:]) == {0x7F}


# ------------------------------------------------------------------ SYNC → TPDOs
def test_tpdos_on_sync_decode_with_cantools_to_the_sdo_values(rig: Rig) -> None:
    rig.start(ScriptedSource((-170.0, -45.0, 179.99), (0.0, 0.5, -1.0)))
    rig.nmt(0x01)
    sets = rig.sync_and_collect(5)
    counters = []
    for euler_msg, accel_msg in sets:
        e = DBC.decode_message(0x181, euler_msg.data)
        a = DBC.decode_message(0x281, accel_msg.data)
        assert e["Counter"] == a["Counter"]  # the same sample set
        assert (e["Stationary"], e["CalibrationValid"], e["CaptureBusy"], e["ImuFault"], e["Saturated"]) == \
               (a["Stationary"], a["CalibrationValid"], a["CaptureBusy"], a["ImuFault"], a["Saturated"])
        counters.append(e["Counter"])
    assert counters == list(range(1, 6))  # +1 per SYNC, the first after boot is 1
    assert rig.read(0x2003) == 5
    # SDO gives the same numbers; the physical values agree through the EDS Factor and the DBC scale.
    e = DBC.decode_message(0x181, sets[-1][0].data)
    a = DBC.decode_message(0x281, sets[-1][1].data)
    raw = DBC.decode_message(0x181, sets[-1][0].data, scaling=False)
    sdo = rig.remote.sdo
    assert [raw["Yaw"], raw["Pitch"], raw["Roll"]] == [rig.read(0x2000, s) for s in (1, 2, 3)]
    assert [raw["Yaw"], raw["Pitch"], raw["Roll"]] == [-30948, -8192, 32766]  # −170°·32768/180, −45°, 179.99° → 32766.2
    assert e["Yaw"] == pytest.approx(sdo[0x2000][1].phys) and e["Roll"] == pytest.approx(sdo[0x2000][3].phys)
    assert [a["AccelX"], a["AccelY"], a["AccelZ"]] == pytest.approx([sdo[0x2001][s].phys for s in (1, 2, 3)])
    assert [a["AccelX"], a["AccelY"], a["AccelZ"]] == [0.0, 0.5, -1.0]  # exact multiples of 1/2048 g
    status = rig.read(0x2002)
    assert e["Stationary"] == status & 1 and e["CalibrationValid"] == (status >> 1) & 1


def test_transmission_type_and_cob_id_come_from_the_communication_parameters(rig: Rig) -> None:
    rig.start()
    rig.write(0x1801, 2, 3)  # TPDO2 every 3rd SYNC
    rig.nmt(0x01)
    before2 = len(rig.watch.frames(0x281))
    sets = rig.sync_and_collect(6, ids=(0x181,))
    wait_until(lambda: len(rig.watch.frames(0x281)) >= before2 + 2, "TPDO2 on SYNC 3 and 6")
    tpdo2 = rig.watch.frames(0x281)[before2:]
    assert len(tpdo2) == 2
    c1 = [m[0].data[7] for m in sets]
    assert c1 == [1, 2, 3, 4, 5, 6] and [m.data[7] for m in tpdo2] == [3, 6]  # same counter as TPDO1 of that SYNC
    # CiA 301: the COB-ID of a valid PDO cannot change; invalidate (bit 31) first.
    assert rig.abort_code(lambda: rig.write(0x1800, 1, 0x191)) == 0x06090030
    rig.write(0x1800, 1, 0x80000181)
    rig.write(0x1800, 1, 0x80000191)
    rig.write(0x1800, 1, 0x00000191)
    rig.write(0x1801, 1, 0x80000281)  # TPDO2 off
    rig.write(0x1801, 2, 1)
    n181, n281 = len(rig.watch.frames(0x181)), len(rig.watch.frames(0x281))
    rig.sync_and_collect(2, ids=(0x191,))
    time.sleep(0.05)
    assert len(rig.watch.frames(0x181)) == n181 and len(rig.watch.frames(0x281)) == n281
    assert DBC.decode_message(0x181, rig.watch.frames(0x191)[-1].data)["Counter"] == 8


# ---------------------------------------------------------------- calibration
def test_zero_rereferences_the_output_by_eq1(rig: Rig) -> None:
    raw = {"e": (30.0, 10.0, 0.0)}
    rig.start(ScriptedSource(lambda k: raw["e"]))
    rig.write(0x2100, 1, 1)  # ZERO at (30, 10, 0)
    assert [rig.read(0x2000, s) for s in (1, 2, 3)] == [0, 0, 0]
    raw["e"] = (30.0, 10.0, 5.0)  # R = Tψ(30)Tθ(10)Tφ(5), R_zero = Tψ(30)Tθ(10): R_zeroᵀR = Tφ(5)
    wait_until(lambda: rig.read(0x2000, 3) != 0, "new samples")
    assert [rig.read(0x2000, s) for s in (1, 2, 3)] == [0, 0, 910]  # 5° · 32768/180 = 910.2
    assert rig.read(0x2100, 1) == 1  # reads the last command


def test_zero_of_a_still_sensor_takes_the_mean_orientation(rig: Rig) -> None:
    rig.start(ScriptedSource(lambda k: (30.0 + 0.02 * (k % 2), 0.0, 0.0)))  # still: 30.00° / 30.02°
    wait_until(lambda: rig.read(0x2002) & 0x01, "the stationary bit")
    rig.write(0x2100, 1, 1)  # ZERO: reference 30.01°, the mean of the last 0.5 s
    seen = set()
    for _ in range(6):
        seen.add(rig.read(0x2000, 1))
        time.sleep(0.013)
    # ±0.01° → ±1.8 LSB → ±2 (a one-sample reference would give 0 and ±4).
    assert seen <= {-2, 2} and seen


def test_capture_averages_the_configured_samples_into_the_pose_table(rig: Rig) -> None:
    # yaw alternates 10.00° / 10.02°, pitch 1°, roll −2°: still within 0.2°.
    rig.start(ScriptedSource(lambda k: (10.0 + 0.02 * (k % 2), 1.0, -2.0)))
    rig.write(0x2100, 4, 20)
    rig.write(0x2100, 1, 2)
    assert rig.read(0x2100, 2) in (1, 2)
    wait_until(lambda: rig.read(0x2100, 2) == 2, "the capture")
    assert rig.read(0x2100, 3) == 1
    # mean yaw 10.01° (10 samples each) → 100100 in 1e-4°; pitch 1° → 10000, roll −2° → −20000.
    assert [rig.read(0x2110, s) for s in (1, 2, 3)] == [100100, 10000, -20000]
    # sample std of ±0.01° (n = 20, ddof 1): 0.01·sqrt(20/19) = 0.010260° → 103
    assert rig.read(0x2110, 4) == 103
    assert rig.read(0x2110, 5) == 20
    assert [rig.read(0x2111, s) for s in (1, 4, 5)] == [0, 0, 0]  # pose 1 still empty
    rig.write(0x2100, 1, 3)  # CLEAR
    assert rig.read(0x2100, 3) == 0 and rig.read(0x2110, 5) == 0


def test_capture_while_moving_ends_in_0x81_and_stores_nothing(rig: Rig) -> None:
    rig.start(ScriptedSource(lambda k: (10.0 + 0.3 * (k % 2), 1.0, -2.0)))  # 0.3° peak to peak
    rig.write(0x2100, 4, 10)
    rig.write(0x2100, 1, 2)
    assert rig.abort_code(lambda: rig.write(0x2100, 1, 2)) == 0x08000022  # one capture at a time
    assert rig.abort_code(lambda: rig.write(0x2100, 1, 1)) == 0x08000022
    wait_until(lambda: rig.read(0x2100, 2) != 1, "the capture")
    assert rig.read(0x2100, 2) == 0x81 and rig.read(0x2100, 3) == 0
    assert rig.read(0x2002) & 0x01 == 0  # not stationary either
    rig.write(0x2100, 5, 400)  # accept 0.4°
    rig.write(0x2100, 1, 2)
    wait_until(lambda: rig.read(0x2100, 2) != 1, "the capture")
    assert rig.read(0x2100, 2) == 2 and rig.read(0x2100, 3) == 1


def test_pose_table_full_is_state_0x82(rig: Rig) -> None:
    rig.start()
    rig.write(0x2100, 4, 10)
    for i in range(8):
        rig.write(0x2100, 1, 2)
        wait_until(lambda: rig.read(0x2100, 2) != 1, "the capture")
        assert rig.read(0x2100, 2) == 2 and rig.read(0x2100, 3) == i + 1
    rig.write(0x2100, 1, 2)
    assert rig.read(0x2100, 2) == 0x82 and rig.read(0x2100, 3) == 8
    assert rig.read(0x2117, 5) == 10


def test_calibration_result_only_in_pre_operational_range_checked_and_validated(rig: Rig) -> None:
    rig.start()
    k = np.array([0.01, -0.02, 1.0]) / np.linalg.norm([0.01, -0.02, 1.0])
    i = np.array([1.0, 0.0, -k[0] / k[2]])
    i /= np.linalg.norm(i)
    for sub, v in zip((1, 2, 3, 4, 5, 6, 7), (*k, *i, 0.004)):
        rig.write(0x2200, sub, float(v))
    rig.write(0x2200, 8, 1)
    assert rig.read(0x2200, 8) == 1 and rig.read(0x2002) & 0x02
    rig.write(0x2200, 3, float(k[2]))  # any of sub1-7 clears "valid"
    assert rig.read(0x2200, 8) == 0 and not rig.read(0x2002) & 0x02
    rig.write(0x2200, 4, 0.5)  # not unit
    assert rig.abort_code(lambda: rig.write(0x2200, 8, 1)) == 0x06090030
    rig.write(0x2200, 4, float(k[0]))
    rig.write(0x2200, 5, float(k[1]))
    rig.write(0x2200, 6, float(k[2]))  # unit, but parallel to z
    assert rig.abort_code(lambda: rig.write(0x2200, 8, 1)) == 0x06090030
    assert rig.abort_code(lambda: rig.write(0x2200, 1, 1.5)) == 0x06090030
    assert rig.abort_code(lambda: rig.write(0x2200, 1, math.nan)) == 0x06090030
    assert rig.abort_code(lambda: rig.write(0x2200, 7, -0.1)) == 0x06090030
    assert rig.abort_code(lambda: rig.write(0x2200, 8, 2)) == 0x06090030
    rig.nmt(0x01)
    wait_until(lambda: rig.node is not None and rig.node.nmt_state == 0x05, "OPERATIONAL")
    assert rig.abort_code(lambda: rig.write(0x2200, 1, 0.0)) == 0x08000022
    assert rig.abort_code(lambda: rig.write(0x2200, 8, 0)) == 0x08000022


# --------------------------------------------------------------------- errors
def emcy(msg: can.Message) -> tuple[int, int, bytes]:
    code, register, info = struct.unpack("<HB5s", bytes(msg.data))
    return code, register, info


def test_imu_fault_sends_emcy_sets_registers_and_the_reset_follows(rig: Rig) -> None:
    src = ScriptedSource()
    rig.start(src)
    rig.nmt(0x01)
    src.fault = True
    wait_until(lambda: rig.watch.frames(0x81), "an EMCY")
    assert emcy(rig.watch.frames(0x81)[0]) == (0x5000, 0x01, b"\x01\x00\x00\x00\x00")  # IMU reports a fault
    assert rig.read(0x1001) == 0x01
    assert rig.read(0x1003, 0) == 1 and rig.read(0x1003, 1) == 0x00015000
    assert rig.read(0x2002) & 0x08
    assert DBC.decode_message(0x181, rig.sync_and_collect(1)[0][0].data)["ImuFault"] == 1
    assert rig.abort_code(lambda: rig.write(0x2100, 1, 2)) == 0x08000022  # no capture with a faulty IMU
    src.fault = False
    wait_until(lambda: len(rig.watch.frames(0x81)) >= 2, "the EMCY reset")
    assert emcy(rig.watch.frames(0x81)[1]) == (0x0000, 0x00, b"\x00" * 5)
    assert rig.read(0x1001) == 0 and not rig.read(0x2002) & 0x08
    assert rig.read(0x1003, 0) == 1  # the history keeps it
    rig.write(0x1003, 0, 0)
    assert rig.read(0x1003, 0) == 0 and rig.read(0x1003, 1) == 0


def test_a_silent_or_failing_source_is_an_imu_fault_and_the_node_keeps_serving(rig: Rig) -> None:
    src = ScriptedSource()
    rig.start(src)
    src.silent = True
    wait_until(lambda: rig.watch.frames(0x81), "the no-data EMCY")
    assert emcy(rig.watch.frames(0x81)[0])[:2] == (0x5000, 0x01) and rig.watch.frames(0x81)[0].data[3] == 2
    src.silent = False
    wait_until(lambda: len(rig.watch.frames(0x81)) >= 2, "the EMCY reset")
    src.broken = True
    wait_until(lambda: len(rig.watch.frames(0x81)) >= 3, "the source-error EMCY")
    assert rig.watch.frames(0x81)[2].data[3] == 3
    assert rig.read(0x1001) == 0x01 and rig.read(0x1008) == "toecan wheel sensor"
    src.broken = False
    wait_until(lambda: rig.read(0x1001) == 0, "recovery")
    assert [m.data[0:2] for m in rig.watch.frames(0x81)] == [b"\x00\x50", b"\x00\x00", b"\x00\x50", b"\x00\x00"]


def test_saturated_acceleration_sets_bit4_and_emcy_ff00(rig: Rig) -> None:
    src = ScriptedSource(accel=(0.0, 0.0, 17.0))  # beyond ±16 g
    rig.start(src)
    wait_until(lambda: rig.watch.frames(0x81), "an EMCY")
    assert emcy(rig.watch.frames(0x81)[0])[:2] == (0xFF00, 0x81)  # generic + manufacturer bits
    assert rig.read(0x2002) & 0x10 and rig.read(0x2001, 3) == 32767


# ------------------------------------------------------------- persistence
def store_calibration(rig: Rig) -> list[float]:
    values = [0.0, 0.6, 0.8, 1.0, 0.0, 0.0, 0.125]  # k = (0, 0.6, 0.8), i = (1, 0, 0): unit, orthogonal
    for sub, v in zip(range(1, 8), values):
        rig.write(0x2200, sub, v)
    rig.write(0x2200, 8, 1)
    rig.write(0x1010, 1, 0x65766173)  # "save"
    return [float(np.float32(v)) for v in values]  # what REAL32 holds, bit for bit


def test_stored_calibration_survives_a_restart(rig: Rig) -> None:
    rig.start()
    values = store_calibration(rig)
    rig.write(0x2100, 4, 55)
    rig.write(0x1017, 0, 250)
    rig.write(0x1800, 2, 4)
    rig.write(0x1010, 1, 0x65766173)
    rig.write(0x2200, 8, 0)  # not stored: lost at the restart
    rig.write(0x2100, 5, 999)
    rig.start()  # a new node object on the same state directory: a power cycle
    assert [rig.read(0x2200, s) for s in range(1, 8)] == values
    assert rig.read(0x2200, 8) == 1 and rig.read(0x2002) & 0x02
    assert rig.read(0x2100, 4) == 55 and rig.read(0x2100, 5) == 200
    assert rig.read(0x1017) == 250 and rig.read(0x1800, 2) == 4
    assert rig.read(0x1001) == 0 and not rig.watch.frames(0x81)
    # 0x1011 "load": erased, the defaults after the next reset.
    rig.write(0x1011, 1, 0x64616F6C)
    assert rig.read(0x2200, 8) == 1  # not yet
    rig.nmt(0x81)
    wait_until(lambda: rig.read(0x2200, 8) == 0, "the defaults after reset node")
    assert rig.read(0x2100, 4) == 200 and rig.read(0x1017) == 100 and rig.read(0x2200, 3) == 1.0


def test_corrupt_state_file_is_reported_and_the_previous_generation_used(rig: Rig) -> None:
    rig.start()
    store_calibration(rig)  # generation 1
    rig.write(0x2200, 7, 0.25)
    rig.write(0x2200, 8, 1)
    rig.write(0x1010, 1, 0x65766173)  # generation 2, generation 1 kept as the backup
    assert rig.node is not None
    main = rig.node.nvm.path
    assert main is not None
    main.write_text(main.read_text()[:57])  # half-written
    rig.start()
    assert rig.read(0x2200, 7) == 0.125 and rig.read(0x2200, 8) == 1  # generation 1
    wait_until(lambda: rig.watch.frames(0x81), "the EMCY")
    assert emcy(rig.watch.frames(0x81)[0]) == (0xFF01, 0x81, b"\x01\x00\x00\x00\x00")  # previous generation used
    assert rig.read(0x1001) == 0x81 and rig.read(0x1003, 1) == 0x0001FF01
    assert rig.node.last_nvm_load is not None and "half-written" in " ".join(rig.node.last_nvm_load.problems)
    rig.write(0x1010, 1, 0x65766173)  # storing again repairs it
    wait_until(lambda: len(rig.watch.frames(0x81)) >= 2, "the EMCY reset")
    assert emcy(rig.watch.frames(0x81)[1])[:2] == (0x0000, 0x00) and rig.read(0x1001) == 0


def test_no_readable_state_file_means_defaults_and_emcy(rig: Rig) -> None:
    rig.start()
    store_calibration(rig)
    assert rig.node is not None and rig.node.nvm.path is not None
    rig.node.nvm.path.write_text('{"format": "toecan-nvm", "version": 1, "node_id": 1, "generation": 1, "parameters": {}, "sha256": "0"}')
    rig.start()
    assert rig.read(0x2200, 8) == 0 and rig.read(0x2200, 3) == 1.0
    wait_until(lambda: rig.watch.frames(0x81), "the EMCY")
    assert emcy(rig.watch.frames(0x81)[0]) == (0xFF01, 0x81, b"\x02\x00\x00\x00\x00")  # nothing readable: defaults


def test_a_failing_store_aborts_and_keeps_the_previous_generation(rig: Rig, monkeypatch: pytest.MonkeyPatch) -> None:
    import toecan.nvm

    rig.start()
    store_calibration(rig)
    rig.write(0x2200, 7, 0.5)
    rig.write(0x2200, 8, 1)
    real_replace = toecan.nvm.os.replace

    def crash(src: str, dst: str) -> None:
        if str(dst).endswith(".json"):
            raise OSError(28, "No space left on device")
        real_replace(src, dst)

    monkeypatch.setattr(toecan.nvm.os, "replace", crash)
    assert rig.abort_code(lambda: rig.write(0x1010, 1, 0x65766173)) == 0x06060000
    monkeypatch.undo()
    assert rig.node is not None and rig.node.nvm.state_dir is not None
    assert not list(rig.node.nvm.state_dir.glob("*.tmp"))  # the temporary file was removed
    rig.start()
    assert rig.read(0x2200, 7) == 0.125 and rig.read(0x2200, 8) == 1 and rig.read(0x1001) == 0
