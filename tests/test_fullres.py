"""Full-resolution readings (issue 10, item 4): object 0x2220 in the contract, on the node, in the estimator."""

from __future__ import annotations

import configparser
import math
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest
from canopen.objectdictionary import INTEGER32, UNSIGNED8, UNSIGNED16, UNSIGNED32, ODRecord

import toecan.protocol as p
from test_node import Rig, ScriptedSource, wait_until
from toecan.calibration import sensor_frame
from toecan.estimators import EstimatorError, WheelEstimator
from toecan.estimators.fullres import FullResWindow, full_res_window, refine
from toecan.estimators.window import window_estimate
from toecan.sim import quantize_accel_g, quantize_euler_deg
from toecan.testing.bus import BusConfig

LSB = p.EULER_DEG_PER_LSB


# ------------------------------------------------------------------ the contract
@pytest.mark.parametrize("simulated", [False, True])
def test_0x2220_in_the_eds_matches_the_protocol_constants(simulated: bool) -> None:
    od = p.sensor_od(1, simulated=simulated)
    rec = od[p.SensorObject.FULLRES]
    assert isinstance(rec, ODRecord) and rec.name == "Full-resolution window"
    assert sorted(s for s in rec if s) == sorted(int(e) for e in p.FullResSub)
    types = {p.FullResSub.COMMAND: UNSIGNED8, p.FullResSub.SAMPLES: UNSIGNED16, p.FullResSub.STATE: UNSIGNED8,
             p.FullResSub.COUNTER: UNSIGNED8, p.FullResSub.COUNT: UNSIGNED16, p.FullResSub.STD_DEV: UNSIGNED32,
             p.FullResSub.ACCEL_STD_DEV: UNSIGNED32}
    for sub in p.FullResSub:
        var = rec[sub]
        assert var.data_type == types.get(sub, INTEGER32), sub.name
        assert var.access_type == ("rw" if sub in (p.FullResSub.COMMAND, p.FullResSub.SAMPLES) else "ro"), sub.name
        assert not var.pdo_mappable, sub.name  # read by SDO: no periodic bus load (README "The bus budget")
    for sub in (p.FullResSub.YAW, p.FullResSub.PITCH, p.FullResSub.ROLL, p.FullResSub.STD_DEV):
        assert rec[sub].factor == p.FULLRES_DEG_PER_LSB and rec[sub].unit == "deg"
    for sub in (p.FullResSub.ACCEL_X, p.FullResSub.ACCEL_Y, p.FullResSub.ACCEL_Z, p.FullResSub.ACCEL_STD_DEV):
        assert rec[sub].factor == p.FULLRES_G_PER_LSB and rec[sub].unit == "g"
    n = rec[p.FullResSub.SAMPLES]
    assert (n.min, n.max, n.default) == (2, p.FULLRES_MAX_SAMPLES, 200)
    assert rec[p.FullResSub.COMMAND].max == max(p.FullResCommand)
    text = rec[p.FullResSub.STATE].description
    for state in p.FullResState:
        assert (f"0x{state:02X}" if state > 9 else f"{state} ") in text, state.name


def test_0x2220_is_listed_and_the_pdos_are_unchanged() -> None:
    """Additive: the object is in the manufacturer list of both EDS; no TPDO maps it, so the DBC and
    the bus budget stay as they were."""
    for path in (p.SENSOR_EDS, p.SENSOR_SIM_EDS):
        cp = configparser.ConfigParser()
        cp.optionxform = str  # type: ignore[assignment,method-assign]
        cp.read(path, encoding="ascii")
        listed = [v.lower() for k, v in cp["ManufacturerObjects"].items() if k != "SupportedObjects"]
        assert "0x2220" in listed and int(cp["ManufacturerObjects"]["SupportedObjects"]) == len(listed)
    od = p.sensor_od(1)
    for mapping in (0x1A00, 0x1A01):
        mapped = [od[mapping][s].default >> 16 for s in range(1, od[mapping][0].default + 1)]
        assert mapped and p.SensorObject.FULLRES not in mapped


# ------------------------------------------------------------------ the node
@pytest.fixture
def rig(can_bus_config: BusConfig, tmp_path: Path) -> Iterator[Rig]:
    r = Rig(can_bus_config, tmp_path)
    try:
        yield r
    finally:
        r.close()


