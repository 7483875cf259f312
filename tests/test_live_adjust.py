"""Live toe adjustment (issue 15): a tie rod turned while the master measures.

Three claims, each proved on simulated time (no wall-clock asserts):

- the live reading follows the turn within its stated latency (the window's mean: the truth
  ``live_lag_s`` before the reading);
- the drift estimator does not absorb a slow turn (0.2°/min, below the stationarity limits) as gyro
  drift: during the adjustment the drift rate is frozen;
- the reading after the adjustment is within the accuracy target (0.02° at the best grade) and its σ.

The estimator-level runs feed ``toecan.sim`` samples straight into a ``WheelEstimator`` (cheap, exact
clocks); one end-to-end run drives the master's ``adjust_toe`` step over the virtual bus.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

from test_master_rig import Rig
from toecan.calibration import sensor_frame
from toecan.estimators import WheelEstimator
from toecan.master import Action, Instruction, MasterConfig, SimOperator
from toecan.protocol import LiveAdjustSub, SimAction, SimObject
from toecan.sim import GRADES, SimStateError, SimulatedSensor

RATE_HZ = 100.0
WINDOW = 100  # samples: a 1 s window, its mean 0.495 s behind its newest sample
LAG_S = (WINDOW - 1) / (2 * RATE_HZ)
TARGET_DEG = 0.02  # the accuracy target (camera aligners reach ±0.02°: the product brief's bar)


class _Run:
    """One FL sensor zeroed in the fixture, dwelling, carried to its wheel (toe 0.25°), then a toe adjustment
    of ``delta`` over ``duration_s``; readings every 10th sample, with the truth at their time."""

    def __init__(self, grade: str, delta: float, duration_s: float, *, freeze: bool, seed: int = 3) -> None:
        g = GRADES[grade]
        s = self.sensor = SimulatedSensor(grade=grade, seed=seed, rate_hz=RATE_HZ)
        self.est = WheelEstimator("FL", sensor_frame(s.k_true), window_samples=WINDOW, settle_s=1.0,
                                  min_drift_period_s=2.0, arw_deg_per_rt_h=g.arw_deg_per_rt_h,
                                  bias_prior_deg_per_h=g.turn_on_bias_deg_per_h, euler_noise_deg=g.euler_noise_deg,
                                  camber_source="gyro")
        self.trace: list[tuple[float, float, float, bool]] = []  # t, live toe (FL: −heading), σ, valid
        s.place_in_fixture(duration_s=1.5)
        self.feed(4.0)
        self.est.set_reference()
        self.feed(5.0)
        s.mount("FL", 0.25, -0.6, duration_s=1.5)
        self.feed(4.0)
        self.rate_before = self.est.drift.estimate()[0]
        self.before = self.est.reading()
        if freeze:
            self.est.begin_adjust()
        self.t_adjust = s.time_s
        s.adjust_toe(delta, duration_s)
        self.trace.clear()
        self.feed(duration_s + 3.0)
        self.adjust_trace = list(self.trace)
        if freeze:
            self.est.end_adjust()
        self.feed(3.0)
        self.after = self.est.reading()
        self.rate_after = self.est.drift.estimate()[0]
        self.truth_after = s.true_toe_deg()

    def feed(self, seconds: float) -> None:
        b = self.sensor.read(int(round(seconds * RATE_HZ)))
        for i, (t, e, a) in enumerate(zip(b.t_s.tolist(), b.euler_deg.tolist(), b.accel_g.tolist())):
            self.est.push(t, e, a)
            if i % 10 == 9:
                r = self.est.reading()
                self.trace.append((t, -r.heading_deg, r.heading_sigma_deg, r.valid))

    def truth(self, t_s: float) -> float:
        toe = self.sensor.true_toe_deg(t_s)
        assert toe is not None
        return toe


@pytest.fixture(scope="module")
def slow() -> dict[bool, _Run]:
    """The hard case, 0.2°/min (−0.2° over 60 s), with the drift frozen during the turn and without."""
    return {freeze: _Run("navigation", -0.2, 60.0, freeze=freeze) for freeze in (True, False)}


def test_a_slow_turn_is_below_the_stationarity_limits_and_without_freezing_it_is_taken_for_drift(slow) -> None:
    plain = slow[False]
    # the sensor never looks as if it moved: every reading of the turn is valid and "still"
    assert all(valid for _, _, _, valid in plain.adjust_trace)
    # part of the turn's 0.0033 °/s went into the drift rate: far beyond the navigation gyro's bias (0.0035 °/h,
    # whose prior holds the fit back) ...
    assert abs(plain.rate_after - plain.rate_before) > 30 * GRADES["navigation"].turn_on_bias_deg_per_h / 3600
    # ... and the reading after it is off by many of its σ: what the freeze prevents
    err = plain.after.heading_deg * -1 - plain.truth_after
    assert abs(err) > 5 * plain.after.heading_sigma_deg


def test_with_the_drift_frozen_a_slow_turn_is_not_absorbed_and_the_final_toe_is_within_target(slow) -> None:
    run = slow[True]
    assert run.truth_after == pytest.approx(0.05)
    # the drift rate after the adjustment is the one from before it (the gyro's, not the turn's)
    assert abs(run.rate_after - run.rate_before) < 0.02 * 0.2 / 60.0
    assert run.after.valid
    err = -run.after.heading_deg - run.truth_after
    assert abs(err) <= TARGET_DEG and abs(err) <= 3 * run.after.heading_sigma_deg
    # the frozen rate's σ still grows with the time since the reference (honest, not frozen too)
    assert run.after.heading_sigma_deg > run.before.heading_sigma_deg
    # and the live value followed the whole way: the truth of LAG_S before each reading
    live = [(t, v, s) for t, v, s, ok in run.adjust_trace if ok and t > run.t_adjust + 1.0]
    assert len(live) > 500
    worst = max(abs(v - run.truth(t - LAG_S)) for t, v, _ in live)
    assert worst <= TARGET_DEG / 4


@pytest.fixture(scope="module")
def fast() -> _Run:
    """A brisk turn, 6°/min (+0.3° over 3 s): faster than the stationarity limits allow."""
    return _Run("navigation", 0.3, 3.0, freeze=True)


def test_the_live_value_follows_a_brisk_turn_half_a_window_late_and_stays_valid(fast) -> None:
    during = [(t, v, ok) for t, v, _, ok in fast.adjust_trace if fast.t_adjust + 1.0 < t < fast.t_adjust + 3.0]
    assert during and all(ok for _, _, ok in during)  # valid although the detector says "moving"
    lagged = max(abs(v - fast.truth(t - LAG_S)) for t, v, _ in during)
    now = min(abs(v - fast.truth(t)) for t, v, _ in during)
    assert lagged <= 0.002  # the window's mean is the truth LAG_S ago ...
    assert now >= 0.8 * 0.1 * LAG_S  # ... not the truth now (0.1 °/s × 0.495 s behind)
    err = -fast.after.heading_deg - fast.truth_after
    assert fast.after.valid and abs(err) <= TARGET_DEG and abs(err) <= 3 * fast.after.heading_sigma_deg


def test_without_an_adjustment_a_brisk_turn_makes_the_reading_invalid() -> None:
    s = SimulatedSensor(grade="navigation", seed=5, rate_hz=RATE_HZ)
    est = WheelEstimator("FR", sensor_frame(s.k_true), window_samples=WINDOW, settle_s=1.0)
    s.place_in_fixture(duration_s=0.5)
    s.read(300)
    s.mount("FR", 0.1, -0.5, duration_s=0.5)
    b = s.read(300)
    est.push_block(b.t_s[-150:], b.euler_deg[-150:], b.accel_g[-150:])
    est.set_reference()
    s.adjust_toe(0.3, 3.0)
    b = s.read(200)
    for t, e, a in zip(b.t_s.tolist(), b.euler_deg.tolist(), b.accel_g.tolist()):
        est.push(t, e, a)
    assert not est.follows and not est.reading().valid


# -- the simulator ------------------------------------------------------------------------------------


def test_adjust_toe_turns_the_wheel_and_its_sensor_about_its_steering_axis_at_a_steady_rate() -> None:
    s = SimulatedSensor(grade="ideal", seed=1, rate_hz=RATE_HZ)
    with pytest.raises(SimStateError, match="on a wheel"):
        s.adjust_toe(0.1, 1.0)
    s.mount("FR", 0.07, -0.45, duration_s=0.5)
    s.read(100)
    h0, t0 = s.heading_deg, s.time_s
    s.adjust_toe(-0.2, 4.0)
    assert s.true_toe_deg(t0 + 1.0) == pytest.approx(0.07 - 0.05)  # steady: a quarter of the way after 1 s of 4
    s.read(500)
    assert s.true_toe_deg() == pytest.approx(-0.13) and s.wheel_truth is not None
    assert s.wheel_truth.toe_deg == pytest.approx(-0.13) and s.place.toe_adjusted_deg == pytest.approx(-0.2)
    assert s.heading_deg - h0 == pytest.approx(-0.2)  # a right wheel: h = +toe
    assert s.wheel_truth.camber_deg == pytest.approx(-0.45)  # no caster (an upright axis): camber unchanged
    # a front wheel with caster turns about its tilted steering axis: toe exactly as asked, camber with caster
    s.mount("FL", 0.25, -0.6, caster_deg=5.9, sai_deg=12.8, duration_s=0.5)
    s.read(100)
    s.adjust_toe(-0.2, 2.0)
    s.read(300)
    assert s.true_toe_deg() == pytest.approx(0.05, abs=1e-12)
    assert s.true_camber_deg() - (-0.6) == pytest.approx(math.sin(math.radians(5.9)) * 0.2, rel=0.05)
    with pytest.raises(ValueError, match="adjusted toe"):
        s.adjust_toe(10.0, 1.0)  # to 10.05°: beyond the simulator's ±10°


# -- the operator -------------------------------------------------------------------------------------


def test_the_adjust_instruction_prompts_in_words_and_the_sim_technician_turns_at_its_rate() -> None:
    ins = Instruction(Action.ADJUST_TOE, ("FL",), -0.18, "adjust", 0, target_deg=0.05, tolerance_deg=0.10)
    assert ins.text.startswith("Turn FL's tie rod until the live toe is in the green band (+0.05° ± 0.10°)")
    assert "-0.18°" in ins.text

    writes: list[tuple[str, int, int, float]] = []

    class Sdo:
        def sdo_write(self, wheel: str, index: int, subindex: int, fmt: str, value: float) -> None:
            writes.append((wheel, index, subindex, value))

        def sdo_read(self, wheel: str, index: int, subindex: int, fmt: str) -> int:
            return 0

    SimOperator(Sdo(), adjust_deg_per_min=0.2, poll_s=0.0).perform(ins)
    assert (("FL", SimObject.ACTION, 2, -0.18) in writes and ("FL", SimObject.ACTION, 3, pytest.approx(54.0)) in writes)
    assert writes[-1] == ("FL", SimObject.ACTION, 1, SimAction.ADJUST_TOE)
    with pytest.raises(ValueError, match="adjust_deg_per_min"):
        SimOperator(Sdo(), adjust_deg_per_min=0.0)
    assert MasterConfig.quick(window_s=2.0).live_lag_s == pytest.approx(0.995)
    assert MasterConfig.quick(window_s=2.0).live_latency_s == pytest.approx(1.095)



# -- end to end: the master's adjust step on the virtual bus ---------------------------------------------


@pytest.mark.slow
def test_the_master_follows_a_slow_live_adjustment_without_taking_it_for_drift(tmp_path: Path) -> None:
    """One shared run: the whole procedure, then FL's toe +0.1° at 0.2°/min (30 s) while the master measures."""
    rig = Rig(tmp_path)  # navigation grade, the datasheet figures, 0.5 s windows
    try:
        m = rig.master
        m.operator = SimOperator(m, turn_s=0.5, transfer_s=0.5, mount_s=0.5, roll_s=0.5, adjust_deg_per_min=0.2)
        m.run_procedure(calibrate=True)
        cfg = m.config
        node = rig.sims["FL"].nodes["FL"]
        off_s = time.time() - node.source_time_s()  # bus time (SYNC timestamps) − the simulator's clock
        live: list[tuple[float, bool, bool, float, float]] = []
        remove = m.on_reading(lambda r: live.append((r.t_s, r.wheels["FL"].valid, r.wheels["FL"].adjusting,
                                                     r.result.toe_deg["FL"], r.result.sigma["toe_deg"]["FL"])))
        latest = m.reading()
        assert latest is not None
        rate_before = latest.wheels["FL"].drift_deg_per_s
        # the demo vehicle's FL: toe 0.05°, thrust +0.02°, so 0.03° against the thrust line; into 0.13 ± 0.02
        res = m.adjust_toe("FL", 0.13, 0.02)
        remove()
        truth = float(m.sdo_read("FL", SimObject.LIVE_ADJUST, LiveAdjustSub.TRUE_TOE, "f"))
        assert res.asked_deg == pytest.approx(0.10, abs=0.005)
        assert truth == pytest.approx(0.05 + res.asked_deg, abs=1e-5)
        assert float(m.sdo_read("FL", SimObject.LIVE_ADJUST, LiveAdjustSub.ADJUSTED, "f")) == pytest.approx(res.asked_deg)
        # 1. the live reading followed the turn, the truth of live_lag_s before each reading
        sensor = rig.sensor("FL")
        during = [(t, toe, s) for t, ok, adj, toe, s in live if ok and adj]
        assert len(during) > 100
        worst = max(abs(toe - float(sensor.true_toe_deg(t - off_s - cfg.live_lag_s))) - 3 * s for t, toe, s in during)
        assert worst <= 0.002
        span = max(toe for _, toe, _ in during) - min(toe for _, toe, _ in during)
        assert span >= 0.8 * res.asked_deg  # it moved with the tie rod, valid all along
        # 2. the turn did not go into the drift rate (it would be 0.0033 °/s)
        rate_after = res.reading.wheels["FL"].drift_deg_per_s
        assert abs(rate_after - rate_before) < 0.02 * 0.2 / 60.0
        assert not res.reading.wheels["FL"].adjusting
        # 3. the reading after is within the accuracy target and its σ, and in the band
        err = res.after.toe_deg["FL"] - truth
        assert abs(err) <= TARGET_DEG and abs(err) <= 3 * res.after.sigma["toe_deg"]["FL"]
        assert res.in_band and res.toe_before_deg == pytest.approx(0.03, abs=TARGET_DEG)
    finally:
        rig.close()
