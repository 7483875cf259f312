"""Accuracy benchmark: Monte Carlo of the z-axis calibration and of end-to-end toe.

Pure numpy (no CAN): simulated sensors from ``toecan.sim``, whose ``advance``
skips the time a sensor spends being carried, the estimators of
``toecan.calibration`` and ``toecan.estimators``, and ``toecan.alignment``.

Part 1, z-axis error: the angle between an estimated housing z-axis and the
simulator's truth, for Theorem 1 as published (±30° turns, single samples),
Theorem 1 on 2 s averages, ``estimate_z_axis`` on the same three poses, and
``estimate_z_axis`` on the recommended procedure: a reference pose, then four
counter-clockwise 90° turns (to +90, +180, +270 and back to 0/360), 2 s
(200 samples at 100 Hz) averaged at each of the five poses.

Part 3, long still periods: the open drift period keeps a bounded, evenly
thinned sub-series for its ARW estimate (at most 2 × 16384 samples, every
sample below that). For headings standing still 10 and 60 min (drift,
ARW random walk, white noise) per grade, the ARW estimate and the drift
rate's σ from the kept sub-series against ``fit_drift_period`` over all
samples (what the master computed before), and the all-samples estimate's
own scatter about the true ARW beside it.

Part 2, end-to-end toe: per trial a vehicle with random toe and camber and
four sensors, each calibrated by the recommended procedure, zeroed in the
fixture (10 s still there; the reference is its last 2 s), carried to its
wheel for the transfer time, then 10 s still on the wheel (the reading is its
last 2 s). Errors of total toe (both axles) and individual toe (all wheels)
against the truth, without drift correction, with the fitted drift, and with
the fitted drift shrunk by the datasheet bias prior. The ARW floor beside
each row is the p95 of the angle random walk alone between the reference and
the reading: 1.96·ARW·√Δt per wheel, √2 times that for total toe.

    python benchmarks/accuracy.py [--trials N] [--toe-trials N] [--seed S] [--quick]

Defaults (500 trials per row, transfers 15/60/180 s) take about 4–5 minutes on
a 2-core machine; ``--quick`` (40 trials, one transfer time) about 15 s.
"""

from __future__ import annotations

import argparse
import copy
import math
import sys
import time
import zlib
from dataclasses import dataclass

import numpy as np

from toecan.alignment import WHEELS, WheelReading, compute_alignment
from toecan.calibration import estimate_z_axis, sensor_frame, theorem1_z_axis
from toecan.estimators import EstimatorError, WheelEstimator, window_estimate
from toecan.geometry import angle_between_deg, unit
from toecan.sim import GRADES, SimulatedSensor

RATE_HZ = 100
POSE_SAMPLES = 200  # 2 s per pose
SETTLE_S = 0.5  # wait after a turn before averaging
TURN_S = 1.0
FIXTURE_S = 10.0
WHEEL_S = 10.0
MOUNT_S = 3.0
BAR_DEG = 0.02


def _grade_key(name: str) -> int:
    """A stable number per grade for seeding (adding a grade must not reshuffle the others' trials)."""
    return zlib.crc32(name.encode())


def pct(x: np.ndarray, q: float) -> float:
    return float(np.percentile(np.abs(x), q))


# ------------------------------------------------------------------ calibration


def pose(sensor: SimulatedSensor, samples: int) -> tuple[np.ndarray, float]:
    """Mean Euler set of the next ``samples`` and its standard error per axis (RMS over the three)."""
    b = sensor.read(samples)
    if samples == 1:
        return b.euler_deg[0], math.nan
    w = window_estimate(b.t_s, b.euler_deg, b.accel_g)
    return w.euler_mean_deg, float(np.sqrt(np.mean(w.sem_deg**2)))


def turn(sensor: SimulatedSensor, angle: float) -> None:
    sensor.turn(angle, duration_s=TURN_S)
    sensor.advance(TURN_S + SETTLE_S)


def recommended_poses(sensor: SimulatedSensor) -> tuple[np.ndarray, float]:
    """Reference, then four CCW 90° turns; 2 s averaged at each of the five poses."""
    sensor.advance(SETTLE_S)
    poses, sems = [], []
    for k in range(5):
        if k:
            turn(sensor, 90.0)
        e, s = pose(sensor, POSE_SAMPLES)
        poses.append(e)
        sems.append(s)
    return np.array(poses), float(np.sqrt(np.mean(np.square(sems))))