def test_latch_gives_the_window_mean_finer_than_a_pdo_count(rig: Rig) -> None:
    # a still sensor 0.4 of a count off the PDO grid, noise 0.1 count (undithered): the PDO samples all
    # read the same count, the node's mean the truth
    truth = (np.array([1820, 182, -364]) + np.array([0.4, -0.3, 0.45])) * LSB  # ≈ (10, 1, −2)°
    acc = np.array([205.3 * p.ACCEL_G_PER_LSB, -0.2, 0.98])
    rng = np.random.default_rng(3)
    noise = rng.normal(0.0, 0.1 * LSB, (100000, 3))
    node = rig.start(ScriptedSource(lambda k: tuple(truth + noise[k % len(noise)]), tuple(acc)))
    assert rig.read(0x2220, 3) == p.FullResState.EMPTY
    rig.write(0x2220, 2, 50)
    wait_until(lambda: len(node._fine.last(50)) == 50, "50 samples")
    rig.write(0x2220, 1, p.FullResCommand.LATCH)
    assert rig.read(0x2220, 1) == 1
    assert rig.read(0x2220, 3) == p.FullResState.LATCHED and rig.read(0x2220, 5) == 50
    mean = np.array([rig.read(0x2220, s) for s in (6, 7, 8)]) * p.FULLRES_DEG_PER_LSB
    a = np.array([rig.read(0x2220, s) for s in (9, 10, 11)]) * p.FULLRES_G_PER_LSB
    pdo = np.array([rig.read(0x2000, s) for s in (1, 2, 3)]) * LSB
    assert np.abs(mean - truth).max() < 0.1 * LSB  # 0.1 count / √50 of noise, 1e-5° steps
    assert np.abs(pdo - truth).min() > 0.25 * LSB  # each PDO sample is a count away by 0.3..0.45
    assert abs(a[0] - acc[0]) < 2e-6 and abs(float(rig.read(0x2001, 1)) * p.ACCEL_G_PER_LSB - acc[0]) > 1e-4
    std = rig.read(0x2220, 12) * p.FULLRES_DEG_PER_LSB
    assert 0.05 * LSB < std < 0.2 * LSB
    # more than it holds: the mean of what it has, said so; ZERO empties it
    rig.write(0x2220, 2, p.FULLRES_MAX_SAMPLES)
    rig.write(0x2220, 1, p.FullResCommand.LATCH)
    if rig.read(0x2220, 5) < p.FULLRES_MAX_SAMPLES:
        assert rig.read(0x2220, 3) == p.FullResState.SHORT
    rig.write(0x2100, 1, 1)  # ZERO
    rig.write(0x2220, 1, p.FullResCommand.LATCH)
    assert rig.read(0x2220, 5) <= 2  # at most the samples since the ZERO
    assert rig.abort_code(lambda: rig.write(0x2220, 2, 1)) == 0x06090030  # below 2 samples (value range, as every range check)
    assert rig.abort_code(lambda: rig.write(0x2220, 1, 2)) == 0x06090030  # no such command


