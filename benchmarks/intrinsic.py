"""Intrinsic IMU calibration benchmark: the z-axis error of the recommended procedure before and after it.

Per trial a simulated unit of the grade (its own misalignment, gyro M, accelerometer
M_a and biases) is calibrated by the faces procedure (``toecan.intrinsic.faces_procedure``:
29 still poses on the level platform, 2 s each, turned and rolled over its edges
between them), then power-cycled and put through the recommended z-axis procedure of
``benchmarks/accuracy.py`` (reference, four CCW 90° turns, 2 s per pose). The five
poses are averaged from the raw orientation stream (before) and from the stream the
node corrects with the calibration (after), both at the bus resolution (INTEGER16
Euler PDO), and ``estimate_z_axis`` runs on each.

The error before is against the true housing normal in G; after, against the normal in
the calibrated frame G' (= U·G, U the rotation part of the gyro's I + M: the gauge of
``toecan.intrinsic``, in which the node's corrected orientations and accelerations are
both expressed, so the toe computed from them is unaffected by U).

The intrinsic fit uses the node's own samples (``quantize=False``: before the PDOs'
INTEGER16). The "bus input" row of each grade fits on bus-resolution samples instead
(what the simulated node receives from the simulator today).

``--z-variants GRADE|all``: instead, z-axis procedures (one direction round, back and forth) ×
z-axis estimators (``ESTIMATORS``: the poses independent, as before issue 10's drift work; the gyro
drift modelled from the capture windows; with the ARW's covariance between poses), with the
fraction of errors within the stated 2.45σ.

Also: the fit's parameters against the truth (|z| = |error| / stated σ over the 18
matrix and bias parameters; for honest σ about 95% fall within 1.96).

    python benchmarks/intrinsic.py [--trials N] [--seed S] [--quick]
    python benchmarks/intrinsic.py --z-variants all [--all-variants]   # procedures × z-axis estimators
"""

from __future__ import annotations

import argparse
import sys
import time
import zlib
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from accuracy import POSE_SAMPLES, SETTLE_S, TURN_S, pct  # noqa: E402

from toecan.calibration import CalibrationError, ZAxisEstimate, estimate_z_axis, quantisation_bias_deg  # noqa: E402
from toecan.estimators import window_estimate  # noqa: E402
from toecan.geometry import angle_between_deg  # noqa: E402
from toecan.intrinsic import calibrate_recording, faces_procedure, gauge_truth  # noqa: E402
from toecan.sim import ACCEL_LSB_G, EULER_LSB_DEG, GRADES, SimulatedSensor, quantize_accel_g, quantize_euler_deg  # noqa: E402
from toecan.sim.technician import record_still_poses  # noqa: E402

_R95 = float(np.sqrt(-2.0 * np.log(0.05)))  # the 2-D 95% radius in per-axis σ
TARGETS = {"consumer": 0.05, "industrial": 0.003, "navigation": 0.001}  # issue 10, z-axis p95 (°)


