"""The node's one-sample path (plain floats, what a SYNC at the IMU rate takes) leaves what its array path leaves.

``WheelSensorNode`` handles a read of one sample without numpy
(``_ingest_one``, from a source's ``read_rows_until`` or a one-row block) and
anything else as arrays (``_ingest_block``). Three nodes read the same
scripted samples, one SYNC per sample: one from rows, one from one-row array
blocks, and one made to take every sample through the array path. Through
ZERO, a still and a moving stretch, the yaw seam, a saturated acceleration, a
flagged and a NaN sample, a capture and a LATCH, the frames they send (TPDOs,
EMCYs) and the latched window must be the same, and the poses the same to
rounding.
"""

from __future__ import annotations

import math
import os
from typing import Any

import can
import canopen
import numpy as np
import pytest

from toecan import protocol as p
from toecan.geometry import euler_to_matrix, matrix_to_euler, relative_euler_deg
from toecan.node import SampleRow, WheelSensorNode, _rows_to_arrays, _spread_deg, _Window

RATE_HZ = 100.0


def _script(k: int) -> SampleRow:
    """Sample k (t = k / 100 s): still, then turning through the yaw seam, then still again, with events."""
    t = k / RATE_HZ
    yaw = 179.95 if k < 150 else (179.95 + 0.4 * (k - 150) if k < 250 else 219.95)
    yaw = (yaw + 180.0) % 360.0 - 180.0
    pitch, roll = 1.25 + 0.0011 * math.sin(0.7 * k), -2.5 + 0.0013 * math.cos(0.3 * k)
    ax, ay, az = 0.02, -0.04, 0.999
    if 300 <= k < 305:
        az = 17.0  # beyond ±16 g: saturated
    fault = k in (320, 321)
    if k == 340:
        yaw = math.nan  # unusable: refused, IMU fault
    return (t, yaw, pitch, roll, ax, ay, az, fault)


class _Source:
    rate_hz = RATE_HZ

    def __init__(self) -> None:
        self.k = 1

    def _take(self, t_s: float) -> list[SampleRow]:
        last = int(math.floor(t_s * RATE_HZ + 1e-9))
        rows = [_script(k) for k in range(self.k, last + 1)]
        self.k = max(self.k, last + 1)
        return rows

    def close(self) -> None:
        pass


class RowSource(_Source):
    def read_until(self, t_s: float) -> Any:
        raise AssertionError("a source with read_rows_until is read by rows")

    def read_rows_until(self, t_s: float) -> list[SampleRow]:
        return self._take(t_s)


class BlockSource(_Source):
    def read_until(self, t_s: float) -> Any:
        t, euler, accel, fault = _rows_to_arrays(self._take(t_s))
        return type("Block", (), {"t_s": t, "euler_deg": euler, "accel_g": accel, "fault": fault})()


class ArrayPathNode(WheelSensorNode):
    """Every sample through ``_ingest_block``, as before the one-sample path existed."""

    def _ingest(self, t: Any, euler: Any, accel: Any, fault: Any, frames: list[tuple[int, bytes]]) -> None:
        if t.shape[0]:
            self._ingest_block(t, euler, accel, fault, frames)


def _run(node: WheelSensorNode) -> dict[str, Any]:
    network = canopen.Network(can.Bus(interface="virtual", channel=f"paths-{os.getpid()}-{id(node)}"))
    sent: list[tuple[int, bytes]] = []
    network.add_node(node)
    network.connect()
    network.send_message = lambda cob, data, *a, **k: sent.append((cob, bytes(data)))  # type: ignore[method-assign]
    clock = [0.0]
    node.source_time_s = lambda: clock[0]  # type: ignore[method-assign]
    cal, full = p.SensorObject.CALIBRATION, p.SensorObject.FULLRES
    try:
        node.start()
        node._on_nmt(0, bytearray([1, 0]), 0.0)  # OPERATIONAL
        for k in range(1, 420):
            clock[0] = k / RATE_HZ
            if k == 120:
                node.set_data(cal, p.CalibrationSub.COMMAND, bytes([p.CalibrationCommand.ZERO]))
            if k == 360:
                node.set_data(cal, p.CalibrationSub.SAMPLES_PER_CAPTURE, (20).to_bytes(2, "little"))
                node.set_data(cal, p.CalibrationSub.COMMAND, bytes([p.CalibrationCommand.CAPTURE]))
            if k == 410:
                node.set_data(full, p.FullResSub.SAMPLES, (50).to_bytes(2, "little"))
                node.set_data(full, p.FullResSub.COMMAND, bytes([p.FullResCommand.LATCH]))
            node._on_sync(0x80, bytearray(), 0.0)
        latched = {sub: node.get_data(full, sub) for sub in range(3, 14)}
        return {"frames": sent, "poses": node.poses, "latched": latched}
    finally:
        node.stop()
        network.disconnect()