def apparent_axis(sensor: SimulatedSensor) -> np.ndarray:
    """The axis the gyro reports for turns about k: (I + M)·k with M its scale-factor/cross-axis matrix."""
    return unit((np.eye(3) + sensor.scale_factor_matrix) @ sensor.k_true)


@dataclass
class ZRow:
    method: str
    grade: str
    procedure: str
    err: np.ndarray
    err_apparent: np.ndarray | None = None
    sigma: np.ndarray | None = None
    sigma_noise: np.ndarray | None = None


def zaxis_rows(trials: int, seed: int, grades: list[str]) -> list[ZRow]:
    ss = np.random.SeedSequence([seed, 1])
    paper_seeds = ss.spawn(trials)
    t1_single, t1_avg, est3, sig3 = [], [], [], []
    for s in paper_seeds:
        # ±30° on the "paper" grade: white noise only; the same sensor run gives single and averaged poses.
        sen = SimulatedSensor("paper", seed=s)
        sen.advance(SETTLE_S)
        ref_avg, _ = pose(sen, POSE_SAMPLES)
        turn(sen, 30.0)
        e1_single, _ = pose(sen, 1)
        e1_avg, s1 = pose(sen, POSE_SAMPLES)
        turn(sen, -60.0)
        e2_single, _ = pose(sen, 1)
        e2_avg, s2 = pose(sen, POSE_SAMPLES)
        k = sen.k_true
        t1_single.append(angle_between_deg(theorem1_z_axis(e1_single, e2_single), k))
        t1_avg.append(angle_between_deg(theorem1_z_axis(e1_avg, e2_avg), k))
        est = estimate_z_axis(np.array([ref_avg, e1_avg, e2_avg]), sigma_deg=math.hypot(s1, s2) / math.sqrt(2))
        est3.append(angle_between_deg(est.k, k))
        sig3.append(est.sigma_deg)
    rows = [
        ZRow("Theorem 1 (published)", "paper", "±30°, single samples", np.array(t1_single)),
        ZRow("Theorem 1", "paper", "±30°, 2 s averages", np.array(t1_avg)),
        ZRow("estimate_z_axis", "paper", "0/±30°, 2 s averages", np.array(est3), None, np.array(sig3), np.array(sig3)),
    ]
    for g in grades:
        errs, errs_app, sigs, sigs_noise = [], [], [], []
        for s in np.random.SeedSequence([seed, 2, _grade_key(g)]).spawn(trials):
            sen = SimulatedSensor(g, seed=s)
            poses, sem = recommended_poses(sen)
            est = estimate_z_axis(poses)  # σ from the residuals (2N − 4 = 6 dof)
            errs.append(angle_between_deg(est.k, sen.k_true))
            errs_app.append(angle_between_deg(est.k, apparent_axis(sen)))
            sigs.append(est.sigma_deg)
            # what σ would be from the pose noise alone (σ scales with the pose noise)
            sigs_noise.append(est.sigma_deg * sem / est.sigma_pose_deg if est.sigma_pose_deg > 0 else math.nan)
        rows.append(ZRow("estimate_z_axis", g, "0/90/180/270/360°, 2 s", np.array(errs), np.array(errs_app),
                         np.array(sigs), np.array(sigs_noise)))
    return rows


