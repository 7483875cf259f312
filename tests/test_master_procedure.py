"""The master's procedure end to end on the virtual bus: simulated sensors, SimOperator, every step.

Accuracy targets use the best IMU grade ("navigation") and are checked
against the simulator's truth; the timings are not asserted.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from test_master_rig import Rig, fast_config
from toecan.alignment import WHEELS
from toecan.geometry import angle_between_deg
from toecan.master import LiveReading
from toecan.protocol import CalResultSub, SensorObject

pytestmark = pytest.mark.slow

TOL_DEG = 0.02


@pytest.fixture
def rig(tmp_path: Path):
    r = Rig(tmp_path, observed=False)  # epochs marked at send time (the demo covers observed SYNC)
    yield r
    r.close()


def test_the_whole_procedure_end_to_end(rig: Rig) -> None:
    m = rig.master
    assert m.sync_mode == "marked"
    assert m.needs_calibration() == WHEELS  # fresh sensors hold no calibration
    via_callback: list[LiveReading] = []
    remove = m.on_reading(via_callback.append)
    proc = m.run_procedure()
    remove()

    # calibration: the estimator finds the simulator's true housing z-axis; Theorem 1 was computed beside it
    for w in WHEELS:
        c = proc.calibrations[w]
        assert c.stored and len(c.poses) == 5
        windows = np.array([p.capture_s for p in c.poses])  # timed, in order, not overlapping (drift model)
        assert np.all(windows[:, 1] > windows[:, 0]) and np.all(windows[1:, 0] >= windows[:-1, 1])
        assert float(angle_between_deg(c.k, rig.sensor(w).k_true)) < 0.01
        assert c.theorem1_vs_estimate_deg is not None and c.theorem1_vs_estimate_deg < 0.05
        assert c.platform_tilt_deg is not None and c.platform_tilt_deg < 0.1
        assert m.sdo_read(w, SensorObject.CAL_RESULT, CalResultSub.VALID, "B") == 1
        assert m.node(w).calibration is not None and m.node(w).calibration.valid
    assert set(proc.runout) == set(WHEELS)
    # the clamp runout the vehicle file gives (0.10–0.20°) was measured and removed
    for w in WHEELS:
        ro = proc.runout[w]
        assert math.hypot(ro.heading_runout_deg, ro.camber_runout_deg) == pytest.approx(
            rig.vehicle.runout_deg[w], abs=0.01)

    res = proc.result
    v = rig.vehicle
    for w in WHEELS:
        assert res.valid["toe_deg"][w] and res.valid["camber_deg"][w]
        assert res.toe_deg[w] == pytest.approx(v.toe_deg[w], abs=TOL_DEG)
        assert res.camber_deg[w] == pytest.approx(v.camber_deg[w], abs=TOL_DEG)
        assert 0 < res.sigma["toe_deg"][w] < 0.02  # known (the datasheet ARW and bias are configured) and small
    assert res.total_toe_deg["front"] == pytest.approx(v.toe_deg["FL"] + v.toe_deg["FR"], abs=TOL_DEG)
    assert res.total_toe_deg["rear"] == pytest.approx(v.toe_deg["RL"] + v.toe_deg["RR"], abs=TOL_DEG)
    assert res.thrust_angle_deg == pytest.approx((v.toe_deg["RL"] - v.toe_deg["RR"]) / 2, abs=TOL_DEG)

    # the stream: callbacks got readings, an iterator yields the live values, all valid and current
    assert len(via_callback) > 20 and via_callback[-1].valid
    # A stall of this loaded process (sensors and master share it) leaves a gap in the samples: a reading
    # is then honestly invalid for a moment (no samples, stillness unknown, settling again); nothing else
    # may make one invalid. So the stream is read until it has given 3 valid readings (at least 12 in all;
    # on an idle machine they are those 12), not for a fixed number that repeated stalls can fill.
    stream: list[LiveReading] = []
    with m.readings() as it:
        deadline = time.monotonic() + 120.0  # only against a hang
        while len(stream) < 12 or sum(r.valid for r in stream) < 3:
            assert time.monotonic() < deadline, [r.valid for r in stream]
            stream.append(it.get(timeout_s=2.0))
    timing = {"no samples", "stillness unknown: samples missing", "settling"}
    assert all(set(w.reasons) <= timing for r in stream for w in r.wheels.values() if not w.valid), [
        (w.wheel, w.reasons) for r in stream for w in r.wheels.values() if not w.valid]
    live = [r for r in stream if r.valid]
    assert len(live) >= 3 and live[-1].epoch > live[0].epoch
    assert live[-1].result.toe_deg["FL"] == pytest.approx(v.toe_deg["FL"], abs=TOL_DEG)
    assert all(lw.runout_compensated and lw.position == 1 for lw in live[-1].wheels.values())

    # events: each sensor configured, each calibration stored, every step done, nothing failed
    kinds = rig.kinds()
    assert kinds.count("node-configured") == 4 and kinds.count("calibration-stored") == 4
    done = [e.data["step"] for e in rig.events if e.kind.value == "step-done"]
    assert done == ["calibrate", "zero", "mount", "runout", "measure"]
    assert "step-failed" not in kinds and "node-lost" not in kinds
    st = m.stats()
    assert st.ingest.lost_frames == 0 and st.ingest.malformed == 0 and st.ingest.unknown == 0
    assert st.ingest.errors == 0 and st.ingest.sets > 100


def test_a_wheel_lost_and_back_mid_measurement(tmp_path: Path) -> None:
    # 50 Hz SYNC: the procedure also works at the lower rates UML needs
    rig = Rig(tmp_path, config=fast_config(sync_hz=50.0, heartbeat_ms=100, lost_after_periods=3.0))  # timed below
    try:
        m = rig.master
        first = m.run_procedure()
        before = m.reading()
        assert before is not None and before.valid
        k_before = np.array(m.node("FL").calibration.k)
        n_events = len(rig.events)

        rig.kill_sensor("FL")
        lost = rig.wait_event("node-lost", "FL", after=n_events)
        # marked lost once its heartbeat was missing for 3 periods (100 ms): never earlier (the rule). How soon
        # after is the supervisor's scheduling (10 ms ticks), a loaded machine's to stretch: no wall-clock bound
        # here, only one against a count gone wrong (a silence of several periods more)
        silent = lost.data.get("silent_s")
        assert silent is not None and 0.3 <= silent < 0.3 + 3.0
        r = rig.wait_reading(lambda r: not r.wheels["FL"].valid)
        assert "lost" in r.wheels["FL"].reasons or "no samples" in r.wheels["FL"].reasons
        # everything that depends on FL is invalid at once, the rest stays valid (a rear wheel may be invalid
        # for a moment after a stall of this loaded process, for a timing reason only: then a reading where
        # it is valid again, FL still away, shows the rear values)
        res = r.result
        assert not res.valid["toe_deg"]["FL"] and math.isnan(res.toe_deg["FL"])
        assert not res.valid["total_toe_deg"]["front"] and not res.valid["toe_thrust_deg"]["FL"]
        assert not res.valid["steering_wheel_angle_deg"]
        timing = {"no samples", "stillness unknown: samples missing", "settling"}
        assert all(set(r.wheels[w].reasons) <= timing for w in ("RL", "RR")), r.wheels
        if not (r.wheels["RL"].valid and r.wheels["RR"].valid):
            r = rig.wait_reading(lambda r: not r.wheels["FL"].valid and r.wheels["RL"].valid and r.wheels["RR"].valid)
        assert r.result.valid["total_toe_deg"]["rear"] and r.result.valid["thrust_angle_deg"]
        # and no later reading shows FL as valid while it is away
        with m.readings() as it:
            later = [it.get(timeout_s=2.0) for _ in range(5)]
        assert not any(x.wheels["FL"].valid for x in later)

        n_events = len(rig.events)
        rig.start_sensor("FL")  # reboots with the same state directory: NVM and world restored
        conf = rig.wait_event("node-configured", "FL", after=n_events)
        assert conf.data["calibrated"] is True
        assert np.allclose(conf.data["k"], k_before, atol=1e-6)  # REAL32 in NVM
        rig.wait_event("node-returned", "FL", after=n_events)
        rig.wait_event("re-anchored", "FL", after=n_events, timeout_s=15.0)
        back = rig.wait_reading(lambda r: r.valid, timeout_s=15.0)
        fl = back.wheels["FL"]
        assert fl.reanchored and fl.valid
        # it continues from its last valid heading: still the vehicle's toe, with a larger uncertainty
        assert back.result.toe_deg["FL"] == pytest.approx(rig.vehicle.toe_deg["FL"], abs=TOL_DEG)
        assert back.result.camber_deg["FL"] == pytest.approx(rig.vehicle.camber_deg["FL"], abs=TOL_DEG)
        # the returned gyro's drift is unknown until it has been still for a drift period: σ NaN = unknown
        known = rig.wait_reading(lambda r: r.valid and math.isfinite(r.result.sigma["toe_deg"]["FL"]), 10.0)
        assert known.result.sigma["toe_deg"]["FL"] > first.result.sigma["toe_deg"]["FL"]
        assert m.node("FL").boots == 1 and m.node("FL").losses == 1
        # and the measurement step works again
        again = m.measure()
        assert again.total_toe_deg["front"] == pytest.approx(
            rig.vehicle.toe_deg["FL"] + rig.vehicle.toe_deg["FR"], abs=TOL_DEG)
    finally:
        rig.close()