def test_one_sample_in_plain_floats_leaves_what_the_array_path_leaves() -> None:
    reference = _run(ArrayPathNode(1, source=BlockSource(), sample_thread=False))
    tpdos = [f for f in reference["frames"] if f[0] in (0x181, 0x281)]
    statuses = {f[1][7] for f in tpdos if f[0] == 0x181}
    # the script reaches what it is meant to: still and not, saturated, IMU fault, a pose, a latch
    assert statuses >= {0, p.StatusFlag.STATIONARY} and any(s & p.StatusFlag.SATURATED for s in statuses)
    assert any(s & p.StatusFlag.IMU_FAULT for s in statuses)
    assert len(reference["poses"]) == 1
    assert int.from_bytes(reference["latched"][3], "little") == p.FullResState.LATCHED
    assert any(f[0] == 0x81 for f in reference["frames"])  # EMCYs
    for source in (RowSource(), BlockSource()):
        got = _run(WheelSensorNode(1, source=source, sample_thread=False))
        assert got["frames"] == reference["frames"], type(source).__name__
        assert got["latched"] == reference["latched"]
        # eq. (1) in floats and in numpy round differently in the last bits: the poses agree to 1e-12°
        for mine, theirs in zip(got["poses"], reference["poses"], strict=True):
            assert mine.samples == theirs.samples
            assert np.allclose([*mine.euler_deg, mine.std_dev_deg], [*theirs.euler_deg, theirs.std_dev_deg],
                               rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_relative_euler_of_one_set_is_eq1_both_ways(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(300):
        zero = rng.uniform([-180, -90, -180], [180, 90, 180])
        e = rng.uniform([-180, -90, -180], [180, 90, 180])
        if rng.random() < 0.1:
            e[1] = 90.0  # gimbal lock
        G0 = euler_to_matrix(*zero)
        want = matrix_to_euler(G0.T @ euler_to_matrix(*e))
        got = np.array(relative_euler_deg(G0, *e))
        assert np.abs((got - want + 180.0) % 360.0 - 180.0).max() < 1e-9
    assert relative_euler_deg(None, 1.0, 2.0, 3.0) == (1.0, 2.0, 3.0)


def test_the_windows_stationarity_answer_equals_a_full_pass() -> None:
    """``_Window.within`` decides from its bounds and its newest and oldest rows where it can: the answer is
    the full pass's, for still, moving and oscillating rows, ties (quantised values), the ±180° seam and clears."""
    rng = np.random.default_rng(1)
    for trial in range(150):
        size = int(rng.integers(2, 60))
        w = _Window(size)
        scale = float(rng.choice([0.01, 0.05, 0.5]))
        limit = float(rng.choice([0.02, 0.2, 1.0]))
        centre = rng.choice([0.0, 179.98, -179.98], size=3)
        phase = 0.0
        for step in range(300):
            n = 1 if rng.random() < 0.9 else int(rng.integers(0, 5))
            if n:
                kind = rng.random()
                phase += 0.3
                drift = 0.05 * step if kind < 0.1 else (0.3 * math.sin(phase) if kind < 0.2 else 0.0)
                rows = centre + drift + np.round(rng.normal(size=(n, 3)) * scale / 0.0055) * 0.0055
                w.extend((rows + 180.0) % 360.0 - 180.0)
            if rng.random() < 0.01:
                w.clear()
            if len(w):
                a = w.array()
                ref = w._rows[w._next - 1]
                want = bool(np.all(_spread_deg(a, np.asarray(ref)) <= limit))
                assert w.within(limit, ref) == want, (trial, step)