# ------------------------------------------------------------------ the estimator
def _still_blocks(truth_deg: float, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """300 samples (3 s at 100 Hz) of a level sensor at heading ``truth_deg``, 0.0005° of noise (below a
    count: the PDO's steps are not dithered away)."""
    rng = np.random.default_rng(seed)
    n = 300
    t = np.arange(n) / 100.0
    e = np.column_stack([np.full(n, truth_deg), np.zeros(n), np.zeros(n)]) + rng.normal(0.0, 0.0005, (n, 3))
    a = np.tile([0.0, 0.0, 1.0], (n, 1)) + rng.normal(0.0, 1e-4, (n, 3))
    return t, e, a


@pytest.mark.parametrize("fraction", [0.3, 0.35])
def test_a_full_resolution_reading_is_finer_than_one_pdo_count(fraction: float) -> None:
    """The INTEGER16 path leaves a heading whose noise is below a count biased by the count it sits in;
    the node's window mean does not. Fails with the PDO path (the second assertion shows it)."""
    frame = sensor_frame(np.array([0.0, 0.0, 1.0]))
    errs: dict[str, list[float]] = {"pdo": [], "fine": []}
    for seed in range(4):
        toe = (100 + fraction) * LSB
        t0, e0, a0 = _still_blocks(0.0, seed)
        t1, e1, a1 = _still_blocks(toe, seed + 100)
        t1 = t1 + 10.0
        for path in ("pdo", "fine"):
            est = WheelEstimator("FR", frame, arw_deg_per_rt_h=0.002, euler_noise_deg=0.0005)
            est.push_block(t0, quantize_euler_deg(e0), quantize_accel_g(a0))
            est.set_reference(fine=full_res_window(e0[-200:], a0[-200:]) if path == "fine" else None)
            est.push_block(t1, quantize_euler_deg(e1), quantize_accel_g(a1))
            fine = full_res_window(e1[-200:], a1[-200:]) if path == "fine" else None
            r = est.reading(drift_correction=False, fine=fine)
            assert r.valid
            errs[path].append(r.heading_deg - toe)
            # σ is honest either way: it states the PDO's quantisation bias, or the noise alone
            assert abs(r.heading_deg - toe) < 2.5 * r.heading_sigma_deg
    assert max(map(abs, errs["fine"])) < 0.1 * LSB  # 0.00055°: the sensor's noise over 2 s, not the step
    assert min(map(abs, errs["pdo"])) > 0.2 * LSB  # the PDO path: about the fraction of a count off


def test_refine_replaces_the_mean_and_keeps_the_spread() -> None:
    t, e, a = _still_blocks(5.0, 1)
    w = window_estimate(t, quantize_euler_deg(e), quantize_accel_g(a))
    fine = full_res_window(e, a)
    r = refine(w, fine)
    assert np.allclose(r.euler_mean_deg, fine.euler_mean_deg) and np.allclose(r.accel_mean_g, fine.accel_mean_g)
    assert r.spread_deg == w.spread_deg and r.n == w.n and r.t_mean_s == w.t_mean_s
    assert abs(r.euler_mean_deg[0] - 5.0) < 2e-4 and abs(w.euler_mean_deg[0] - 5.0) > 2e-4
    with pytest.raises(EstimatorError, match="finite 3-vectors"):
        FullResWindow(np.array([1.0, math.nan, 0.0]), np.zeros(3), 10)
    with pytest.raises(EstimatorError, match="≥ 1 sample"):
        FullResWindow(np.zeros(3), np.zeros(3), 0)


def test_gravity_camber_sigma_carries_the_uncalibrated_accelerometer_matrix() -> None:
    """A 1% accelerometer scale error tilts a 1.5° camber by ~0.015°: the σ says so when told the
    datasheet figure, and adds nothing at camber 0 (the platform's gravity reference absorbs it)."""
    from toecan.calibration import fit_gravity_reference, gravity_camber_deg

    frame = sensor_frame(np.array([0.0, 0.0, 1.0]))
    poses = np.array([[h, 0.0, 0.0] for h in (0.0, 90.0, 180.0, 270.0, 0.0)])
    ref = fit_gravity_reference(poses, np.tile([0.0, 0.0, 1.0], (5, 1)), frame.k, sigma_pose_g=1e-5)
    sigma = np.full((3, 3), 0.0067)
    np.fill_diagonal(sigma, 0.01)
    for camber, lo, hi in ((1.5, 0.01, 0.03), (0.0, 0.0, 1e-3)):
        c = math.radians(camber)
        a = np.array([0.0, -math.sin(c), math.cos(c)])  # FR, top outward: gravity towards −y
        _, s0 = gravity_camber_deg(frame, ref, a, "right")
        _, s1 = gravity_camber_deg(frame, ref, a, "right", accel_matrix_sigma=sigma)
        assert lo <= math.sqrt(max(s1**2 - s0**2, 0.0)) <= hi, camber


# ------------------------------------------------------------------ toecan dump
def test_dump_names_and_scales_the_0x2220_transfers() -> None:
    """A master's LATCH and the read of a mean, as ``toecan dump`` shows them: names and physical values
    from the EDS (1e-5° and 1e-6 g per LSB)."""
    from toecan.dump.decoder import DbcDecoder
    from toecan.dump.interpret import Interpreter
    from toecan.dump.summary import Summary

    interp = Interpreter(DbcDecoder(p.dbc().messages), Summary())

    def text(can_id: int, data: bytes, ts: str) -> str:
        return interp.meaning(can_id, 0).text(data, ts)

    assert text(0x602, bytes.fromhex("2F20220101000000"), "1.000000") == \
        'SDO req FR download 2220:01 "Full-resolution window.Command" = 1 (0x01)'
    assert text(0x602, bytes.fromhex("4020220600000000"), "1.002000") == \
        'SDO req FR upload 2220:06 "Full-resolution window.Mean yaw"'
    raw = 1234567  # 12.34567°
    rsp = text(0x582, bytes([0x43, 0x20, 0x22, 0x06]) + raw.to_bytes(4, "little", signed=True), "1.003000")
    assert rsp.startswith('SDO rsp FR upload 2220:06 "Full-resolution window.Mean yaw" = 12.3457 deg (raw 1234567)')
    acc = text(0x582, bytes([0x43, 0x20, 0x22, 0x0B]) + (999876).to_bytes(4, "little", signed=True), "1.004000")
    assert '"Full-resolution window.Mean acceleration z" = 0.999876 g (raw 999876)' in acc


def test_the_node_latch_averages_across_the_yaw_seam_and_flags_faults() -> None:
    from toecan.node import _FineBuffer, _latch

    buf = _FineBuffer(8)
    e = np.array([[179.99995, 1.0, 0.0], [-179.99995, 1.0, 0.0]] * 5)  # 10 rows into 8: the ring wraps
    buf.extend(e, np.tile([0.0, 0.0, 1.0], (10, 1)), np.zeros(10, dtype=bool))
    got = _latch(buf.last(8), 8, counter=7)
    assert got.state == p.FullResState.LATCHED and got.count == 8 and got.counter == 7
    assert abs(abs(got.euler[0]) - 18000000) <= 1 and got.euler[1] == 100000  # ±180° (not 0°), 1° and got.accel[2] == 1000000
    buf.extend(np.array([[0.0, 1.0, 0.0]]), np.array([[0.0, 0.0, 1.0]]), np.array([True]))
    assert _latch(buf.last(8), 8, 0).state == p.FullResState.FAULT
    assert _latch(buf.last(20), 20, 0).state == p.FullResState.FAULT  # (8 held: fault and short, fault wins)
    empty = _FineBuffer(4)
    assert _latch(empty.last(4), 4, 0).state == p.FullResState.SHORT and _latch(empty.last(4), 4, 0).count == 0


def test_a_latched_full_resolution_mean_keeps_the_live_gravity_camber_on_its_sigma() -> None:
    """Camber from gravity averages the accelerometer over the open still period (2,000 samples here);
    the node's mean latched for a window corrects that mean by the PDO's rounding, the difference of the
    two means of *that* window. Taken against each later window's PDO mean instead, the correction
    carried one window's noise (100 samples: √(2·2000/100) ≈ 6× the period's) into every live reading, which
    then wandered up to 13σ from the truth while the wheel stood still."""
    from toecan.calibration import fit_gravity_reference

    frame = sensor_frame(np.array([0.0, 0.0, 1.0]))
    poses = np.array([[h, 0.0, 0.0] for h in (0.0, 90.0, 180.0, 270.0, 0.0)])
    ref = fit_gravity_reference(poses, np.tile([0.0, 0.0, 1.0], (5, 1)), frame.k, sigma_pose_g=1e-6)
    rng = np.random.default_rng(5)
    noise_g, camber = 2e-3, 0.8
    c = math.radians(camber)
    g_wheel = np.array([0.0, math.sin(c), math.cos(c)])  # the housing's y-axis tipped up by the camber
    est = WheelEstimator("FR", frame, window_samples=100, camber_source="gravity", gravity_reference=ref,
                         accel_noise_g=noise_g, arw_deg_per_rt_h=0.002)
    t0 = np.arange(300) / 100.0
    est.push_block(t0, np.zeros((300, 3)), quantize_accel_g(np.tile([0.0, 0.0, 1.0], (300, 1))))
    est.set_reference()
    n = 2000
    t1 = 10.0 + np.arange(n) / 100.0
    a1 = g_wheel + rng.normal(0.0, noise_g, (n, 3))
    est.push_block(t1, np.zeros((n, 3)), quantize_accel_g(a1))
    fine = full_res_window(np.zeros((100, 3)), a1[-100:])
    fine = FullResWindow(fine.euler_mean_deg, fine.accel_mean_g, fine.n,
                         pdo_accel_mean_g=quantize_accel_g(a1[-100:]).mean(axis=0))
    errs = []
    for k in range(400):  # the wheel stands on: new windows, the same latched mean
        t = t1[-1] + (k + 1) / 100.0
        est.push(t, [0.0, 0.0, 0.0], quantize_accel_g(g_wheel + rng.normal(0.0, noise_g, 3)))
        if k % 20 == 19:
            r = est.reading(drift_correction=False, fine=fine)
            assert r.valid
            errs.append((r.camber_deg - camber) / r.camber_sigma_deg)
    assert max(map(abs, errs)) < 4.0, errs
