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

Part 2, end-to-end toe and camber (``run_trials``): per trial a vehicle with random toe and camber
and four sensors, each first calibrated intrinsically (``intrinsic_calibration``: the faces procedure,
fitted on the node's own samples, then applied as the node applies 0x2210, ``BenchNode``), then
calibrated by the recommended procedure on a platform tilted 0.3°, zeroed in
the fixture after a 30 s dwell (the reference is its last 2 s), carried to its wheel for the transfer
time, mounted with 0.15° clamp runout, then 3.5 s still, rolled 180°, 3.5 s still (the two-point
runout step; readings are the last 2 s of each). Camber from gravity (``--camber``). Errors of total
toe (both axles), toe and camber against the truth, without drift correction, with the fitted drift,
and with the fitted drift shrunk by the datasheet bias prior (the shipped method, "recommended" in
the JSON). The floor beside each row is the same run with the deterministic errors off; coverage is
the fraction of errors within the stated 95% bound. The reference, the runout captures, the reading
and the poses' accelerations are the nodes' full-resolution window means (object 0x2220), the poses
their 1e-4° pose objects; the stream the estimators judge stillness and drift on is the INTEGER16 PDOs'
(``--no-intrinsic`` / ``--pdo-readings``: without the intrinsic calibration / from the PDO means).
``benchmarks/error_budget.py`` switches each error source on alone (``Scenario``).

    python benchmarks/accuracy.py [--trials N] [--toe-trials N] [--seed S] [--quick] [--json]
                                  [--transfers 5,20] [--grades a,b] [--fixture-s S] [--wheel-s S]

Defaults (500 trials per row, transfers 5/20/60/180 s) take most of an hour on a loaded 2-core
machine (``--trials 200 --toe-trials 80 --skip-long``: 52 min at load 20 with the intrinsic
calibrations); ``--quick`` (40 trials, one transfer time) a few minutes.
"""

from __future__ import annotations

import argparse
import copy
import math
import sys
import time
import zlib
import dataclasses
import json
from dataclasses import dataclass, field

import numpy as np

from toecan.alignment import WHEELS, WheelReading, compute_alignment
from toecan.calibration import (
    GravityReference,
    ZAxisEstimate,
    estimate_z_axis,
    fit_gravity_reference,
    quantisation_bias_deg,
    sensor_frame,
    theorem1_z_axis,
)
from toecan.estimators import EstimatorError, WheelEstimator, window_estimate
from toecan.estimators.fullres import FullResWindow, full_res_window
from toecan.intrinsic import IntrinsicCalibration, OrientationCorrector, calibrate_recording, faces_procedure, gauge_truth
from toecan.protocol import ACCEL_G_PER_LSB, EULER_DEG_PER_LSB, FULLRES_G_PER_LSB, POSE_DEG_PER_LSB
from toecan.geometry import angle_between_deg, unit
from toecan.sim import GRADES, SimulatedSensor, quantize_accel_g, quantize_euler_deg
from toecan.sim.grades import ImuGrade
from toecan.sim.motion import PlatformPlace
from toecan.sim.technician import record_still_poses

RATE_HZ = 100
POSE_SAMPLES = 200  # 2 s per pose
SETTLE_S = 0.5  # wait after a turn before averaging
TURN_S = 1.0
MOUNT_S = 3.0


@dataclass(frozen=True)
class Procedure:
    """The still periods of the toe procedure (s): the dwell in the fixture before the reference
    (its last 2 s), and each still block on the wheel (before and after the runout roll; the reading
    is its last 2 s)."""

    fixture_s: float = 30.0
    wheel_s: float = 3.5


#: The procedure toecan recommends (issue 10, item 6): the ARW floor grows with the time from the
#: reference to the reading, so the dwell that estimates the drift comes before the reference (it
#: costs nothing there) and the wheel dwells are as short as the stationarity check allows
#: (1.5 s settle + the 2 s window); the transfer itself is the technician's part.
RECOMMENDED = Procedure()
#: The timings of this benchmark before issue 10 (10 s in the fixture, 10 s on the wheel).
BEFORE = Procedure(fixture_s=10.0, wheel_s=10.0)
BAR_DEG = 0.02


def _grade_key(name: str) -> int:
    """A stable number per grade for seeding (adding a grade must not reshuffle the others' trials)."""
    return zlib.crc32(name.encode())


def pct(x: np.ndarray, q: float) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.percentile(np.abs(x), q)) if x.size else math.nan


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


def recommended_poses(sensor: SimulatedSensor, accels: list | None = None) -> tuple[np.ndarray, float]:
    """Reference, then four CCW 90° turns; 2 s averaged at each of the five poses (their mean
    accelerometer vectors appended to ``accels`` if given)."""
    sensor.advance(SETTLE_S)
    poses, sems = [], []
    for k in range(5):
        if k:
            turn(sensor, 90.0)
        b = sensor.read(POSE_SAMPLES)
        w = window_estimate(b.t_s, b.euler_deg, b.accel_g)
        poses.append(w.euler_mean_deg)
        sems.append(float(np.sqrt(np.mean(w.sem_deg**2))))
        if accels is not None:
            accels.append(w.accel_mean_g)
    return np.array(poses), float(np.sqrt(np.mean(np.square(sems))))


def calibrate(sensor: SimulatedSensor, grade: ImuGrade, honest: bool = True,
              accels: list | None = None) -> ZAxisEstimate:
    """The recommended 5-pose calibration; ``honest``: σ with the grade's datasheet gyro matrix and the
    bus quantisation floor (what the master states), else as before issue 10 (residuals alone)."""
    poses, sem = recommended_poses(sensor, accels)
    sensor._acc_poses = poses  # type: ignore[attr-defined]  # for the gravity reference
    if not honest:
        return estimate_z_axis(poses)
    floor = quantisation_bias_deg(sem * math.sqrt(POSE_SAMPLES), EULER_DEG_PER_LSB) if sensor.quantize else 0.0
    return estimate_z_axis(poses, gyro_scale_ppm=grade.scale_factor_ppm, gyro_cross_axis_ppm=grade.cross_axis_ppm,
                           pose_floor_deg=floor)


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
        grade = GRADES[g]
        errs, errs_app, sigs, sigs_before = [], [], [], []
        for s in np.random.SeedSequence([seed, 2, _grade_key(g)]).spawn(trials):
            sen = SimulatedSensor(g, seed=s)
            poses, sem = recommended_poses(sen)
            before = estimate_z_axis(poses)  # σ from the residuals alone (2N − 4 = 6 dof), as before issue 10 ...
            floor = quantisation_bias_deg(sem * math.sqrt(POSE_SAMPLES), EULER_DEG_PER_LSB)
            est = estimate_z_axis(poses, gyro_scale_ppm=grade.scale_factor_ppm,
                                  gyro_cross_axis_ppm=grade.cross_axis_ppm, pose_floor_deg=floor)
            errs.append(angle_between_deg(est.k, sen.k_true))
            errs_app.append(angle_between_deg(est.k, apparent_axis(sen)))
            sigs.append(est.sigma_deg)
            sigs_before.append(before.sigma_deg / before.coverage_factor)  # without the F(2, 6) widening
        rows.append(ZRow("estimate_z_axis", g, "0/90/180/270/360°, 2 s", np.array(errs), np.array(errs_app),
                         np.array(sigs), np.array(sigs_before)))
    return rows


def print_zaxis(rows: list[ZRow]) -> None:
    """``sigma``: the σ stated now; ``sigma_noise``: the σ as before issue 10 (the grade rows), both judged
    against the true axis."""
    ref = pct(rows[0].err, 95)
    print("| method | grade | procedure | p50 ° | p95 ° | p95 vs apparent axis ° | median σ before ° "
          "| within 2.45σ before | median σ ° | within 2.45σ | p95 published / p95 this |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        app = "" if r.err_apparent is None else f"{pct(r.err_apparent, 95):.5f}"
        sig = cov = sig_b = cov_b = ""
        if r.sigma is not None:
            sig, cov = f"{np.median(r.sigma):.5f}", f"{np.mean(r.err < 2.45 * r.sigma):.3f}"
        if r.sigma_noise is not None and r.err_apparent is not None:
            sig_b, cov_b = f"{np.nanmedian(r.sigma_noise):.5f}", f"{np.mean(r.err < 2.45 * r.sigma_noise):.3f}"
        ratio = f"{ref / pct(r.err, 95):.1f}×" if r.grade == "paper" else ""
        print(f"| {r.method} | {r.grade} | {r.procedure} | {pct(r.err, 50):.5f} | {pct(r.err, 95):.5f} | {app} "
              f"| {sig_b} | {cov_b} | {sig} | {cov} | {ratio} |")


# ------------------------------------------------------------------------ toe


#: The error sources of a grade (``toecan.sim.grades.ImuGrade`` fields) by the name the error budget
#: gives them. A source names the fields it switches; fields this simulator's grades do not have (yet)
#: are skipped, and a source none of whose fields exist is "not modelled".
GRADE_SOURCES: dict[str, tuple[str, ...]] = {
    "ARW": ("arw_deg_per_rt_h",),
    "bias instability": ("bias_instability_deg_per_h",),
    "turn-on bias": ("turn_on_bias_deg_per_h",),
    "gyro scale factor": ("scale_factor_ppm",),
    "gyro cross-axis": ("cross_axis_ppm",),
    "fusion output noise": ("euler_noise_deg",),
    "accel noise": ("accel_noise_g",),
    "accel bias": ("accel_bias_g",),
    "accel scale factor": ("accel_scale_ppm", "accel_scale_factor_ppm"),
    "accel cross-axis": ("accel_cross_axis_ppm", "accel_misalignment_ppm"),
}
#: Sources that are not figures of the grade but of the procedure and the bus.
OTHER_SOURCES = ("PDO quantisation", "platform tilt", "runout", "z-axis error")
#: Deterministic errors (fixed per unit or per power-on; a calibration could remove them): the floor
#: is the same run with these switched off and the stochastic ones on (issue 10's definition).
DETERMINISTIC = ("turn-on bias", "gyro scale factor", "gyro cross-axis", "accel bias", "accel scale factor",
                 "accel cross-axis", "PDO quantisation")

#: The procedure's platform tilt and clamp runout (the recommended procedure runs with both: a real
#: platform is levelled to within the master's 1° limit, a real clamp has runout, which the two-point
#: runout step removes).
PLATFORM_TILT_DEG = 0.3
RUNOUT_DEG = 0.15
ROLL_S = 3.0


def grade_fields(source: str) -> tuple[str, ...]:
    """The ImuGrade fields of ``source`` that this simulator models (empty: not modelled)."""
    names = {f.name for f in dataclasses.fields(ImuGrade)}
    return tuple(f for f in GRADE_SOURCES.get(source, ()) if f in names)


def all_sources() -> tuple[str, ...]:
    return tuple(GRADE_SOURCES) + OTHER_SOURCES


@dataclass(frozen=True)
class Scenario:
    """Which error sources are on, for one grade. The master is configured with the grade's datasheet
    figures whatever is switched off in the sensor (an integrator configures the datasheet)."""

    grade: str
    on: frozenset[str]

    @classmethod
    def full(cls, grade: str) -> "Scenario":
        return cls(grade, frozenset(all_sources()))

    @classmethod
    def floor(cls, grade: str) -> "Scenario":
        return cls(grade, frozenset(all_sources()) - frozenset(DETERMINISTIC))

    @classmethod
    def alone(cls, grade: str, source: str) -> "Scenario":
        return cls(grade, frozenset([source]))

    def sensor_grade(self) -> ImuGrade:
        base = GRADES[self.grade]
        off = {f: 0.0 for s in GRADE_SOURCES if s not in self.on for f in grade_fields(s)}
        return dataclasses.replace(base, **off) if off else base


@dataclass
class Trials:
    """Per-trial errors and stated 1σ of one scenario (degrees); toe-side arrays per transfer time."""

    scenario: Scenario
    camber_method: str
    transfers: list[float]
    z_err: list[float] = field(default_factory=list)
    z_sigma: list[float] = field(default_factory=list)
    total: dict = field(default_factory=dict)  # (T, mode) → [(error, σ)]
    toe: dict = field(default_factory=dict)
    camber: dict = field(default_factory=dict)
    rejected: int = 0

    def arrays(self, what: str, T: float, mode: str) -> tuple[np.ndarray, np.ndarray]:
        pairs = getattr(self, what).get((T, mode), [])
        a = np.array(pairs, dtype=float).reshape(-1, 2)
        return a[:, 0], a[:, 1]


MODES = ("no drift correction", "drift fit", "drift fit + bias prior")
#: Transfer times of the full run (s, from the reference to the first wheel block).
TRANSFERS = (5.0, 20.0, 60.0, 180.0)
CAMBER_METHODS = ("gravity", "gyro", "accel")
DEFAULT_CAMBER = "gravity"
RECOMMENDED_MODE = MODES[2]


#: State the σ as before issue 10 (``--sigma before``): the z-axis from its residuals alone.
HONEST = {"sigma": True}
#: What the recommended procedure uses (issue 10, items 2, 4): each unit's intrinsic calibration (the
#: faces procedure, fitted offline and written to the node, 0x2210/0x2211), and the node's
#: full-resolution window means (0x2220) for the reference, the runout captures and the reading
#: (``--no-intrinsic`` / ``--pdo-readings`` show the procedure without them).
OPTIONS = {"intrinsic": True, "full_res": True}
#: The master's window (``WheelEstimator`` window_samples): the samples the node's 0x2220 averages.
WINDOW_SAMPLES = 200
#: The sources a unit's intrinsic calibration removes: it is run when any of them is on.
CALIBRATABLE = ("gyro scale factor", "gyro cross-axis", "accel bias", "accel scale factor", "accel cross-axis")


class BenchNode:
    """What the master sees of one simulated node: its PDO samples (INTEGER16 counts when ``quantize``),
    its pose objects (the node's own mean at 1e-4°) and its full-resolution windows (0x2220), from the
    IMU's samples after the node's intrinsic calibration (``cal``: C_a, b_a on the accelerometer, the
    orientation increments re-integrated through C_g, from the power-on that follows the calibration).
    """

    def __init__(self, sensor: SimulatedSensor, cal: IntrinsicCalibration | None, quantize: bool,
                 full_res: bool) -> None:
        self.sensor = sensor
        self.cal = cal
        self.quantize = quantize
        self.full_res = full_res
        self.corrector: OrientationCorrector | None = None if cal is None else cal.orientation_corrector()

    @property
    def time_s(self) -> float:
        return self.sensor.time_s

    def _raw(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        b = self.sensor.read(n)
        e, a = b.euler_deg, b.accel_g
        if self.cal is not None and self.corrector is not None:
            e, a = self.corrector.push_euler(e), self.cal.apply_accel(a)
        return b.t_s, e, a

    def read(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, FullResWindow | None]:
        """The next ``n`` PDO samples and, with ``full_res``, the node's 0x2220 mean of the last window."""
        t, e, a = self._raw(n)
        fine = full_res_window(e[-WINDOW_SAMPLES:], a[-WINDOW_SAMPLES:]) if self.full_res else None
        if self.quantize:
            e, a = quantize_euler_deg(e), quantize_accel_g(a)
        return t, e, a, fine

    def pose(self, n: int) -> tuple[np.ndarray, float, np.ndarray]:
        """A captured pose (0x2110+n: the node's mean, 1e-4°), its standard error (°, RMS over the axes)
        and the mean acceleration the master pairs with it (0x2220's with ``full_res``, else the PDO's)."""
        t, e, a = self._raw(n)
        w = window_estimate(t, e, a)
        sem = float(np.sqrt(np.mean(w.sem_deg**2)))
        if self.full_res:
            return np.rint(w.euler_mean_deg / POSE_DEG_PER_LSB) * POSE_DEG_PER_LSB, sem, \
                full_res_window(e, a).accel_mean_g
        if self.quantize:
            e, a = quantize_euler_deg(e), quantize_accel_g(a)
        w = window_estimate(t, e, a)
        return w.euler_mean_deg, float(np.sqrt(np.mean(w.sem_deg**2))), w.accel_mean_g

    def advance(self, dt_s: float) -> None:
        """Let time pass; the node's corrector sees every sample while the housing moves."""
        end = self.sensor.time_s + dt_s
        if self.corrector is not None and self.sensor.busy_until_s > self.sensor.time_s:
            stop = min(self.sensor.busy_until_s, end)
            n = int(math.ceil((stop - self.sensor.time_s) * self.sensor.rate_hz)) + 1
            self._raw(n)
        self.sensor.advance(max(end - self.sensor.time_s, 0.0))

    def turn(self, angle: float) -> None:
        self.sensor.turn(angle, duration_s=TURN_S)
        self.advance(TURN_S + SETTLE_S)


def intrinsic_calibration(sensor: SimulatedSensor) -> IntrinsicCalibration:
    """The unit's intrinsic calibration (the faces procedure on the platform, fitted on the node's own
    samples, as ``benchmarks/intrinsic.py``), then a power-on: the field use starts from there."""
    steps, closures = faces_procedure()
    rec = record_still_poses(sensor, steps)
    b = rec.block
    cal = calibrate_recording(b.t_s, b.euler_deg, b.accel_g, rec.windows, closures=closures,
                              arw_deg_per_rt_h=sensor.grade.arw_deg_per_rt_h)
    sensor.power_on()
    return cal


def gyro_sigma_ppm(cal: IntrinsicCalibration | None, grade: ImuGrade) -> tuple[float, float]:
    """The gyro matrix error the z-axis σ carries (ppm, scale and cross-axis): the calibration's 1σ (0x2211)
    where the node has one, else the datasheet's."""
    if cal is None:
        return grade.scale_factor_ppm, grade.cross_axis_ppm
    s = cal.gyro_matrix_sigma
    off = ~np.eye(3, dtype=bool)
    return float(np.sqrt(np.mean(np.diag(s) ** 2))) * 1e6, float(np.sqrt(np.mean(s[off] ** 2))) * 1e6


def accel_sigma_ppm(cal: IntrinsicCalibration | None, grade: ImuGrade) -> np.ndarray:
    """The accelerometer matrix error the gravity camber's σ carries (3×3 ppm): 0x2211's where calibrated,
    else the datasheet's scale factor (diagonal) and cross-axis."""
    if cal is not None:
        return cal.accel_matrix_sigma * 1e6
    m = np.full((3, 3), grade.accel_cross_axis_ppm)
    np.fill_diagonal(m, grade.accel_scale_ppm)
    return m


def node_poses(node: BenchNode, accels: list) -> tuple[np.ndarray, float]:
    """The recommended 5-pose procedure on a node: reference, four CCW 90° turns, 2 s per pose."""
    node.advance(SETTLE_S)
    poses, sems = [], []
    for k in range(5):
        if k:
            node.turn(90.0)
        p, sem, acc = node.pose(POSE_SAMPLES)
        poses.append(p)
        sems.append(sem)
        accels.append(acc)
    return np.array(poses), float(np.sqrt(np.mean(np.square(sems))))


def node_calibrate(node: BenchNode, grade: ImuGrade) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """``_calibrate`` on a node: k, its σ (the gyro matrix left after the intrinsic calibration, the pose
    objects' rounding or the PDO's quantisation), the poses and their accelerations."""
    accels: list = []
    poses, sem = node_poses(node, accels)
    if not HONEST["sigma"]:
        est = estimate_z_axis(poses)
    else:
        if node.full_res:
            floor = POSE_DEG_PER_LSB / math.sqrt(12.0)
        else:
            floor = quantisation_bias_deg(sem * math.sqrt(POSE_SAMPLES), EULER_DEG_PER_LSB) if node.quantize else 0.0
        sp, sc = gyro_sigma_ppm(node.cal, grade)
        est = estimate_z_axis(poses, gyro_scale_ppm=sp, gyro_cross_axis_ppm=sc, pose_floor_deg=floor)
    return est.k, est.sigma_deg, poses, np.array(accels)


def gravity_reference(poses: np.ndarray, accels: np.ndarray, k: np.ndarray, grade: ImuGrade,
                      quantized: bool, full_res: bool = False) -> GravityReference:
    """What the master fits from the calibration poses (``fit_gravity_reference``), with the grade's
    accelerometer noise for the quantisation floor (the 0x2220 step's with ``full_res``)."""
    if full_res:
        floor = quantisation_bias_deg(0.0, FULLRES_G_PER_LSB)  # 0x2220's rounding of a mean: LSB/√12
    else:
        floor = quantisation_bias_deg(grade.accel_noise_g, ACCEL_G_PER_LSB) if quantized else 0.0
    return fit_gravity_reference(poses, accels, k, floor_g=floor)


def run_trials(
    scenario: Scenario, trials: int, seed: int, transfers: list[float], *, camber_method: str = DEFAULT_CAMBER,
    verbose: bool = False, procedure: Procedure = RECOMMENDED,
) -> Trials:
    """Simulate ``trials`` vehicles of four wheels under ``scenario`` and collect errors and σ.

    Per wheel: calibrate (recommended 5-pose procedure on the platform, tilted ``PLATFORM_TILT_DEG``
    when "platform tilt" is on), zero in the fixture (``procedure.fixture_s`` still, reference = last
    2 s), mount, then at each transfer time (from the end of the fixture dwell) a still block of
    ``procedure.wheel_s``, and when "runout" is on (clamp runout ``RUNOUT_DEG``) the two-point runout
    step: roll 180°, a second block, the reading compensated. One simulated run
    per wheel serves every transfer time; each has its own estimator (the zeroing deep-copied).
    Without "z-axis error" the frame is the true one; with it alone, the frame comes from a twin
    sensor of the full grade calibrated on the same platform, and the measuring sensor is error-free.
    """
    on = scenario.on
    grade = GRADES[scenario.grade]  # what the master is configured with
    sgrade = scenario.sensor_grade()
    quantize = "PDO quantisation" in on
    tilt = PLATFORM_TILT_DEG if "platform tilt" in on else 0.0
    runout = RUNOUT_DEG if "runout" in on else 0.0
    zaxis_only = on == frozenset(["z-axis error"])
    full_res = OPTIONS["full_res"]
    intrinsic = OPTIONS["intrinsic"] and (zaxis_only or any(src in on for src in CALIBRATABLE))
    transfers = sorted(transfers)
    out = Trials(scenario, camber_method, transfers)
    for T in transfers:
        for m in MODES:
            out.total[(T, m)], out.toe[(T, m)], out.camber[(T, m)] = [], [], []
    for trial_ss in np.random.SeedSequence([seed, 3, _grade_key(scenario.grade)]).spawn(trials):
        truth_ss, *wheel_ss = trial_ss.spawn(5)
        rng = np.random.default_rng(truth_ss)
        toe_true = {w: float(rng.uniform(-0.3, 0.3)) for w in WHEELS}
        camber_true = {w: float(rng.uniform(-1.5, 0.5)) for w in WHEELS}
        tilt_az = {w: float(rng.uniform(0.0, 360.0)) for w in WHEELS}
        readings = {(T, m): {} for T in transfers for m in MODES}
        for w, s in zip(WHEELS, wheel_ss):
            place = PlatformPlace(tilt_deg=tilt, tilt_azimuth_deg=tilt_az[w])
            kw = dict(seed=s, misalignment_deg=grade.misalignment_deg, quantize=False, place=place)
            if zaxis_only:  # the full grade's calibration, measured with an error-free twin
                twin_place = PlatformPlace(tilt_deg=PLATFORM_TILT_DEG, tilt_azimuth_deg=tilt_az[w])
                twin = SimulatedSensor(grade, **{**kw, "place": twin_place})
                twin_cal = intrinsic_calibration(twin) if intrinsic else None
                tnode = BenchNode(twin, twin_cal, True, full_res)
                k_est, k_sig, _, _ = node_calibrate(tnode, grade)
                # the twin's axis is in its calibrated frame G′ = U·G: back to G, where the error-free twin
                # measures (the angle to the truth is the same)
                U = np.eye(3) if twin_cal is None else gauge_truth(twin.scale_factor_matrix, twin.accel_matrix)[2]
                k_est = U.T @ k_est
                sen = SimulatedSensor(sgrade, **{**kw, "seed": s.spawn(1)[0]}, R_SG=twin.R_SG)
                node = BenchNode(sen, None, quantize, full_res)
                acc: list = []
                poses = node_poses(node, acc)[0]  # its own gravity reference, the twin's axis
                accels = np.array(acc)
                k_true = sen.k_true
                assert np.allclose(sen.k_true, twin.k_true)
                cal = None
            else:
                sen = SimulatedSensor(sgrade, **kw)
                cal = intrinsic_calibration(sen) if intrinsic else None
                node = BenchNode(sen, cal, quantize, full_res)
                k_est, k_sig, poses, accels = node_calibrate(node, grade)
                # the housing normal in the calibrated frame G′ (the intrinsic calibration's gauge)
                U = np.eye(3) if cal is None else gauge_truth(sen.scale_factor_matrix, sen.accel_matrix)[2]
                k_true = U @ sen.k_true
            out.z_err.append(float(angle_between_deg(k_est, k_true)))
            out.z_sigma.append(float(k_sig))
            use_est = "z-axis error" in on
            frame = sensor_frame(k_est if use_est else k_true)
            sen.place_in_fixture(duration_s=2.0)
            node.advance(2.0 + SETTLE_S)
            ft, fe, fa, ffine = node.read(int(procedure.fixture_s * RATE_HZ))
            t_end_fixture = sen.time_s
            sen.mount(w, toe_true[w], camber_true[w], runout, duration_s=MOUNT_S)
            gref = gravity_reference(poses, accels, frame.k, grade, quantize, full_res) \
                if camber_method == "gravity" else None
            zeroed = WheelEstimator(w, frame, arw_deg_per_rt_h=grade.arw_deg_per_rt_h,
                                    window_samples=WINDOW_SAMPLES,
                                    bias_prior_deg_per_h=grade.turn_on_bias_deg_per_h,
                                    camber_source=camber_method,  # type: ignore[arg-type]
                                    calibration_sigma_deg=k_sig if use_est else 0.0,
                                    gravity_reference=gref, accel_noise_g=grade.accel_noise_g,
                                    euler_noise_deg=grade.euler_noise_deg,
                                    resolution_deg=EULER_DEG_PER_LSB if quantize else 0.0,
                                    accel_resolution_g=ACCEL_G_PER_LSB if quantize else 0.0,
                                    accel_matrix_sigma_ppm=accel_sigma_ppm(cal, grade))
            try:
                zeroed.push_block(ft, fe, fa)
                zeroed.set_reference(fine=ffine)
            except EstimatorError as exc:
                zeroed_error: EstimatorError | None = exc
            else:
                zeroed_error = None
            for T in transfers:
                node.advance(max(t_end_fixture + T - sen.time_s, 0.0))
                est = copy.deepcopy(zeroed)  # the same zeroing, seen by one estimator per transfer time
                try:
                    if zeroed_error is not None:
                        raise zeroed_error
                    bt, be, ba, fine = node.read(int(procedure.wheel_s * RATE_HZ))
                    est.push_block(bt, be, ba)
                    if runout:
                        est.capture_runout(0, fine=fine)
                        sen.roll_wheel(180.0, duration_s=ROLL_S)
                        node.advance(ROLL_S + SETTLE_S)
                        bt, be, ba, fine = node.read(int(procedure.wheel_s * RATE_HZ))
                        est.push_block(bt, be, ba)
                        est.capture_runout(1, fine=fine)
                except EstimatorError as exc:  # a still block judged not still: the wheel has no reading
                    out.rejected += 1
                    if verbose:
                        print(f"  rejected {scenario.grade} {w} T={T:g} s: {exc}", file=sys.stderr)
                    for m in MODES:
                        readings[(T, m)][w] = WheelReading.missing()
                    continue
                pos = 1 if runout else 0
                readings[(T, MODES[0])][w] = est.reading(pos, drift_correction=False, fine=fine)
                readings[(T, MODES[1])][w] = est.reading(pos, drift_correction=True, use_prior=False, fine=fine)
                readings[(T, MODES[2])][w] = est.reading(pos, drift_correction=True, use_prior=True, fine=fine)
        for (T, m), wheel_readings in readings.items():
            res = compute_alignment(wheel_readings)
            for a, (l, r) in (("front", ("FL", "FR")), ("rear", ("RL", "RR"))):
                if res.valid["total_toe_deg"][a]:
                    out.total[(T, m)].append((res.total_toe_deg[a] - (toe_true[l] + toe_true[r]),
                                              res.sigma["total_toe_deg"][a]))
            for w in WHEELS:
                if res.valid["toe_deg"][w]:
                    out.toe[(T, m)].append((res.toe_deg[w] - toe_true[w], res.sigma["toe_deg"][w]))
                    out.camber[(T, m)].append((res.camber_deg[w] - camber_true[w], res.sigma["camber_deg"][w]))
    return out


def coverage(err: np.ndarray, sigma: np.ndarray, k: float) -> float:
    """Fraction of |err| within k·σ (NaN σ counts as not covered)."""
    if err.size == 0:
        return math.nan
    return float(np.mean(np.abs(err) <= k * np.nan_to_num(sigma, nan=-1.0)))


def print_toe(full: list[Trials], floors: dict[str, Trials]) -> None:
    print("| grade | transfer s | drift | total toe p50 ° | p95 ° | floor p95 ° | p95 / floor | within 1.96σ "
          "| toe p95 ° | within 1.96σ | camber p95 ° | within 1.96σ | total p95 ≤ 0.02° |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for tr in full:
        fl = floors[tr.scenario.grade]
        for T in tr.transfers:
            for m in MODES:
                e, s = tr.arrays("total", T, m)
                fe, _ = fl.arrays("total", T, m)
                te, ts = tr.arrays("toe", T, m)
                ce, cs = tr.arrays("camber", T, m)
                f95 = pct(fe, 95)
                ok = "yes" if pct(e, 95) <= BAR_DEG else "no"
                print(f"| {tr.scenario.grade} | {T:g} | {m} | {pct(e, 50):.4f} | {pct(e, 95):.4f} | {f95:.4f} "
                      f"| {pct(e, 95) / f95:.2f} | {coverage(e, s, 1.96):.3f} | {pct(te, 95):.4f} "
                      f"| {coverage(te, ts, 1.96):.3f} | {pct(ce, 95):.4f} | {coverage(ce, cs, 1.96):.3f} | {ok} |")


def json_rows(full: list[Trials], floors: dict[str, Trials], trials: int) -> list[dict]:
    """The machine-readable rows (issue 10): one per quantity, grade, transfer time and method."""
    rows: list[dict] = []
    names = {MODES[0]: "no_drift_correction", MODES[1]: "drift_fit", MODES[2]: "recommended"}
    for tr in full:
        g = tr.scenario.grade
        fl = floors[g]
        z, zs = np.array(tr.z_err), np.array(tr.z_sigma)
        rows.append({"quantity": "z_axis", "grade": g, "transfer_s": None, "method": "recommended",
                     "p50_deg": pct(z, 50), "p95_deg": pct(z, 95), "floor_p95_deg": pct(np.array(fl.z_err), 95),
                     "coverage_95": coverage(z, zs, 2.45), "trials": len(z)})
        for T in tr.transfers:
            for m in MODES:
                for what, q in (("total", "total_toe"), ("toe", "toe"), ("camber", "camber")):
                    e, s = tr.arrays(what, T, m)
                    fe, _ = fl.arrays(what, T, m)
                    rows.append({"quantity": q, "grade": g, "transfer_s": T, "method": names[m],
                                 "p50_deg": pct(e, 50), "p95_deg": pct(e, 95), "floor_p95_deg": pct(fe, 95),
                                 "coverage_95": coverage(e, s, 1.96), "trials": int(e.size)})
    return rows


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


def measure(grades: list[str], trials: int, seed: int, transfers: list[float], camber_method: str = DEFAULT_CAMBER,
            verbose: bool = False, procedure: Procedure = RECOMMENDED) -> tuple[list[Trials], dict[str, Trials]]:
    """The procedure per grade with every error source on, and its floor run."""
    kw = dict(camber_method=camber_method, procedure=procedure)
    full = [run_trials(Scenario.full(g), trials, seed, transfers, verbose=verbose, **kw) for g in grades]
    floors = {g: run_trials(Scenario.floor(g), trials, seed, transfers, **kw) for g in grades}
    return full, floors


def markdown_tables(rows: list[dict], before: list[dict] | None = None, method: str = "recommended") -> str:
    """The README's table of the JSON rows (``--tables``): per quantity, grade and transfer time."""
    def key(r: dict) -> tuple:
        return (r["quantity"], r["grade"], r["transfer_s"])

    prior = {key(r): r for r in (before or []) if r["method"] == method}
    out = ["| quantity | grade | transfer s | p50 ° | p95 ° | floor p95 ° | p95 / floor "
           + ("| within 95% bound, before " if before else "") + "| within 95% bound | trials |",
           "|---|---|---|---|---|---|---|" + ("---|" if before else "") + "---|---|"]
    order = {"z_axis": 0, "total_toe": 1, "toe": 2, "camber": 3}
    for r in sorted((r for r in rows if r["method"] == method),
                    key=lambda r: (order[r["quantity"]], r["grade"], r["transfer_s"] or 0.0)):
        f = r["floor_p95_deg"]
        ratio = f"{r['p95_deg'] / f:.2f}" if f else "—"
        b = prior.get(key(r))
        cells = [r["quantity"], r["grade"], "—" if r["transfer_s"] is None else f"{r['transfer_s']:g}",
                 f"{r['p50_deg']:.4f}", f"{r['p95_deg']:.4f}", f"{f:.4f}", ratio]
        if before:
            cells.append("—" if b is None else f"{b['coverage_95']:.3f}")
        cells += [f"{r['coverage_95']:.3f}", str(r["trials"])]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=None, help="trials per row (default 500; --quick: 40)")
    ap.add_argument("--seed", type=int, default=20240601, help="master seed (default 20240601)")
    ap.add_argument("--quick", action="store_true", help="smoke run: few trials, one transfer time")
    ap.add_argument("--toe-trials", type=int, default=None, help="trials per toe row (default: --trials)")
    ap.add_argument("--transfers", type=str, default=None,
                    help="comma-separated transfer times, s (default 15,60,180; --quick: 60)")
    ap.add_argument("--grades", type=str, default="consumer,industrial,navigation",
                    help="comma-separated grades of the toe rows")
    ap.add_argument("--camber", choices=CAMBER_METHODS, default=DEFAULT_CAMBER, help="camber source")
    ap.add_argument("--fixture-s", type=float, default=RECOMMENDED.fixture_s,
                    help=f"still time in the fixture before the reference, s (default {RECOMMENDED.fixture_s:g})")
    ap.add_argument("--wheel-s", type=float, default=RECOMMENDED.wheel_s,
                    help=f"each still block on the wheel, s (default {RECOMMENDED.wheel_s:g})")
    ap.add_argument("--sigma", choices=("honest", "before"), default="honest",
                    help="z-axis σ as stated now, or from the residuals alone as before issue 10")
    ap.add_argument("--tables", metavar="ROWS.json", default=None,
                    help="print the README's table from a --json output (and --before ROWS.json) and exit")
    ap.add_argument("--before", metavar="ROWS.json", default=None, help="with --tables: rows to compare coverage with")
    ap.add_argument("--skip-long", action="store_true", help="leave out part 3 (long still periods)")
    ap.add_argument("--no-intrinsic", action="store_true",
                    help="toe runs without the units' intrinsic calibration (σ from the datasheet figures)")
    ap.add_argument("--pdo-readings", action="store_true",
                    help="readings from the PDO samples' means, not the nodes' full-resolution windows (0x2220)")
    ap.add_argument("--json-out", metavar="ROWS.json", default=None,
                    help="also write the --json rows of this run to a file (for --tables)")
    ap.add_argument("--json", action="store_true",
                    help="print one JSON object {\"rows\": [...]} (issue 10's keys) and nothing else")
    args = ap.parse_args(argv)
    if args.tables:
        def load(path: str) -> list[dict]:
            try:
                with open(path, encoding="utf-8") as f:
                    return list(json.load(f)["rows"])
            except (OSError, ValueError, KeyError, TypeError) as exc:
                ap.error(f"{path}: not a --json output ({exc})")
        print(markdown_tables(load(args.tables), load(args.before) if args.before else None))
        return 0
    trials = args.trials if args.trials is not None else (40 if args.quick else 500)
    toe_trials = args.toe_trials if args.toe_trials is not None else trials
    if trials < 1 or toe_trials < 1:
        ap.error("trials must be ≥ 1")
    z_grades = ["paper", "consumer", "industrial", "navigation"]
    toe_grades = [g for g in args.grades.split(",") if g]
    unknown = [g for g in toe_grades if g not in GRADES]
    if unknown:
        ap.error(f"unknown grade(s) {', '.join(unknown)}; known: {', '.join(sorted(GRADES))}")
    if not (args.fixture_s >= 3.0 and args.wheel_s >= 3.5):
        ap.error("--fixture-s must be ≥ 3 s and --wheel-s ≥ 3.5 s (settle 1.5 s + the 2 s window)")
    procedure = Procedure(args.fixture_s, args.wheel_s)
    HONEST["sigma"] = args.sigma == "honest"
    OPTIONS["intrinsic"] = not args.no_intrinsic
    OPTIONS["full_res"] = not args.pdo_readings
    try:
        transfers = ([20.0] if args.quick else list(TRANSFERS)) if args.transfers is None else \
            [float(x) for x in args.transfers.split(",") if x]
    except ValueError:
        ap.error(f"--transfers must be comma-separated seconds, got {args.transfers!r}")
    if not transfers or any(not (math.isfinite(T) and T >= 0) for T in transfers):
        ap.error("--transfers must be non-negative seconds")

    if args.json:
        full, floors = measure(toe_grades, toe_trials, args.seed, transfers, args.camber, procedure=procedure)
        print(json.dumps({"rows": json_rows(full, floors, toe_trials)}))
        return 0

    print("# toecan accuracy benchmark")
    print(f"command: {' '.join(['python', 'benchmarks/accuracy.py'] + (sys.argv[1:] if argv is None else argv))}")
    print(f"seed {args.seed}; {trials} trials per z-axis row, {toe_trials} per toe row; numpy {np.__version__}")
    print()
    t0 = time.perf_counter()
    print("## z-axis calibration: angle between the estimated and the true housing z-axis")
    print()
    print("Recommended procedure: reference, then four CCW 90° turns (to +90, +180, +270, back to 0), 2 s "
          f"({POSE_SAMPLES} samples at {RATE_HZ} Hz) averaged per pose. 'paper' = 0.01° white noise per Euler "
          "sample and nothing else. σ: per tangential axis, as estimate_z_axis states it; 'within 2.45σ' "
          "against the true axis (95% expected). The apparent axis (I + M)·k is what a gyro with "
          "scale-factor/cross-axis matrix M reports for turns about k.")
    print()
    print_zaxis(zaxis_rows(trials, args.seed, z_grades))
    t1 = time.perf_counter()
    print()
    print(f"({t1 - t0:.0f} s)")
    print()
    print("## end-to-end toe and camber error (degrees)")
    print()
    print(f"Per trial: toe U(−0.3°, 0.3°) and camber U(−1.5°, 0.5°) per wheel; each sensor calibrated as above "
          f"on a platform tilted {PLATFORM_TILT_DEG:g}°, {procedure.fixture_s:g} s still in the fixture (reference = "
          f"last 2 s), carried for the transfer time (counted from the reference), mounted with {RUNOUT_DEG:g}° clamp "
          f"runout, {procedure.wheel_s:g} s still on the wheel, rolled 180°, {procedure.wheel_s:g} s still again "
          "(two-point runout; reading = last 2 s of each). Drift fitted on "
          "the still periods with the grade's ARW; the prior is the grade's turn-on bias. Floor = the same run "
          "with the deterministic errors (" + ", ".join(DETERMINISTIC) + ") off. Total toe pools both axles; "
          f"camber from the {args.camber}.")
    print()
    full, floors = measure(toe_grades, toe_trials, args.seed, transfers, args.camber, verbose=True,
                           procedure=procedure)
    print_toe(full, floors)
    print()
    if args.json_out:
        with open(args.json_out, "w", encoding="utf-8") as f:
            json.dump({"rows": json_rows(full, floors, toe_trials)}, f)
        print(f"(rows written to {args.json_out})")
        print()
    n_blocks = toe_trials * len(transfers) * 4
    print("Wheels without a reading (a still block judged not still): "
          + ", ".join(f"{t.scenario.grade} {t.rejected}/{n_blocks}" for t in full))
    t2 = time.perf_counter()
    print(f"({t2 - t1:.0f} s)")
    print()
    if args.skip_long:
        return 0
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