def five_poses(sensor: SimulatedSensor, corrector, turns: tuple[float, ...] = (90.0,) * 4,
               pose_samples: int = POSE_SAMPLES, turn_s: float = TURN_S
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The recommended procedure, every sample read: pose means of the raw and of the corrected stream (bus LSB).

    ``turns``: the turns after the reference (four CCW 90°: the recommended procedure). Also returns
    each pose's capture window (first and last sample time, s), for the drift model."""
    raw_poses, cor_poses, windows = [], [], []

    def take(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        b = sensor.read(n)
        return b.t_s, b.euler_deg, corrector.push_euler(b.euler_deg), b.accel_g

    take(int(SETTLE_S * sensor.rate_hz))
    for k in range(len(turns) + 1):
        if k:
            sensor.turn(turns[k - 1], duration_s=turn_s)
            take(int((turn_s + SETTLE_S) * sensor.rate_hz))
        t, raw, cor, acc = take(pose_samples)
        a = quantize_accel_g(acc)
        raw_poses.append(window_estimate(t, quantize_euler_deg(raw), a).euler_mean_deg)
        cor_poses.append(window_estimate(t, quantize_euler_deg(cor), a).euler_mean_deg)
        windows.append((t[0], t[-1]))
    return np.array(raw_poses), np.array(cor_poses), np.array(windows)


def run_grade(grade: str, trials: int, seed: int, bus_input: bool) -> dict[str, np.ndarray | float]:
    g = GRADES[grade]
    steps, closures = faces_procedure()
    before, after, apparent, zs, fit_s, chi2 = [], [], [], [], [], []
    for ss in np.random.SeedSequence([seed, 5, zlib.crc32(grade.encode())]).spawn(trials):
        sen = SimulatedSensor(g, seed=ss, quantize=False)
        rec = record_still_poses(sen, steps)
        b = rec.block
        e, a = b.euler_deg, b.accel_g
        lsb = {}
        if bus_input:
            e, a = quantize_euler_deg(e), quantize_accel_g(a)
            lsb = {"accel_lsb_g": ACCEL_LSB_G, "euler_lsb_deg": EULER_LSB_DEG}
        t0 = time.perf_counter()
        cal = calibrate_recording(b.t_s, e, a, rec.windows, closures=closures, arw_deg_per_rt_h=g.arw_deg_per_rt_h,
                                  **lsb)
        fit_s.append(time.perf_counter() - t0)
        chi2.append(cal.chi2_per_dof)
        M, M_a = sen.scale_factor_matrix, sen.accel_matrix
        C_g, C_a, U = gauge_truth(M, M_a)
        iu = np.triu_indices(3)
        zs.append(np.concatenate([((cal.gyro_matrix - C_g) / cal.gyro_matrix_sigma)[iu],
                                  ((cal.accel_matrix - C_a) / cal.accel_matrix_sigma).reshape(-1),
                                  (cal.accel_bias_g - sen.accel_bias_g) / cal.accel_bias_sigma_g]))
        # the field: a later power-on, then the z-axis calibration on the platform
        sen.power_on()
        raw_p, cor_p, _ = five_poses(sen, cal.orientation_corrector())
        k = sen.k_true
        est_b, est_a = estimate_z_axis(raw_p), estimate_z_axis(cor_p)
        before.append(angle_between_deg(est_b.k, k))
        apparent.append(angle_between_deg(est_b.k, (np.eye(3) + M) @ k))
        after.append(angle_between_deg(est_a.k, U @ k))
    z = np.abs(np.array(zs))
    return {"before": np.array(before), "after": np.array(after), "apparent": np.array(apparent),
            "within_1.96": float(np.mean(z < 1.96)), "max_z": float(z.max()), "fit_s": float(np.median(fit_s)),
            "chi2": float(np.median(chi2))}


Variant = tuple[str, tuple[float, ...], float, float]  # name, turns (deg), s per pose, s per turn
CCW4, ZIGZAG = (90.0,) * 4, (90.0, -180.0, 270.0, -180.0)  # headings 0, 90, 180, 270, 0 / 0, 90, −90, 180, 0
Z_VARIANTS: list[Variant] = [
    ("CCW 4×90° (recommended)", CCW4, 2.0, 1.0), ("CCW 4×90°, 4 s poses", CCW4, 4.0, 1.0),
    ("CCW 4×90°, fast", CCW4, 1.0, 0.5), ("CCW 8×90°", (90.0,) * 8, 2.0, 1.0), ("CCW 8×90°, fast", (90.0,) * 8, 1.0, 0.5),
    ("CCW 16×90°, fast", (90.0,) * 16, 1.0, 0.5), ("zigzag 0/90/−90/180/0", ZIGZAG, 2.0, 1.0),
    ("zigzag, fast", ZIGZAG, 1.0, 0.5), ("zigzag twice, fast", ZIGZAG * 2, 1.0, 0.5),
]


#: The z-axis estimators compared (issue 10): the poses taken as independent (before), the gyro drift
#: modelled (a constant bias ⊥ k, ``pose_windows_s``), and the drift with the ARW's covariance between
#: poses (GLS), its scale estimated from the residuals or known from the grade (Euler noise, bus LSB).
ESTIMATORS = ("independent poses", "drift", "drift + ARW GLS", "drift + ARW GLS, σ known")


SHORT_VARIANTS = ("CCW 4×90° (recommended)", "CCW 16×90°, fast", "zigzag 0/90/−90/180/0", "zigzag, fast",
                  "zigzag twice, fast")


def _estimate(name: str, grade: str, poses: np.ndarray, windows: np.ndarray, turns: tuple[float, ...],
              samples: int, matrix_sigma: np.ndarray, turn_windows: np.ndarray) -> ZAxisEstimate:
    """``matrix_sigma``: the intrinsic fit's 1σ of the gyro matrix, whose residual error the drift rows
    state in σ. ``turn_windows``: when each turn started and ended (the simulated technician's)."""
    g = GRADES[grade]
    if name == "independent poses":
        return estimate_z_axis(poses)
    kw: dict = {"pose_windows_s": windows, "planned_turns_deg": turns, "turn_windows_s": turn_windows,
                "gyro_matrix_sigma": matrix_sigma}
    if name == "drift":
        return estimate_z_axis(poses, **kw)
    kw["arw_deg_per_rt_h"] = g.arw_deg_per_rt_h
    if name == "drift + ARW GLS":
        return estimate_z_axis(poses, **kw)
    return estimate_z_axis(poses, sigma_deg=max(g.euler_noise_deg, 1e-6) / np.sqrt(samples),
                           pose_floor_deg=quantisation_bias_deg(g.euler_noise_deg, EULER_LSB_DEG), **kw)


def z_variants(grade: str, trials: int, seed: int, variants: list[Variant],
               estimators: tuple[str, ...] = ESTIMATORS[:1]) -> dict[tuple[Variant, str], tuple[np.ndarray, np.ndarray]]:
    """The z-axis error after the intrinsic calibration for other z-axis procedures (``Z_VARIANTS``).

    Per variant and estimator: the errors (°) and whether each lies within the stated 2.45σ."""
    g = GRADES[grade]
    steps, closures = faces_procedure()
    out: dict[tuple[Variant, str], tuple[list[float], list[bool]]] = {
        (v, e): ([], []) for v in variants for e in estimators}
    for ss in np.random.SeedSequence([seed, 5, zlib.crc32(grade.encode())]).spawn(trials):
        sen = SimulatedSensor(g, seed=ss, quantize=False)
        rec = record_still_poses(sen, steps)
        b = rec.block
        cal = calibrate_recording(b.t_s, b.euler_deg, b.accel_g, rec.windows, closures=closures,
                                  arw_deg_per_rt_h=g.arw_deg_per_rt_h)
        _, _, U = gauge_truth(sen.scale_factor_matrix, sen.accel_matrix)
        for v in variants:
            _, turns, pose_s, turn_s = v
            sen.power_on()
            n = int(round(pose_s * sen.rate_hz))
            _, cor_p, win = five_poses(sen, cal.orientation_corrector(), turns, n, turn_s)
            for name in estimators:
                try:
                    tw = np.stack([win[:-1, 1], win[:-1, 1] + turn_s], axis=1)
                    est = _estimate(name, grade, cor_p, win, turns, n, cal.gyro_matrix_sigma, tw)
                except CalibrationError:  # turns all one way: the drift is a tilt of the axis (no row)
                    continue
                err = angle_between_deg(est.k, U @ sen.k_true)
                out[(v, name)][0].append(err)
                out[(v, name)][1].append(err <= _R95 * est.sigma_deg)
    return {key: (np.array(e), np.array(c)) for key, (e, c) in out.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=None, help="trials per grade (default 40; --quick: 10)")
    ap.add_argument("--seed", type=int, default=20240601, help="master seed (default 20240601)")
    ap.add_argument("--quick", action="store_true", help="10 trials per grade")
    ap.add_argument("--z-variants", metavar="GRADE", help="instead: the z-axis p95 after the intrinsic calibration "
                    "for other z-axis procedures and estimators, on this grade (a comma list, or all)")
    ap.add_argument("--all-variants", action="store_true", help="with --z-variants: every procedure of Z_VARIANTS "
                    "(default: the recommended one and the back-and-forth ones)")
    args = ap.parse_args(argv)
    trials = args.trials if args.trials is not None else (10 if args.quick else 40)
    if trials < 1:
        ap.error("trials must be ≥ 1")
    print("# toecan intrinsic IMU calibration benchmark")
    print(f"command: {' '.join(['python', 'benchmarks/intrinsic.py'] + (sys.argv[1:] if argv is None else argv))}")
    print(f"seed {args.seed}; {trials} trials per row; numpy {np.__version__}")
    print()
    if args.z_variants:
        grades = ("consumer", "industrial", "navigation") if args.z_variants == "all" else args.z_variants.split(",")
        for grade in grades:
            if grade not in TARGETS:
                ap.error(f"unknown grade {grade!r} (consumer, industrial, navigation or all)")
        variants = Z_VARIANTS if args.all_variants else [v for v in Z_VARIANTS if v[0] in SHORT_VARIANTS]
        for grade in grades:
            res = z_variants(grade, trials, args.seed, variants, ESTIMATORS)
            print(f"z-axis error after the intrinsic calibration (29-pose fit), {grade}: the reference and the "
                  "turns; settle 0.5 s after each turn; INTEGER16 poses; against the normal in G'. 'within 2.45σ': "
                  "the fraction of errors inside the stated 95% bound (0.90–0.99 is honest).")
            print()
            print("| z-axis procedure | estimator | poses | total s | p50 ° | p95 ° | within 2.45σ | target p95 ° "
                  "| met |")
            print("|---|---|---|---|---|---|---|---|---|")
            for ((name, turns, pose_s, turn_s), est), (e, c) in res.items():
                if not e.size:
                    print(f"| {name} | {est} | {len(turns) + 1} | | not identifiable (turns all one way) | | | | |")
                    continue
                n = len(turns) + 1
                total = n * pose_s + (n - 1) * (turn_s + SETTLE_S) + SETTLE_S
                print(f"| {name} | {est} | {n} | {total:.1f} | {pct(e, 50):.5f} | {pct(e, 95):.5f} "
                      f"| {float(np.mean(c)):.3f} | {TARGETS[grade]:g} "
                      f"| {'yes' if pct(e, 95) <= TARGETS[grade] else 'no'} |")
                sys.stdout.flush()
            print()
        return 0
    print("z-axis error of the recommended 5-pose procedure (°): before = raw stream vs the true normal in G; "
          "after = the node's corrected stream vs the normal in the calibrated frame G'. 'vs apparent' = before, "
          "against (I + M)·k. Parameter |z|: the fit's 18 matrix/bias parameters against the truth in its gauge.")
    print()
    print("| grade | fit input | z-axis p50 before | p95 before | p95 before vs apparent | p50 after | p95 after "
          "| target p95 | met | params within 1.96σ | max |z| | median χ²/dof | median fit s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for grade in ("consumer", "industrial", "navigation"):
        for bus in (False, True):
            r = run_grade(grade, trials, args.seed, bus)
            p95a = pct(r["after"], 95)  # type: ignore[arg-type]
            print(f"| {grade} | {'bus (INTEGER16)' if bus else 'node raw'} | {pct(r['before'], 50):.5f} "  # type: ignore[arg-type]
                  f"| {pct(r['before'], 95):.5f} | {pct(r['apparent'], 95):.5f} | {pct(r['after'], 50):.5f} "  # type: ignore[arg-type]
                  f"| {p95a:.5f} | {TARGETS[grade]:g} | {'yes' if p95a <= TARGETS[grade] else 'no'} "
                  f"| {r['within_1.96']:.3f} | {r['max_z']:.2f} | {r['chi2']:.2f} | {r['fit_s']:.2f} |")
            sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
