"""Named IMU grades: the error figures a simulated wheel sensor is built from.

Every figure is 1σ unless it says otherwise, and each one carries its source
or the rationale behind it (see ``ImuGrade.source`` and the table in the
module below). Datasheet "±" tolerances are read as 3σ limits throughout.

How the figures enter the model (``toecan.sim.imu``):

- ``euler_noise_deg``: white noise added to each Euler angle of each sample
  (the fusion filter's output jitter; the paper's "noise per Euler sample").
- ``arw_deg_per_rt_h``: angle random walk, σ(t) = ARW·√t of the integrated
  gyro angle on every axis.
- ``turn_on_bias_deg_per_h``: the gyro bias left after the sensor's start-up
  bias calibration, drawn again at every power-on, per axis.
- ``bias_instability_deg_per_h`` with ``bias_tau_s``: in-run bias drift,
  modelled as a bias random walk of strength BI/√τ per √s (the AirSim IMU
  model's choice, which the MPU-6000 figures below come from).
- ``scale_factor_ppm`` / ``cross_axis_ppm``: the gyro's scale-factor matrix
  M (diagonal / off-diagonal), fixed at manufacture; a true rotation
  increment Δθ adds M·Δθ of error.
- ``accel_noise_g`` / ``accel_bias_g``: accelerometer white noise per sample
  and turn-on bias per axis (redrawn at power-on).
- ``accel_scale_ppm`` / ``accel_cross_axis_ppm``: the accelerometer's
  matrix M_a (diagonal / off-diagonal), fixed at manufacture: it reports
  ``(I + M_a)·f`` for a specific force f. What the intrinsic calibration
  (``toecan.intrinsic``) estimates, with the bias and the gyro's M.
- ``misalignment_deg``: 1σ per axis of the small rotation between housing
  and gyro axes (R_SG), which the paper's calibration exists to remove: typically up to a
  few degrees for a sensor in its housing.
- ``rate_hz``: output data rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

__all__ = ["ImuGrade", "GRADES", "get_grade"]


@dataclass(frozen=True)
class ImuGrade:
    """The error figures of one IMU grade (degrees, hours, g; 1σ)."""

    name: str
    euler_noise_deg: float
    arw_deg_per_rt_h: float
    turn_on_bias_deg_per_h: float
    bias_instability_deg_per_h: float
    scale_factor_ppm: float
    cross_axis_ppm: float
    accel_noise_g: float
    accel_bias_g: float
    misalignment_deg: float
    rate_hz: float = 100.0
    bias_tau_s: float = 500.0
    source: str = ""
    accel_scale_ppm: float = 0.0
    accel_cross_axis_ppm: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name in ("name", "source"):
                continue
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"ImuGrade {self.name!r}: {f.name} must be a finite number >= 0, got {v!r}")
        if self.rate_hz <= 0:
            raise ValueError(f"ImuGrade {self.name!r}: rate_hz must be > 0, got {self.rate_hz!r}")
        if self.bias_tau_s <= 0:
            raise ValueError(f"ImuGrade {self.name!r}: bias_tau_s must be > 0, got {self.bias_tau_s!r}")

    def replace(self, **changes: object) -> "ImuGrade":
        """A copy with some figures changed, e.g. ``GRADES["consumer"].replace(euler_noise_deg=0)``."""
        return replace(self, **changes)  # type: ignore[arg-type]

    @property
    def bias_random_walk_deg_per_h_per_rt_s(self) -> float:
        """Strength of the in-run bias random walk: BI/√τ (°/h per √s)."""
        return self.bias_instability_deg_per_h / math.sqrt(self.bias_tau_s)


# A start-up bias calibration that averages T seconds of a still gyro leaves a
# residual bias of ARW/√T; the grades below assume T = 3 s (ARW in °/√h times
# 60/√3 gives °/h).
_STARTUP_CAL_S = 3.0


def _residual_turn_on_bias(arw_deg_per_rt_h: float) -> float:
    return arw_deg_per_rt_h * 60.0 / math.sqrt(_STARTUP_CAL_S)


GRADES: dict[str, ImuGrade] = {
    "ideal": ImuGrade(
        name="ideal",
        euler_noise_deg=0.0,
        arw_deg_per_rt_h=0.0,
        turn_on_bias_deg_per_h=0.0,
        bias_instability_deg_per_h=0.0,
        scale_factor_ppm=0.0,
        cross_axis_ppm=0.0,
        accel_noise_g=0.0,
        accel_bias_g=0.0,
        misalignment_deg=1.5,
        source="No sensor errors at all (tests, debugging); misalignment as 'paper' so calibration has work to do.",
    ),
    "paper": ImuGrade(
        name="paper",
        euler_noise_deg=0.01,
        arw_deg_per_rt_h=0.0,
        turn_on_bias_deg_per_h=0.0,
        bias_instability_deg_per_h=0.0,
        scale_factor_ppm=0.0,
        cross_axis_ppm=0.0,
        accel_noise_g=0.0,
        accel_bias_g=0.0,
        misalignment_deg=1.5,
        source=(
            "The case Theorem 1 of Young & Hsu (2019) is stated for: 0.01° white noise per Euler sample and nothing else. "
            "Misalignment 1.5° per axis: 'typically up to a few degrees' read as ~2σ."
        ),
    ),
    "consumer": ImuGrade(
        name="consumer",
        euler_noise_deg=0.01,
        arw_deg_per_rt_h=0.30,
        turn_on_bias_deg_per_h=_residual_turn_on_bias(0.30),  # 10.4 °/h
        bias_instability_deg_per_h=4.6,
        scale_factor_ppm=10_000.0,
        cross_axis_ppm=6_700.0,
        accel_noise_g=0.0028,
        accel_bias_g=0.017,
        misalignment_deg=1.5,
        accel_scale_ppm=10_000.0,
        accel_cross_axis_ppm=6_700.0,
        source=(
            "InvenSense MPU-6000 class, uncalibrated chip. ARW 0.30 °/√h and bias stability 4.6 °/h with τ = 500 s: "
            "AirSim ImuSimpleParams (Greenheck 2009), = datasheet rate noise 0.005 °/s/√Hz × 60. "
            "Turn-on bias: residual of a 3 s start-up calibration, ARW/√3 s = 10.4 °/h (same order as the ≈0.4 °/min = "
            "24 °/h MPU9250 DMP yaw drift users report). Scale factor ±3 %, cross-axis ±2 % (datasheet, as 3σ): "
            "the cross-axis error tilts the reported axis of a 30° turn by ≈0.5° from k_true, a floor no "
            "estimator of k from Euler sets can beat. "
            "Euler noise 0.01°: accelerometer tilt noise 400 µg/√Hz through a ~1 s complementary filter "
            "(0.023 °/√Hz / √(4·1 s) ≈ 0.011°). Accel noise 400 µg/√Hz × √50 Hz ≈ 2.8 mg; zero-g offset ±50 mg "
            "(datasheet, as 3σ). Misalignment 1.5°: breakout board in a plastic housing, 'up to a few degrees'. "
            "Accelerometer sensitivity ±3 % and cross-axis ±2 % (datasheet initial tolerance, as 3σ)."
        ),
    ),
    "industrial": ImuGrade(
        name="industrial",
        euler_noise_deg=0.003,
        arw_deg_per_rt_h=0.09,
        turn_on_bias_deg_per_h=_residual_turn_on_bias(0.09),  # 3.1 °/h
        bias_instability_deg_per_h=0.8,
        scale_factor_ppm=1_000.0,
        cross_axis_ppm=290.0,
        accel_noise_g=0.0005,
        accel_bias_g=0.001,
        misalignment_deg=0.5,
        accel_scale_ppm=500.0,
        accel_cross_axis_ppm=290.0,
        source=(
            "Analog Devices ADIS16495-1 class, factory calibrated (ADI calls it tactical grade): ARW 0.09 °/√h, "
            "in-run bias stability 0.8 °/h, axis-to-axis misalignment ±0.05° (→ cross-axis 290 ppm 1σ), "
            "axis-to-package ±0.25° (datasheet Rev. C). Turn-on bias: ARW/√3 s = 3.1 °/h. Assumed (no datasheet "
            "figure quoted here): scale factor 1000 ppm, Euler noise 0.003° (below the 0.0055° output LSB), "
            "accel noise 0.5 mg and bias 1 mg, accel scale factor 500 ppm and cross-axis 290 ppm (the gyro's axis-to-axis figure). "
            "Misalignment 0.5°: package figure plus mounting in the housing."
        ),
    ),
    "navigation": ImuGrade(
        name="navigation",
        euler_noise_deg=0.001,
        arw_deg_per_rt_h=0.002,
        turn_on_bias_deg_per_h=0.0035,
        bias_instability_deg_per_h=0.0035,
        scale_factor_ppm=5.0,
        cross_axis_ppm=5.0,
        accel_noise_g=0.0001,
        accel_bias_g=0.000025,
        misalignment_deg=0.5,
        accel_scale_ppm=50.0,
        accel_cross_axis_ppm=20.0,
        source=(
            "Honeywell HG9900 ring-laser-gyro IMU, openly published brochure figures (as quoted by IS4S NavToolkit "
            "hg9900_model): gyro bias 0.0035 °/h, ARW 0.002 °/√h, gyro scale factor 5 ppm, accel bias 25 µg. "
            "Assumed: in-run instability equal to the bias figure, cross-axis equal to scale factor, Euler noise "
            "0.001°, accel noise 0.1 mg, accel scale factor 50 ppm and cross-axis 20 ppm. Misalignment 0.5°: mounting of the unit in the housing. "
            "Earth rate (15.04 °/h·sin latitude) dwarfs this grade's drift: enable latitude_deg to see it."
        ),
    ),
}


def get_grade(grade: "str | ImuGrade") -> ImuGrade:
    """The grade named ``grade`` (or ``grade`` itself), with a clear error for unknown names."""
    if isinstance(grade, ImuGrade):
        return grade
    if isinstance(grade, str):
        try:
            return GRADES[grade]
        except KeyError:
            raise ValueError(f"unknown IMU grade {grade!r}; known grades: {', '.join(sorted(GRADES))}") from None
    raise TypeError(f"IMU grade must be a name or an ImuGrade, got {type(grade).__name__}")