def print_zaxis(rows: list[ZRow]) -> None:
    ref = pct(rows[0].err, 95)
    print("| method | grade | procedure | p50 ° | p95 ° | p95 vs apparent axis ° | median σ ° | within 2.45σ "
          "| median σ from pose noise ° | within 2.45σ (pose noise) | p95 published / p95 this |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        app = "" if r.err_apparent is None else f"{pct(r.err_apparent, 95):.5f}"
        # Coverage against the axis the gyro can see (the apparent one) where it differs from the truth.
        e = r.err if r.err_apparent is None else r.err_apparent
        sig = cov = sig_n = cov_n = ""
        if r.sigma is not None:
            sig, cov = f"{np.median(r.sigma):.5f}", f"{np.mean(e < 2.45 * r.sigma):.3f}"
        if r.sigma_noise is not None:
            sig_n, cov_n = f"{np.nanmedian(r.sigma_noise):.5f}", f"{np.mean(e < 2.45 * r.sigma_noise):.3f}"
        ratio = f"{ref / pct(r.err, 95):.1f}×" if r.grade == "paper" else ""
        print(f"| {r.method} | {r.grade} | {r.procedure} | {pct(r.err, 50):.5f} | {pct(r.err, 95):.5f} | {app} "
              f"| {sig} | {cov} | {sig_n} | {cov_n} | {ratio} |")


# ------------------------------------------------------------------------ toe


@dataclass
class ToeRow:
    grade: str
    transfer_s: float
    mode: str
    total: np.ndarray
    indiv: np.ndarray
    total_sigma: np.ndarray
    floor_dt_s: float


MODES = ("no drift correction", "drift fit", "drift fit + bias prior")


def toe_rows(
    trials: int, seed: int, grades: list[str], transfers: list[float], rejected: dict[str, int]
) -> list[ToeRow]:
    """One simulated run per wheel serves every transfer time: calibrate, zero in the fixture, mount, and
    read a still block at each transfer time; each transfer time has its own estimator, fed only the
    fixture block and its own wheel block (the sensor sits on the wheel in between, unseen)."""
    transfers = sorted(transfers)
    rows: list[ToeRow] = []
    for g in grades:
        grade = GRADES[g]
        tot = {(T, m): [] for T in transfers for m in MODES}
        ind = {(T, m): [] for T in transfers for m in MODES}
        tsig = {(T, m): [] for T in transfers for m in MODES}
        dts: dict[float, list[float]] = {T: [] for T in transfers}
        for trial_ss in np.random.SeedSequence([seed, 3, _grade_key(g)]).spawn(trials):
            truth_ss, *wheel_ss = trial_ss.spawn(5)
            rng = np.random.default_rng(truth_ss)
            toe_true = {w: float(rng.uniform(-0.3, 0.3)) for w in WHEELS}
            camber_true = {w: float(rng.uniform(-1.5, 0.5)) for w in WHEELS}
            readings = {(T, m): {} for T in transfers for m in MODES}
            for w, s in zip(WHEELS, wheel_ss):
                sen = SimulatedSensor(g, seed=s)
                poses, _ = recommended_poses(sen)
                frame = sensor_frame(estimate_z_axis(poses).k)
                sen.place_in_fixture(duration_s=2.0)
                sen.advance(2.0 + SETTLE_S)
                fixture = sen.read(int(FIXTURE_S * RATE_HZ))
                t_end_fixture = sen.time_s
                sen.mount(w, toe_true[w], camber_true[w], duration_s=MOUNT_S)
                zeroed = WheelEstimator(w, frame, arw_deg_per_rt_h=grade.arw_deg_per_rt_h,
                                        bias_prior_deg_per_h=grade.turn_on_bias_deg_per_h)
                try:
                    zeroed.push_block(fixture.t_s, fixture.euler_deg, fixture.accel_g)
                    zeroed.set_reference()
                except EstimatorError as exc:
                    zeroed_error: EstimatorError | None = exc
                else:
                    zeroed_error = None
                for T in transfers:
                    sen.advance(t_end_fixture + T - sen.time_s)
                    block = sen.read(int(WHEEL_S * RATE_HZ))
                    est = copy.deepcopy(zeroed)  # the same zeroing, seen by one estimator per transfer time
                    try:
                        if zeroed_error is not None:
                            raise zeroed_error
                        est.push_block(block.t_s, block.euler_deg, block.accel_g)
                    except EstimatorError as exc:  # a still block judged not still: the wheel has no reading
                        rejected[g] = rejected.get(g, 0) + 1
                        print(f"  rejected {g} {w} T={T:g} s: {exc}", file=sys.stderr)
                        for m in MODES:
                            readings[(T, m)][w] = WheelReading.missing()
                        continue
                    readings[(T, MODES[0])][w] = est.reading(drift_correction=False)
                    readings[(T, MODES[1])][w] = est.reading(drift_correction=True, use_prior=False)
                    readings[(T, MODES[2])][w] = est.reading(drift_correction=True, use_prior=True)
                    assert est.t_ref_s is not None
                    dts[T].append(est.window.estimate().t_mean_s - est.t_ref_s)
            for (T, m), wheel_readings in readings.items():
                res = compute_alignment(wheel_readings)
                for a, (l, r) in (("front", ("FL", "FR")), ("rear", ("RL", "RR"))):
                    if res.valid["total_toe_deg"][a]:
                        tot[(T, m)].append(res.total_toe_deg[a] - (toe_true[l] + toe_true[r]))
                        tsig[(T, m)].append(res.sigma["total_toe_deg"][a])
                for w in WHEELS:
                    if res.valid["toe_deg"][w]:
                        ind[(T, m)].append(res.toe_deg[w] - toe_true[w])
        for T in transfers:
            for m in MODES:
                rows.append(ToeRow(g, T, m, np.array(tot[(T, m)]), np.array(ind[(T, m)]),
                                   np.array(tsig[(T, m)]), float(np.mean(dts[T]))))
    return rows


def print_toe(rows: list[ToeRow]) -> None:
    print("| grade | transfer s | drift | total toe p50 ° | total toe p95 ° | ARW floor total p95 ° "
          "| indiv toe p50 ° | indiv toe p95 ° | ARW floor indiv p95 ° | total within 1.96σ | p95 ≤ 0.02° |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        q = GRADES[r.grade].arw_deg_per_rt_h / 60.0
        floor_ind = 1.96 * q * math.sqrt(r.floor_dt_s)
        floor_tot = math.sqrt(2.0) * floor_ind
        cover = np.mean(np.abs(r.total) < 1.96 * r.total_sigma)
        ok = "yes" if pct(r.total, 95) <= BAR_DEG else "no"
        print(f"| {r.grade} | {r.transfer_s:g} | {r.mode} | {pct(r.total, 50):.4f} | {pct(r.total, 95):.4f} "
              f"| {floor_tot:.4f} | {pct(r.indiv, 50):.4f} | {pct(r.indiv, 95):.4f} | {floor_ind:.4f} "
              f"| {cover:.3f} | {ok} |")


# ------------------------------------------------------------------------ long still periods


@dataclass
class LongRow:
    grade: str
    minutes: float
    kept: int
    q_rel: np.ndarray  # ARW from the kept sub-series / from all samples − 1
    sigma_rel: np.ndarray  # drift-rate σ, likewise
    rate_diff: np.ndarray  # drift rate, kept − all (°/s): the line is exact
    q_scatter: np.ndarray  # ARW from all samples / true − 1
    q_kept_scatter: np.ndarray  # ARW from the kept sub-series / true − 1


def long_rows(trials: int, seed: int, grades: list[str], minutes: list[float]) -> list[LongRow]:
    from toecan.estimators import DriftEstimator, fit_drift_period
    from toecan.estimators.drift import _OpenPeriod

    rows = []
    for g in grades:
        grade = GRADES[g]
        q = grade.arw_deg_per_rt_h / 60.0
        white = math.hypot(grade.euler_noise_deg, (180.0 / 32768.0) / math.sqrt(12.0))  # noise and the bus LSB
        for m in minutes:
            n = int(m * 60 * RATE_HZ)
            q_rel, s_rel, r_diff, scatter, kscatter, kept = [], [], [], [], [], 0
            for ss in np.random.SeedSequence([seed, 4, _grade_key(g), int(m)]).spawn(trials):
                rng = np.random.default_rng(ss)
                t = 1.7e9 + np.arange(n) / RATE_HZ + rng.normal(0.0, 1e-4, n)  # SYNC jitter
                bias = rng.normal(0.0, grade.turn_on_bias_deg_per_h / 3600.0)
                h = bias * (t - t[0]) + np.cumsum(rng.normal(0.0, q / math.sqrt(RATE_HZ), n)) + rng.normal(0.0, white, n)
                est = DriftEstimator(None, min_duration_s=1.0, trim_s=0.0)
                period: _OpenPeriod = est._period
                for tk, hk in zip(t.tolist(), h.tolist()):
                    period.add(tk, hk)
                est._version += 1
                got = est._open_period()
                ref = fit_drift_period(t, h)
                assert got is not None
                kept = len(period.t)
                q_rel.append(got.arw_deg_per_rt_h / ref.arw_deg_per_rt_h - 1.0 if ref.arw_deg_per_rt_h else 0.0)
                s_rel.append(got.sigma_deg_per_s / ref.sigma_deg_per_s - 1.0)
                r_diff.append(got.rate_deg_per_s - ref.rate_deg_per_s)
                scatter.append(ref.arw_deg_per_rt_h / grade.arw_deg_per_rt_h - 1.0)
                kscatter.append(got.arw_deg_per_rt_h / grade.arw_deg_per_rt_h - 1.0)
            rows.append(LongRow(g, m, kept, np.array(q_rel), np.array(s_rel), np.array(r_diff), np.array(scatter),
                                np.array(kscatter)))
    return rows


def print_long(rows: list[LongRow]) -> None:
    print("| grade | still min | samples | kept | ARW kept vs all p50 | p95 | rate σ kept vs all p95 "
          "| rate kept − all max °/s | ARW all vs true p50 | p95 | ARW kept vs true p50 | p95 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r.grade} | {r.minutes:g} | {int(r.minutes * 60 * RATE_HZ)} | {r.kept} | {pct(r.q_rel, 50):.2%} "
              f"| {pct(r.q_rel, 95):.2%} | {pct(r.sigma_rel, 95):.2%} | {np.max(np.abs(r.rate_diff)):.1e} "
              f"| {pct(r.q_scatter, 50):.0%} | {pct(r.q_scatter, 95):.0%} "
              f"| {pct(r.q_kept_scatter, 50):.0%} | {pct(r.q_kept_scatter, 95):.0%} |")


# ------------------------------------------------------------------------ main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=None, help="trials per row (default 500; --quick: 40)")
    ap.add_argument("--seed", type=int, default=20240601, help="master seed (default 20240601)")
    ap.add_argument("--quick", action="store_true", help="smoke run: few trials, one transfer time")
    ap.add_argument("--toe-trials", type=int, default=None, help="trials per toe row (default: --trials)")
    args = ap.parse_args(argv)
    trials = args.trials if args.trials is not None else (40 if args.quick else 500)
    toe_trials = args.toe_trials if args.toe_trials is not None else trials
    if trials < 1 or toe_trials < 1:
        ap.error("trials must be ≥ 1")
    z_grades = ["paper", "consumer", "industrial", "navigation"]
    toe_grades = ["consumer", "industrial", "navigation"]
    transfers = [60.0] if args.quick else [15.0, 60.0, 180.0]

    print("# toecan accuracy benchmark")
    print(f"command: {' '.join(['python', 'benchmarks/accuracy.py'] + sys.argv[1:] if argv is None else argv)}")
    print(f"seed {args.seed}; {trials} trials per z-axis row, {toe_trials} per toe row; numpy {np.__version__}")
    print()
    t0 = time.perf_counter()
    print("## z-axis calibration: angle between the estimated and the true housing z-axis")
    print()
    print("Recommended procedure: reference, then four CCW 90° turns (to +90, +180, +270, back to 0), 2 s "
          f"({POSE_SAMPLES} samples at {RATE_HZ} Hz) averaged per pose. 'paper' = 0.01° white noise per Euler "
          "sample and nothing else. σ: per tangential axis, estimated from the residuals (6 dof: for pure white "
          "noise 87.5% fall within 2.45σ, the F(2, 6) law), or from the poses' standard errors (95% expected). "
          "The apparent axis (I + M)·k is what a gyro with scale-factor/cross-axis matrix M reports for turns "
          "about k; coverage is judged against it.")
    print()
    print_zaxis(zaxis_rows(trials, args.seed, z_grades))
    t1 = time.perf_counter()
    print()
    print(f"({t1 - t0:.0f} s)")
    print()
    print("## end-to-end toe error (degrees)")
    print()
    print(f"Per trial: toe U(−0.3°, 0.3°) and camber U(−1.5°, 0.5°) per wheel; each sensor calibrated as above, "
          f"{FIXTURE_S:g} s still in the fixture (reference = last 2 s), carried for the transfer time, "
          f"{WHEEL_S:g} s still on the wheel (reading = last 2 s). Drift fitted on both still periods with the "
          "grade's ARW; the prior is the grade's turn-on bias. ARW floor = p95 of ARW·√Δt alone "
          "(Δt = reference to reading). Total toe pools both axles.")
    print()
    rejected: dict[str, int] = {}
    print_toe(toe_rows(toe_trials, args.seed, toe_grades, transfers, rejected))
    print()
    n_blocks = toe_trials * len(transfers) * 4
    print("Wheels without a reading (a still block judged not still): "
          + ", ".join(f"{g} {rejected.get(g, 0)}/{n_blocks}" for g in toe_grades))
    t2 = time.perf_counter()
    print(f"({t2 - t1:.0f} s)")
    print()
    print("## long still periods: the ARW estimate from the open period's kept samples (bounded memory)")
    print()
    long_trials = 8 if args.quick else max(toe_trials // 10, 20)
    minutes = [10.0, 60.0]
    print(f"{long_trials} trials per row: a heading standing still (turn-on bias, the grade's ARW random walk, "
          "its Euler noise and the bus LSB as white noise, 0.1 ms SYNC jitter) at 100 Hz; the open period keeps at "
          "most 2 × 16384 of its samples. 'kept vs all': the estimate from the kept sub-series against "
          "fit_drift_period over every sample (the figures before); 'vs true': each estimate's scatter about the true ARW.")
    print()
    print_long(long_rows(long_trials, args.seed, toe_grades, minutes))
    print(f"({time.perf_counter() - t2:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
