"""Accuracy benchmark of caster and SAI (issue 15): both methods of ``toecan.steering`` against the truth.

Pure numpy (no CAN): per trial one front wheel (FL and FR alternately) with a random steering axis
(caster 2–8°, SAI 8–16°), toe, camber and 0.15° of clamp runout, and one simulated sensor of the grade
(``toecan.sim``) that goes through the product's procedure:

1. the z-axis calibration on a platform tilted 0.3° (``accuracy.calibrate``: the recommended five poses)
   and the gravity reference from the same poses (the accelerometer bias, ``fit_gravity_reference``);
2. the housing frame: the paper's (``sensor_frame``: gyro x projected on the platform) or from gravity
   on the two side faces (``sensor_frame_from_side_faces``, 2 s on each), rows ``frame``;
3. zeroing in the fixture (10 s still, the reference its last 2 s), the mount, the head locked;
4. the sweep: straight ahead, the wheel steered to +α, to −α, back to straight ahead (3 s each move,
   0.5 s settle, 2 s averaged per pose), α = 10° and 20° (rows ``swing_deg``);
5. ``steering_axis`` by both methods on the same poses, with every σ input the master has: the
   windows' standard errors with the bus quantisation floor, the gravity reference's σ (the direct
   method's vertical), the yaw drift since zeroing (the thrust line's direction), the housing frame's
   σ about k (the grade's misalignment for the paper's frame), the gyro bias over the sweep and the
   datasheet matrices.

The floor beside each row is the same run with the deterministic errors off (turn-on biases,
scale-factor and cross-axis matrices, PDO quantisation: ``accuracy.Scenario.floor``); coverage is the
fraction of errors within the stated 1.96σ. A sweep the estimator refuses counts in ``rejected``.

    python benchmarks/caster.py [--trials N] [--seed S] [--quick] [--json] [--json-out ROWS.json]
                                [--grades a,b] [--swings 10,20]
    python benchmarks/caster.py --tables ROWS.json      (the README's table from saved rows)

``--quick``: 30 trials per row (a few minutes on a loaded 2-core machine); the default 200.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import zlib
from dataclasses import dataclass, field

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from accuracy import (  # noqa: E402  (the benchmarks directory is not a package)
    PLATFORM_TILT_DEG,
    POSE_SAMPLES,
    RATE_HZ,
    SETTLE_S,
    Scenario,
    calibrate,
    gravity_reference,
    pct,
)

from toecan.calibration import quantisation_bias_deg, sensor_frame, sensor_frame_from_side_faces  # noqa: E402
from toecan.estimators import window_estimate  # noqa: E402
from toecan.geometry import euler_to_matrix  # noqa: E402
from toecan.protocol import ACCEL_G_PER_LSB, EULER_DEG_PER_LSB  # noqa: E402
from toecan.sim import GRADES, SimulatedSensor  # noqa: E402
from toecan.sim.motion import PlatformPlace  # noqa: E402
from toecan.steering import METHODS, SHIPPED_METHOD, SteeringError, steering_axis  # noqa: E402

TARGETS = {"navigation": 0.05, "industrial": 0.10}
FRAMES = ("side faces", "paper")
SWINGS = (10.0, 20.0)
QUANTITIES = ("caster", "sai")
FIXTURE_S = 10.0
STEER_S = 3.0
RUNOUT_DEG = 0.15


@dataclass
class Cell:
    """Errors and stated σ (degrees) of one grade, swing, frame, method and quantity."""

    err: list[float] = field(default_factory=list)
    sigma: list[float] = field(default_factory=list)
    rejected: int = 0


def _grade_key(name: str) -> int:
    return zlib.crc32(name.encode())


def _window(sensor: SimulatedSensor, grade_noise_g: float) -> tuple[np.ndarray, np.ndarray, float, float, float]:
    """Mean Euler set, mean accelerometer vector, their per-axis σ (with the quantisation floors), mid-time."""
    b = sensor.read(POSE_SAMPLES)
    w = window_estimate(b.t_s, b.euler_deg, b.accel_g)
    sem_e = float(np.sqrt(np.mean(w.sem_deg**2)))
    sem_a = float(np.sqrt(np.mean(w.accel_std_g**2)) / math.sqrt(w.n))
    if sensor.quantize:
        # the window's spread is of the quantised samples: Sheppard's correction gives the sensor's own noise
        sem_e = math.hypot(sem_e, quantisation_bias_deg(sem_e * math.sqrt(w.n), EULER_DEG_PER_LSB, observed=True))
        sem_a = math.hypot(sem_a, quantisation_bias_deg(grade_noise_g, ACCEL_G_PER_LSB))
    return w.euler_mean_deg, w.accel_mean_g, sem_e, sem_a, w.t_mean_s


def run(scenario: Scenario, trials: int, seed: int, swings: list[float]) -> dict[tuple, Cell]:
    """Simulate ``trials`` sweeps per swing under ``scenario``; cells keyed (swing, frame, method, quantity)."""
    grade = GRADES[scenario.grade]  # the master is configured with the datasheet figures
    sgrade = scenario.sensor_grade()
    quantize = "PDO quantisation" in scenario.on
    cells: dict[tuple, Cell] = {(s, f, m, q): Cell() for s in swings for f in FRAMES for m in METHODS
                                for q in QUANTITIES}
    drift_dph = math.hypot(grade.turn_on_bias_deg_per_h, grade.bias_instability_deg_per_h)
    for swing in swings:
        root = np.random.SeedSequence([seed, 15, _grade_key(scenario.grade), int(swing * 10)])
        for n, ss in enumerate(root.spawn(trials)):
            truth_ss, sensor_ss = ss.spawn(2)
            rng = np.random.default_rng(truth_ss)
            wheel = ("FL", "FR")[n % 2]
            caster, sai = float(rng.uniform(2.0, 8.0)), float(rng.uniform(8.0, 16.0))
            place = PlatformPlace(tilt_deg=PLATFORM_TILT_DEG, tilt_azimuth_deg=float(rng.uniform(0.0, 360.0)))
            sen = SimulatedSensor(sgrade, seed=sensor_ss, misalignment_deg=grade.misalignment_deg,
                                  quantize=quantize, place=place)
            accels: list = []
            est = calibrate(sen, grade, True, accels)
            gref = gravity_reference(sen._acc_poses, np.array(accels), est.k, grade, quantize)  # type: ignore[attr-defined]
            faces = []
            for support in ((90.0, 0.0, 0.0), (-90.0, 0.0, 0.0)):  # +y up, then +y down
                sen.tip(support, duration_s=2.0)
                sen.advance(2.0 + SETTLE_S)
                _, a, _, sem_face, _ = _window(sen, grade.accel_noise_g)
                faces.append((a, sem_face))
            frames = {
                "paper": (sensor_frame(est.k), grade.misalignment_deg),
                "side faces": (sensor_frame_from_side_faces(est.k, faces[0][0], faces[1][0]),
                               math.degrees(math.hypot(faces[0][1] / math.sqrt(2.0),
                                                       1e-6 * grade.accel_cross_axis_ppm))),
            }
            sen.place_in_fixture(duration_s=2.0)
            sen.advance(2.0 + SETTLE_S + FIXTURE_S - POSE_SAMPLES / RATE_HZ)
            e_ref, _, _, _, t_ref = _window(sen, grade.accel_noise_g)
            R_ref = euler_to_matrix(*e_ref)
            sen.mount(wheel, float(rng.uniform(-0.3, 0.3)), float(rng.uniform(-1.5, 0.5)), RUNOUT_DEG,
                      caster_deg=caster, sai_deg=sai, toe_out_on_turns_deg=1.5, scrub_offset_m=0.01)
            sen.advance(3.0 + SETTLE_S)
            sen.lock_head(duration_s=1.0)
            sen.advance(1.0 + SETTLE_S)
            eulers, ups, sem_e, sem_a, times = [], [], [], [], []
            for target in (0.0, swing, -swing, 0.0):
                if target != sen.wheel_truth.steer_deg:  # type: ignore[union-attr]
                    sen.steer(wheel, target, duration_s=STEER_S)
                    sen.advance(STEER_S + SETTLE_S)
                e, a, se, sa, t = _window(sen, grade.accel_noise_g)
                eulers.append(e)
                ups.append(a - gref.bias_g)
                sem_e.append(se)
                sem_a.append(sa)
                times.append(t)
            elapsed_h = (times[-1] - t_ref) / 3600.0
            heading_sigma = drift_dph * elapsed_h + grade.arw_deg_per_rt_h * math.sqrt(elapsed_h)
            across = np.eye(3) - np.outer(est.k, est.k)  # only the bias across the vertical tilts it
            vertical_sigma = math.degrees(math.sqrt(float(np.trace(across @ gref.cov_c_g2 @ across)) / 2.0))
            # the accelerometer's matrix: it scales the camber change's tilt changes; the direct method's
            # absolute vertical has its M_a·k absorbed by the gravity reference's bias (steering docstring)
            accel_matrix = {"camber_change": {"accel_scale_ppm": grade.accel_scale_ppm,
                                              "accel_cross_axis_ppm": grade.accel_cross_axis_ppm},
                            "direct": {}}
            for fname, (frame, yaw_sigma) in frames.items():
                for method in METHODS:
                    try:
                        ax = steering_axis(
                            wheel, eulers, ups, frame, R_ref, method=method,  # type: ignore[arg-type]
                            euler_sem_deg=sem_e, accel_sem_g=sem_a, vertical_sigma_deg=vertical_sigma,
                            heading_sigma_deg=heading_sigma, frame_yaw_sigma_deg=yaw_sigma, pose_times_s=times,
                            gyro_bias_sigma_deg_per_h=drift_dph, gyro_scale_ppm=grade.scale_factor_ppm,
                            gyro_cross_axis_ppm=grade.cross_axis_ppm, **accel_matrix[method])
                    except SteeringError:
                        for q in QUANTITIES:
                            cells[(swing, fname, method, q)].rejected += 1
                        continue
                    for q, value, sigma, true in (("caster", ax.caster_deg, ax.caster_sigma_deg, caster),
                                                  ("sai", ax.sai_deg, ax.sai_sigma_deg, sai)):
                        cells[(swing, fname, method, q)].err.append(value - true)
                        cells[(swing, fname, method, q)].sigma.append(sigma)
    return cells


def coverage(c: Cell) -> float:
    if not c.err:
        return math.nan
    return float(np.mean(np.abs(np.array(c.err)) <= 1.96 * np.array(c.sigma)))


def rows(full: dict[str, dict], floors: dict[str, dict], trials: int) -> list[dict]:
    """The JSON rows: one per quantity, grade, swing, frame and method (keys as benchmarks/accuracy.py)."""
    out = []
    for g, cells in full.items():
        for (swing, fname, method, q), c in cells.items():
            f = floors[g][(swing, fname, method, q)]
            out.append({"quantity": q, "grade": g, "method": method, "frame": fname, "swing_deg": swing,
                        "p50_deg": pct(np.array(c.err), 50), "p95_deg": pct(np.array(c.err), 95),
                        "floor_p95_deg": pct(np.array(f.err), 95), "coverage_95": coverage(c),
                        "trials": trials, "rejected": c.rejected, "target_deg": TARGETS.get(g),
                        "shipped": method == SHIPPED_METHOD and fname == "side faces"})
    return out


def markdown(table: list[dict]) -> str:
    out = ["| quantity | grade | swing | frame | method | p50 ° | p95 ° | floor p95 ° | within 1.96σ | target ° |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(table, key=lambda r: (r["quantity"], list(GRADES).index(r["grade"]), r["swing_deg"],
                                          FRAMES.index(r["frame"]), METHODS.index(r["method"]))):
        t = "" if r["target_deg"] is None else f"≤ {r['target_deg']:g}"
        rej = f" ({r['rejected']} rejected)" if r["rejected"] else ""
        out.append(f"| {r['quantity']} | {r['grade']} | ±{r['swing_deg']:g}° | {r['frame']} | {r['method']} | "
                   f"{r['p50_deg']:.4f} | {r['p95_deg']:.4f} | {r['floor_p95_deg']:.4f} | "
                   f"{r['coverage_95']:.2f}{rej} | {t} |")
    return "\n".join(out)


def readme_table(table: list[dict]) -> str:
    """The README's table (``--tables``): per quantity, grade and swing, both methods with the side-face frame
    (p95 / floor p95 / coverage), and the shipped method with the paper's frame."""
    idx = {(r["quantity"], r["grade"], r["swing_deg"], r["frame"], r["method"]): r for r in table}
    out = ["| quantity | grade | swing | direct p95 ° | floor ° | within 1.96σ | camber change p95 ° | floor ° | "
           "within 1.96σ | camber change, paper frame p95 ° | target ° |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    keys = sorted({(r["quantity"], r["grade"], r["swing_deg"]) for r in table},
                  key=lambda k: (QUANTITIES.index(k[0]), list(GRADES).index(k[1]), k[2]))
    for q, g, sw in keys:
        d, c = idx[(q, g, sw, "side faces", "direct")], idx[(q, g, sw, "side faces", "camber_change")]
        p = idx[(q, g, sw, "paper", "camber_change")]
        rej = f" ({d['rejected']} of {d['trials']} refused)" if d["rejected"] else ""
        t = "" if d["target_deg"] is None else f"≤ {d['target_deg']:g}"
        out.append(f"| {q} | {g} | ±{sw:g}° | {d['p95_deg']:.4f} | {d['floor_p95_deg']:.4f} | {d['coverage_95']:.2f}{rej} | "
                   f"{c['p95_deg']:.4f} | {c['floor_p95_deg']:.4f} | {c['coverage_95']:.2f} | {p['p95_deg']:.3f} | {t} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=200, help="trials per grade and swing (default 200)")
    ap.add_argument("--seed", type=int, default=15)
    ap.add_argument("--quick", action="store_true", help="30 trials per grade and swing")
    ap.add_argument("--grades", default="navigation,industrial,consumer", help="comma-separated grades")
    ap.add_argument("--swings", default="10,20", help="comma-separated swings (deg each way)")
    ap.add_argument("--json", action="store_true", help='print one JSON object {"rows": [...]} and nothing else')
    ap.add_argument("--json-out", metavar="ROWS.json", default=None, help="also write the --json rows to a file")
    ap.add_argument("--tables", metavar="ROWS.json", default=None,
                    help="print the README's table from a --json/--json-out file and exit")
    args = ap.parse_args(argv)
    if args.tables:
        try:
            with open(args.tables, encoding="utf-8") as f:
                saved = list(json.load(f)["rows"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            ap.error(f"{args.tables}: not a --json output ({exc})")
        print(readme_table(saved))
        return 0
    trials = 30 if args.quick else args.trials
    if trials < 1:
        ap.error("--trials must be ≥ 1")
    grades = [g for g in args.grades.split(",") if g]
    for g in grades:
        if g not in GRADES:
            ap.error(f"unknown grade {g!r}; known: {', '.join(GRADES)}")
    try:
        swings = [float(s) for s in args.swings.split(",") if s]
    except ValueError:
        ap.error("--swings must be numbers")
    t0 = time.monotonic()
    full = {g: run(Scenario.full(g), trials, args.seed, swings) for g in grades}
    floors = {g: run(Scenario.floor(g), trials, args.seed, swings) for g in grades}
    table = rows(full, floors, trials)
    if args.json_out:
        with open(args.json_out, "w", encoding="utf-8") as f:
            json.dump({"rows": table}, f)
    if args.json:
        print(json.dumps({"rows": table}))
        return 0
    print(f"caster and SAI: {trials} trials per grade and swing, seed {args.seed}, "
          f"{time.monotonic() - t0:.0f} s\n")
    print(markdown(table))
    return 0


if __name__ == "__main__":
    sys.exit(main())
