"""The intrinsic calibration step end to end on the virtual bus: simulated sensors, SimOperator, the node's fit.

One run of the quick plan (17 poses) on four consumer-grade units (1 % gyro
and accelerometer errors: much to find) is shared by every assert: the
matrices the nodes fitted are the simulator's own within their stated σ,
they are stored and survive a power cycle (NVM round trip), and the
z-axis calibration made in the old frame is voided.
"""

from __future__ import annotations

from typing import Any, Iterator

import numpy as np
import pytest

from test_master_rig import Rig
from toecan.alignment import WHEELS
from toecan.intrinsic import gauge_truth
from toecan.master import Action, IntrinsicPlan, IntrinsicResult, SimOperator
from toecan.protocol import CalResultSub, IntrinsicSub, SensorObject

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Rig, dict[str, IntrinsicResult], dict[str, Any]]]:
    rig = Rig(tmp_path_factory.mktemp("intrinsic"), grade="consumer", observed=False)
    try:
        op = SimOperator(rig.master, turn_s=0.5, transfer_s=0.5, mount_s=0.5, roll_s=0.5, tip_s=0.5)
        rig.master.operator = op
        truth = {w: (rig.sensor(w).scale_factor_matrix, rig.sensor(w).accel_matrix, rig.sensor(w).accel_bias_g)
                 for w in WHEELS}
        results = rig.master.intrinsic_calibrate(plan=IntrinsicPlan.quick())
        yield rig, results, {"op": op, "truth": truth}
    finally:
        rig.close()


def test_the_nodes_fit_the_simulated_units_within_their_stated_sigma(run: Any) -> None:
    rig, results, extra = run
    assert set(results) == set(WHEELS)
    for w, r in results.items():
        M, M_a, b_a = extra["truth"][w]
        C_g, C_a, _ = gauge_truth(M, M_a)
        iu = np.triu_indices(3)
        z = np.concatenate([((r.gyro_matrix - C_g) / r.gyro_matrix_sigma)[iu],
                            ((r.accel_matrix - C_a) / r.accel_matrix_sigma).reshape(-1),
                            (r.accel_bias_g - b_a) / r.accel_bias_sigma_g])
        # 18 parameters: the largest of 18 honest |z| passes 4 in 0.1 % of runs
        assert np.abs(z).max() < 4.0 and np.sqrt(np.mean(z**2)) < 2.0, (w, z)
        # and the unit's errors (about 1 %) stand far above the σ: the fit learned them
        assert np.abs(C_g - np.eye(3)).max() > 20 * r.gyro_matrix_sigma.max()
        assert r.poses == 17 and r.closures == 4 and 0.3 < r.chi2_per_dof < 3.0 and r.stored


def test_the_result_is_stored_and_survives_a_power_cycle(run: Any) -> None:
    rig, results, _ = run
    m = rig.master
    for w in WHEELS:
        assert m.sdo_read(w, SensorObject.INTRINSIC, IntrinsicSub.VALID, "B") == 1
        # the z-axis calibration was of the old frame: voided, so the next procedure calibrates again
        assert m.sdo_read(w, SensorObject.CAL_RESULT, CalResultSub.VALID, "B") == 0
    assert m.needs_calibration() == WHEELS
    n = len(rig.events)
    rig.kill_sensor("FL")
    rig.start_sensor("FL")  # a new process on the same state directory: NVM only
    rig.wait_event("node-configured", "FL", timeout_s=20.0, after=n)
    values = tuple(float(m.sdo_read("FL", SensorObject.INTRINSIC, s, "f")) for s in range(1, 19))
    sigmas = tuple(float(m.sdo_read("FL", SensorObject.INTRINSIC_SIGMA, s, "f")) for s in range(1, 19))
    assert values == results["FL"].values and sigmas == results["FL"].sigmas
    assert m.sdo_read("FL", SensorObject.INTRINSIC, IntrinsicSub.VALID, "B") == 1
    assert m.sdo_read("FL", SensorObject.INTRINSIC, IntrinsicSub.DATE, "I") == results["FL"].date > 20260000


def test_the_technician_was_told_each_face_and_the_events_carry_the_result(run: Any) -> None:
    rig, results, extra = run
    tips = [i for i in extra["op"].performed if i.action is Action.TIP]
    assert len(tips) == 12 and tips[0].wheels == WHEELS
    texts = [i.text for i in tips]
    assert "Tip sensor(s) FL, FR, RL, RR over on the platform onto its front, and let go" in texts
    assert any("its left side" in t for t in texts) and any("its top" in t for t in texts)
    stored = [e for e in rig.events if e.kind.value == "calibration-stored"]
    assert len(stored) == 4 and all(e.data["calibration"] == "intrinsic" for e in stored)
    assert all("± " in e.message and "ppm" in e.message for e in stored)
    assert stored[0].data["result"]["gyro_matrix_sigma"] == results[stored[0].wheel].gyro_matrix_sigma.tolist()
    done = [e for e in rig.events if e.kind.value == "step-done"]
    assert [e.data["step"] for e in done] == ["intrinsic"]
    assert "step-failed" not in rig.kinds()
