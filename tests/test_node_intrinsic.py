"""The intrinsic calibration on the node: objects 0x2210/0x2211 by SDO, in NVM, applied to the raw samples."""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np
import pytest

from test_node import Rig, ScriptedSource, wait_until
from toecan.protocol import ACCEL_G_PER_LSB, EULER_DEG_PER_LSB
from toecan.testing.bus import BusConfig


@pytest.fixture
def rig(can_bus_config: BusConfig, tmp_path: Path) -> Iterator[Rig]:
    """test_node's rig: a node on the virtual bus with an SDO client."""
    r = Rig(can_bus_config, tmp_path)
    try:
        yield r
    finally:
        r.close()

C_A = [1.1, 0.02, 0.0, 0.0, 0.9, 0.0, 0.0, 0.0, 1.05]
B_A = [0.05, 0.0, -0.01]
C_G = [1.0, 1.0, 0.9, 0.0, 0.0, 0.0]  # xx yy zz xy xz yz: yaw increments × 0.9
SIGMA = [1e-4 * (i + 1) for i in range(18)]
SAVE = 0x65766173


def f32(v: float) -> float:
    return float(np.float32(v))


def write_calibration(rig: Rig, valid: int = 1) -> None:
    for sub, v in enumerate(C_A + B_A + C_G, start=1):
        rig.write(0x2210, sub, v)
    for sub, v in enumerate(SIGMA, start=1):
        rig.write(0x2211, sub, v)
    rig.write(0x2210, 19, 20261216)
    rig.write(0x2210, 20, valid)


def test_the_objects_round_trip_by_sdo_and_survive_a_restart_through_nvm(rig: Rig) -> None:
    rig.start()
    assert rig.read(0x2210, 20) == 0 and rig.read(0x2210, 1) == 1.0 and rig.read(0x2210, 16) == 0.0  # identity
    write_calibration(rig)
    values = [rig.read(0x2210, s) for s in range(1, 19)]
    assert values == [f32(v) for v in C_A + B_A + C_G]
    rig.write(0x1010, 1, SAVE)
    rig.write(0x2210, 20, 0)  # not stored: lost at the restart
    rig.start()  # a new node object on the same state directory: a power cycle
    assert [rig.read(0x2210, s) for s in range(1, 19)] == values
    assert [rig.read(0x2211, s) for s in range(1, 19)] == [f32(v) for v in SIGMA]
    assert rig.read(0x2210, 19) == 20261216 and rig.read(0x2210, 20) == 1
    assert rig.node is not None and rig.node._intrinsic is not None  # applied from the stored values
    # a new value voids the calibration until it is vouched for again
    rig.write(0x2210, 2, 0.03)
    assert rig.read(0x2210, 20) == 0 and rig.node._intrinsic is None


def test_writes_only_in_pre_operational_and_a_broken_set_is_refused(rig: Rig) -> None:
    rig.start()
    write_calibration(rig, valid=0)
    rig.write(0x2210, 15, 0.5)  # a 50 % scale error is no calibration
    assert rig.abort_code(lambda: rig.write(0x2210, 20, 1)) == 0x06090030
    assert rig.read(0x2210, 20) == 0
    rig.write(0x2210, 15, 0.9)
    rig.nmt(0x01)  # OPERATIONAL
    wait_until(lambda: rig.node is not None and rig.node._nmt.state == 0x05, "OPERATIONAL")
    assert rig.abort_code(lambda: rig.write(0x2210, 20, 1)) == 0x08000022
    assert rig.abort_code(lambda: rig.write(0x2211, 1, 0.1)) == 0x08000022


def test_the_node_applies_it_to_its_raw_samples_before_eq_1(rig: Rig) -> None:
    state = {"yaw": 0.0}
    raw_accel = (0.1, -0.2, 0.98)
    rig.start(ScriptedSource(lambda k: (state["yaw"], 0.0, 0.0), raw_accel))
    write_calibration(rig)
    state["yaw"] = 30.0  # turned by 30° about z after the calibration is applied

    def yaw() -> float:
        return float(rig.read(0x2000, 1)) * EULER_DEG_PER_LSB

    wait_until(lambda: abs(yaw() - 27.0) < 2 * EULER_DEG_PER_LSB, "the corrected yaw: 30° × C_g zz")
    expected = np.array(C_A).reshape(3, 3) @ (np.array(raw_accel) - B_A)
    counts = np.rint(expected / ACCEL_G_PER_LSB)
    wait_until(lambda: [rig.read(0x2001, s) for s in (1, 2, 3)] == [int(c) for c in counts], "the corrected acceleration")
    assert not np.allclose(expected, raw_accel, atol=10 * ACCEL_G_PER_LSB)
    # not valid: the raw samples pass unchanged again (a new corrector from then on)
    rig.write(0x2210, 20, 0)
    wait_until(lambda: abs(yaw() - 30.0) < 2 * EULER_DEG_PER_LSB, "the raw yaw")
    raw_counts = [int(np.rint(a / ACCEL_G_PER_LSB)) for a in raw_accel]
    wait_until(lambda: [rig.read(0x2001, s) for s in (1, 2, 3)] == raw_counts, "the raw acceleration")


@pytest.mark.parametrize("sub", [1, 5, 13, 19, 20])
def test_the_eds_declares_every_sub_writable_and_stored(sub: int) -> None:
    from toecan.node import STORED_PARAMETERS
    from toecan.protocol import sensor_od

    od = sensor_od(1)
    assert od[0x2210][sub].writable and (0x2210, sub) in STORED_PARAMETERS
    assert (0x2211, min(sub, 18)) in STORED_PARAMETERS


def test_a_fit_written_in_its_parameter_order_is_the_calibration_the_node_applies(rig: Rig) -> None:
    """toecan.intrinsic's values() are 0x2210 sub1-18 in order (and sigmas()[:18] 0x2211's)."""
    from test_intrinsic import physics_recording, unit_errors
    from toecan.intrinsic import calibrate_recording

    M, M_a, b_a = unit_errors(21)
    t, e, a, windows, _ = physics_recording(M, M_a, b_a, [0.0, 0.0, 0.0], seed=21)
    cal = calibrate_recording(t, e, a, windows, date="2026-12-16")
    rig.start()
    for sub, (v, s) in enumerate(zip(cal.values(), cal.sigmas()[:18]), start=1):
        rig.write(0x2210, sub, float(v))
        rig.write(0x2211, sub, float(s))
    rig.write(0x2210, 19, int(cal.date.replace("-", "")))
    rig.write(0x2210, 20, 1)
    assert rig.node is not None
    C_a, b, C_g = rig.node._intrinsic_values()
    np.testing.assert_allclose(C_a, cal.accel_matrix, atol=1e-7)  # REAL32
    np.testing.assert_allclose(b, cal.accel_bias_g, atol=1e-7)
    np.testing.assert_allclose(C_g, cal.gyro_matrix, atol=1e-7)
    assert rig.read(0x2211, 13) == pytest.approx(cal.gyro_matrix_sigma[0, 0], rel=1e-6)
    assert rig.read(0x2211, 16) == pytest.approx(cal.gyro_matrix_sigma[0, 1], rel=1e-6)
