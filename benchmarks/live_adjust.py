"""Live toe adjustment: does the master follow a tie-rod turn, and keep it out of the gyro drift estimate?

Pure numpy (no CAN): one simulated FL sensor (``toecan.sim``) fed straight into a
``WheelEstimator`` (the master's per-wheel estimator, configured with the grade's datasheet
figures). Per trial: zeroed in the fixture (4 s still, the reference, a 5 s dwell), carried to its
wheel (toe 0.25°), 4 s still, then the toe adjusted by −0.20° at the given rate, 3 s still, 3 s more
after the adjustment ends, and the final reading against the simulator's true toe. Two ways:

- ``frozen``: what the master does (``Procedure.adjust_toe``): ``begin_adjust`` before the turn,
  ``end_adjust`` after it, the drift rate frozen at its estimate from the still periods before;
- ``plain``: the estimator as before live adjustment existed: a slow turn passes the stationarity
  rule and is fitted as gyro drift.

Per grade and rate: p95 of |final toe error|, the fraction within 1.96σ (the stated 95% bound), and,
for ``frozen``, the p95 of the live value's distance from the truth ``live_lag_s`` (half the window)
before it during the turn.

    python benchmarks/live_adjust.py [--trials N] [--seed S] [--grades a,b] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from toecan.calibration import sensor_frame
from toecan.estimators import WheelEstimator
from toecan.sim import GRADES, SimulatedSensor

RATE_HZ = 100.0
WINDOW = 100  # a 1 s window (MasterConfig.quick's)
LAG_S = (WINDOW - 1) / (2 * RATE_HZ)
DELTA_DEG = -0.20
RATES_DEG_PER_MIN = (0.2, 6.0)


def trial(grade: str, rate_deg_per_min: float, freeze: bool, seed: int) -> tuple[float, float, float]:
    """(final toe error, its 1σ, p95 live-lag error during the turn) of one run (degrees)."""
    g = GRADES[grade]
    s = SimulatedSensor(grade=grade, seed=seed, rate_hz=RATE_HZ)
    est = WheelEstimator("FL", sensor_frame(s.k_true), window_samples=WINDOW, settle_s=1.0, min_drift_period_s=2.0,
                         arw_deg_per_rt_h=g.arw_deg_per_rt_h, bias_prior_deg_per_h=g.turn_on_bias_deg_per_h,
                         euler_noise_deg=g.euler_noise_deg, camber_source="gyro")
    lags: list[float] = []

    def feed(seconds: float, watch: tuple[float, float] | None = None) -> None:
        b = s.read(int(round(seconds * RATE_HZ)))
        for i, (t, e, a) in enumerate(zip(b.t_s.tolist(), b.euler_deg.tolist(), b.accel_g.tolist())):
            est.push(t, e, a)
            if watch is not None and i % 10 == 9 and watch[0] + 1.0 < t < watch[1]:
                r = est.reading()
                truth = s.true_toe_deg(t - LAG_S)
                if r.valid and truth is not None:
                    lags.append(abs(-r.heading_deg - truth))

    s.place_in_fixture(duration_s=1.5)
    feed(4.0)
    est.set_reference()
    feed(5.0)
    s.mount("FL", 0.25, -0.6, duration_s=1.5)
    feed(4.0)
    if freeze:
        est.begin_adjust()
    duration = abs(DELTA_DEG) / rate_deg_per_min * 60.0
    t0 = s.time_s
    s.adjust_toe(DELTA_DEG, duration)
    feed(duration + 3.0, watch=(t0, t0 + duration) if freeze else None)
    if freeze:
        est.end_adjust()
    feed(3.0)
    r = est.reading()
    truth = s.true_toe_deg()
    assert truth is not None
    return -r.heading_deg - truth, r.heading_sigma_deg, float(np.percentile(lags, 95)) if lags else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--seed", type=int, default=20261222)
    ap.add_argument("--grades", default="navigation,industrial,consumer")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = []
    t_start = time.monotonic()
    for grade in args.grades.split(","):
        for rate in RATES_DEG_PER_MIN:
            for freeze in (True, False):
                out = np.array([trial(grade, rate, freeze, args.seed + k) for k in range(args.trials)])
                err, sig, lag = out[:, 0], out[:, 1], out[:, 2]
                rows.append({
                    "grade": grade, "rate_deg_per_min": rate, "method": "frozen" if freeze else "plain",
                    "p95_error_deg": float(np.percentile(np.abs(err), 95)),
                    "median_sigma_deg": float(np.median(sig)),
                    "within_1_96_sigma": float(np.mean(np.abs(err) <= 1.96 * sig)),
                    "p95_live_lag_error_deg": float(np.nanmax(lag)) if freeze else None,
                    "trials": args.trials,
                })
    if args.json:
        print(json.dumps({"rows": rows}))
        return
    print(f"live adjustment −0.20° of toe, {args.trials} trials per row, seed {args.seed} "
          f"({time.monotonic() - t_start:.0f} s)")
    print("| grade | rate °/min | drift during the turn | p95 final error ° | median σ ° | within 1.96σ "
          "| live value vs truth half a window before, worst p95 ° |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        lag = "" if r["p95_live_lag_error_deg"] is None else f"{r['p95_live_lag_error_deg']:.4f}"
        print(f"| {r['grade']} | {r['rate_deg_per_min']:g} | {r['method']} | {r['p95_error_deg']:.4f} "
              f"| {r['median_sigma_deg']:.4f} | {r['within_1_96_sigma']:.2f} | {lag} |")


if __name__ == "__main__":
    main()
