"""The master's settings: bus timing, estimator windows, the calibration plan, plausibility limits.

All times in seconds, angles in degrees. Defaults are for a real lift; the
demo and the tests use ``MasterConfig.quick()`` (shorter captures, windows and
dwells — see its docstring for what that costs).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Literal

from toecan.calibration import DEFAULT_MAX_RESIDUAL_DEG, MIN_TURN_DEG
from toecan.protocol import DEFAULT_NODE_IDS, NUM_POSES, WHEELS

from .errors import ConfigError

__all__ = ["CalibrationPlan", "CasterPlan", "MasterConfig"]


def _positive(name: str, value: float, allow_zero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    if value < 0 or (value == 0 and not allow_zero):
        raise ConfigError(f"{name} must be {'≥' if allow_zero else '>'} 0, got {value!r}")
    return float(value)


def _int(name: str, value: int, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ConfigError(f"{name} must be an integer {lo}..{hi}, got {value!r}")
    return value


@dataclass(frozen=True)
class CalibrationPlan:
    """How a sensor's z-axis is calibrated on the platform.

    ``turns_deg``: the turns (+ = counter-clockwise seen from above) the
    technician makes one after the other, a pose is captured before the first
    and after each. The default 0 → +90 → +180 → +270 → +360 uses the pose
    table's widest spread (the estimator's error shrinks with the turn) and
    ends where it started, so a slide during the sequence shows in the
    residuals. Theorem 1 (the paper's reference) is computed beside it from
    the first pose with yaw in (+10°, +170°) (counter-clockwise) and the first
    with yaw in (−170°, −10°) (clockwise), relative to pose 0.

    ``samples_per_capture`` (0x2100 sub4, at the IMU rate) and
    ``stationarity_limit_deg`` (0x2100 sub5, peak-to-peak) are written to
    every sensor; a capture that ends "not still" (0x81) is repeated up to
    ``capture_attempts`` times in all.
    """

    turns_deg: tuple[float, ...] = (90.0, 90.0, 90.0, 90.0)
    samples_per_capture: int = 200
    stationarity_limit_deg: float = 0.2
    capture_attempts: int = 3

    def __post_init__(self) -> None:
        turns = tuple(float(t) for t in self.turns_deg)
        if not turns:
            raise ConfigError("a calibration plan needs at least two turns (three poses)")
        if len(turns) < 2:
            raise ConfigError("a calibration plan needs at least two turns (three poses): one turn cannot show a common axis")
        if len(turns) + 1 > NUM_POSES:
            raise ConfigError(
                f"a calibration plan of {len(turns)} turns needs {len(turns) + 1} poses, the pose table holds {NUM_POSES}"
            )
        for t in turns:
            if not math.isfinite(t) or not 0 < abs(t) <= 360:
                raise ConfigError(f"each turn must be a non-zero angle within ±360°, got {t!r}")
        object.__setattr__(self, "turns_deg", turns)
        _int("samples_per_capture", self.samples_per_capture, 10, 6000)
        lim = _positive("stationarity_limit_deg", self.stationarity_limit_deg)
        if not 0.01 <= lim <= 10.0:
            raise ConfigError(f"stationarity_limit_deg must be 0.01..10° (0x2100 sub5), got {lim!r}")
        _int("capture_attempts", self.capture_attempts, 1, 20)

    @property
    def n_poses(self) -> int:
        return len(self.turns_deg) + 1


@dataclass(frozen=True)
class CasterPlan:
    """How the caster sweep is run (``toecan.master.caster``); angles in degrees.

    ``sweep_deg``: the steering turn each way, measured live at the wheel on
    the turning side (10: caster and SAI; 20: also toe-out on turns, at
    ``toot_deg``); ``lock_heads``: the heads are locked to their clamps for the
    sweep, so the sensor follows the knuckle's whole rotation (the product
    prescribes it: a pendulum head hides the rotation about the spindle);
    ``method``: the estimator of caster and SAI ("direct": the steering axis
    from the gyro's relative rotations between the poses; "camber_change",
    the one toecan ships: the poses from gravity's roll and pitch and the
    gyro's heading, SAE 850219; ``toecan.steering``).
    Limits: "stop, you are there" within ``stop_window_deg`` of the target; a
    turn more than ``max_short_deg`` short of ``sweep_deg`` is too small; the
    sweep's end pose more than ``centre_limit_deg`` from its start is not back
    at centre; a rear sensor whose heading changed by more than
    ``rear_limit_deg`` (or 4σ of the change, if larger) moved: the vehicle
    rolled. ``feedback_s``: how often the live steer angle is looked at;
    ``rest_timeout_s``: how long a pose waits for the wheels to come to rest
    (None: the master's ``step_timeout_s``).
    ``frame_yaw_sigma_deg``: 1σ of the housing x-axis about k as the z-axis
    calibration leaves it (``sensor_frame`` takes the gyro's x: its yaw
    misalignment in the housing, which turns the thrust-line frame and mixes
    ε·tan SAI into caster; ``toecan.steering``), for an honest σ;
    ``accel_scale_ppm``/``accel_cross_axis_ppm``: the accelerometer's
    datasheet scale-factor and cross-axis errors (1σ), which scale the
    camber-change method's tilt changes.
    """

    sweep_deg: float = 10.0
    lock_heads: bool = True
    method: Literal["direct", "camber_change"] = "camber_change"
    stop_window_deg: float = 0.3
    max_short_deg: float = 1.5
    centre_limit_deg: float = 0.5
    rear_limit_deg: float = 0.05
    toot_deg: float = 20.0
    feedback_s: float = 0.1
    frame_yaw_sigma_deg: float = 0.0
    rest_timeout_s: float | None = None
    accel_scale_ppm: float = 0.0
    accel_cross_axis_ppm: float = 0.0

    def __post_init__(self) -> None:
        sweep = _positive("sweep_deg", self.sweep_deg)
        if not 5.0 <= sweep <= 25.0:
            raise ConfigError(f"sweep_deg must be 5..25° (0x3027 sub6), got {self.sweep_deg!r}")
        if self.method not in ("direct", "camber_change"):
            raise ConfigError(f"method must be 'direct' or 'camber_change', got {self.method!r}")
        if not isinstance(self.lock_heads, bool):
            raise ConfigError(f"lock_heads must be true or false, got {self.lock_heads!r}")
        for name in ("stop_window_deg", "max_short_deg", "centre_limit_deg", "rear_limit_deg", "toot_deg",
                     "feedback_s"):
            _positive(name, getattr(self, name))
        for name in ("frame_yaw_sigma_deg", "accel_scale_ppm", "accel_cross_axis_ppm"):
            _positive(name, getattr(self, name), allow_zero=True)
        if self.rest_timeout_s is not None:
            _positive("rest_timeout_s", self.rest_timeout_s)
        if self.max_short_deg >= sweep:
            raise ConfigError(f"max_short_deg ({self.max_short_deg:g}°) must be below sweep_deg ({sweep:g}°)")

    @property
    def measures_toe_out_on_turns(self) -> bool:
        """The sweep reaches the toe-out-on-turns angle (within ``max_short_deg``)."""
        return self.sweep_deg >= self.toot_deg


@dataclass(frozen=True)
class MasterConfig:
    """Everything the master can be told; see each field's comment.

    Bus and supervision:
      ``node_ids`` wheel → CANopen node id; ``sync_hz`` SYNC rate produced by
      the master (0 = another device produces SYNC; inside UML use 25–50);
      ``heartbeat_ms`` written to each sensor's 0x1017; a wheel is lost when
      no heartbeat came for ``lost_after_periods`` periods; ``stale_after_s``
      without a sample makes a wheel's readings invalid even while its
      heartbeat lasts (None: 5 SYNC periods, at least 0.3 s — a loaded
      Python process can pause a thread for ~0.1 s).
    Estimators (toecan.estimators):
      ``window_s`` averaging window, ``settle_s`` / ``spread_limit_deg`` /
      ``trend_limit_deg`` the stationarity rule, ``drift_correction`` and
      ``min_drift_period_s`` the gyro drift estimator, with the sensor's
      datasheet figures where known: ``arw_deg_per_rt_h`` (angle random walk;
      None = estimated from the samples) and ``bias_prior_deg_per_h`` (1σ
      turn-on bias; None = no prior), ``gyro_scale_ppm`` / ``gyro_cross_axis_ppm`` (1σ
      scale-factor and cross-axis errors: no z-axis fit can remove them, so they widen the
      calibration's σ; None = 0), ``accel_noise_g`` / ``euler_noise_deg`` (noise per sample of
      the accelerometer and of the fusion's Euler output, for the bias that averaging INTEGER16
      samples leaves; None = from the samples, conservatively); ``accel_scale_ppm`` /
      ``accel_cross_axis_ppm`` (1σ accelerometer scale-factor and cross-axis errors left
      uncalibrated, which tilt gravity camber; None = 0); ``full_resolution`` (read the
      sensors' full-resolution window means, object 0x2220, for the reference, the runout
      captures and the measurement, so their floor is the sensor's noise, not the INTEGER16
      PDO's step; a sensor without the object is read from its PDOs); ``camber_source``
      ("gravity", the default: the accelerometer against the platform's gravity reference, fused
      with the gyro's roll where that is better; the gyro's alone where there is no reference);
      ``reading_interval_s`` how often a live reading is published. A live value is its window's
      mean: while a wheel turns steadily it is the value ``live_lag_s`` (half the window) before
      the reading's ``t_s``, and the reading comes out within ``reading_interval_s`` of that set:
      ``live_latency_s``, the delay a technician watching a live adjustment sees.
      ``adjust_trend_limit_deg``: during a live adjustment (``Procedure.adjust_toe``) the adjusted
      wheel's reading stays valid while it turns, as long as its window's trend and spread are
      within this (a tie rod turned by hand moves the toe well under 0.3°/s).
    Procedure:
      ``calibration`` plan; ``caster`` the caster sweep's plan; limits ``max_residual_deg`` (sensor moved),
      ``min_turn_deg`` (turn too small), ``max_platform_tilt_deg`` (platform
      out of level); ``fixture_dwell_s`` how long the sensors stay still in
      the fixture after the reference (drift estimation); ``step_timeout_s``
      how long a step waits for a sensor to settle; ``reanchor_sigma_deg``
      added (in quadrature) to a wheel's heading after it came back from a
      reboot.
    Input checks (toecan.master.ingest, readings): ``max_rate_deg_per_s``
      the fastest a sensor's orientation can change between two samples
      (faster than any hand or wheel turns it, and than a MEMS gyro's range):
      a bigger step is an impossible jump, the sample is refused.

    On a lift (``toecan master --operator lift-controller``):
      ``nmt_startup`` CiA 302-2's 0x1F80 (NMT start-up); toecan acts on bit 0
      only: 1 = toecan is the NMT master (starts and stops the sensors), 0 =
      a managed device (another NMT master, the PLC, starts the nodes; toecan
      never sends an NMT command, configures sensors by SDO in
      PRE-OPERATIONAL when they are, and supervises heartbeats);
      ``plc_node_id`` / ``plc_heartbeat_ms`` the lift controller's heartbeat
      consumed by the master device (its 0x1016 sub5; 0 ms = not supervised):
      when it is missing that long, a running command ends (error 0x0204);
      ``reconnect_min_s`` / ``reconnect_max_s`` the backoff between attempts
      to reopen a bus that went away (doubling from min to max).
    """

    node_ids: Mapping[str, int] = field(default_factory=lambda: dict(DEFAULT_NODE_IDS))
    sync_hz: float = 100.0
    heartbeat_ms: int = 100
    lost_after_periods: float = 3.0
    stale_after_s: float | None = None
    sdo_timeout_s: float = 1.0
    sdo_attempts: int = 3
    boot_timeout_s: float = 10.0
    window_s: float = 1.5
    settle_s: float = 1.5
    spread_limit_deg: float = 0.03
    trend_limit_deg: float = 0.05
    drift_correction: bool = True
    min_drift_period_s: float = 3.0
    arw_deg_per_rt_h: float | None = None
    bias_prior_deg_per_h: float | None = None
    gyro_scale_ppm: float | None = None
    gyro_cross_axis_ppm: float | None = None
    camber_source: Literal["gyro", "accel", "gravity"] = "gravity"
    accel_noise_g: float | None = None
    euler_noise_deg: float | None = None
    accel_scale_ppm: float | None = None
    accel_cross_axis_ppm: float | None = None
    full_resolution: bool = True
    reading_interval_s: float = 0.1
    adjust_trend_limit_deg: float = 0.5
    calibration: CalibrationPlan = field(default_factory=CalibrationPlan)
    caster: CasterPlan = field(default_factory=CasterPlan)
    max_residual_deg: float = DEFAULT_MAX_RESIDUAL_DEG
    min_turn_deg: float = MIN_TURN_DEG
    max_platform_tilt_deg: float = 1.0
    fixture_dwell_s: float = 10.0
    step_timeout_s: float = 60.0
    reanchor_sigma_deg: float = 0.02
    max_rate_deg_per_s: float = 1000.0
    nmt_startup: int = 0x00000001
    plc_node_id: int = 0
    plc_heartbeat_ms: int = 0
    reconnect_min_s: float = 0.5
    reconnect_max_s: float = 10.0

    def __post_init__(self) -> None:
        ids = dict(self.node_ids)
        if set(ids) != set(WHEELS):
            raise ConfigError(f"node_ids must name exactly the wheels {', '.join(WHEELS)}, got {sorted(ids)}")
        for w, n in ids.items():
            _int(f"node id of {w}", n, 1, 127)
        if len(set(ids.values())) != len(ids):
            raise ConfigError(f"node ids must differ, got {ids}")
        if 0x10 in ids.values():
            raise ConfigError("node id 0x10 is the alignment master's own")
        object.__setattr__(self, "node_ids", MappingProxyType(ids))
        _positive("sync_hz", self.sync_hz, allow_zero=True)
        if self.sync_hz and not 1.0 <= self.sync_hz <= 1000.0:
            raise ConfigError(f"sync_hz must be 0 (external SYNC) or 1..1000 Hz, got {self.sync_hz!r}")
        _int("heartbeat_ms", self.heartbeat_ms, 10, 10000)
        if _positive("lost_after_periods", self.lost_after_periods) < 1.5:
            raise ConfigError(f"lost_after_periods must be ≥ 1.5 (heartbeat jitter), got {self.lost_after_periods!r}")
        if self.stale_after_s is not None:
            _positive("stale_after_s", self.stale_after_s)
        _positive("sdo_timeout_s", self.sdo_timeout_s)
        _int("sdo_attempts", self.sdo_attempts, 1, 10)
        for name in ("boot_timeout_s", "window_s", "settle_s", "spread_limit_deg", "trend_limit_deg",
                     "min_drift_period_s", "reading_interval_s", "max_residual_deg", "min_turn_deg",
                     "max_platform_tilt_deg", "step_timeout_s", "max_rate_deg_per_s"):
            _positive(name, getattr(self, name))
        _positive("fixture_dwell_s", self.fixture_dwell_s, allow_zero=True)
        _positive("adjust_trend_limit_deg", self.adjust_trend_limit_deg)
        _positive("reanchor_sigma_deg", self.reanchor_sigma_deg, allow_zero=True)
        for name in ("arw_deg_per_rt_h", "bias_prior_deg_per_h", "gyro_scale_ppm", "gyro_cross_axis_ppm",
                     "accel_noise_g", "euler_noise_deg", "accel_scale_ppm", "accel_cross_axis_ppm"):
            if getattr(self, name) is not None:
                _positive(name, getattr(self, name), allow_zero=True)
        if isinstance(self.nmt_startup, bool) or not isinstance(self.nmt_startup, int) \
                or self.nmt_startup not in (0, 1):
            raise ConfigError(f"nmt_startup (0x1F80) must be 0 (managed device) or 1 (NMT master): toecan acts on "
                              f"bit 0 only and refuses the other bits rather than ignore them, got {self.nmt_startup!r}")
        _int("plc_node_id", self.plc_node_id, 0, 127)
        _int("plc_heartbeat_ms", self.plc_heartbeat_ms, 0, 0xFFFF)
        if self.plc_heartbeat_ms and not self.plc_node_id:
            raise ConfigError("plc_heartbeat_ms needs plc_node_id (the lift controller's node id)")
        if self.plc_node_id and (self.plc_node_id in ids.values() or self.plc_node_id == 0x10):
            raise ConfigError(f"plc_node_id {self.plc_node_id} is a wheel sensor's or the master's own")
        if not 0 < _positive("reconnect_min_s", self.reconnect_min_s) <= _positive("reconnect_max_s",
                                                                                  self.reconnect_max_s):
            raise ConfigError("reconnect_min_s must not exceed reconnect_max_s")
        if self.camber_source not in ("gyro", "accel", "gravity"):
            raise ConfigError(f"camber_source must be 'gyro', 'accel' or 'gravity', got {self.camber_source!r}")
        if not isinstance(self.calibration, CalibrationPlan):
            raise ConfigError(f"calibration must be a CalibrationPlan, got {type(self.calibration).__name__}")
        if not isinstance(self.caster, CasterPlan):
            raise ConfigError(f"caster must be a CasterPlan, got {type(self.caster).__name__}")
        if self.window_samples < 2:
            raise ConfigError(
                f"window_s {self.window_s:g} s at {self.sample_rate_hz:g} Hz holds fewer than 2 samples"
            )

    # -- derived ----------------------------------------------------------

    @property
    def sample_rate_hz(self) -> float:
        """Samples per second per wheel in the stream (one per SYNC; 100 Hz assumed for external SYNC)."""
        return self.sync_hz if self.sync_hz else 100.0

    @property
    def window_samples(self) -> int:
        return int(round(self.window_s * self.sample_rate_hz))

    @property
    def live_lag_s(self) -> float:
        """How far a live value lags its reading's ``t_s`` while the wheel turns steadily (s): the averaging
        window's mean time is (N − 1)/2 sample periods before its newest sample."""
        return (self.window_samples - 1) / (2.0 * self.sample_rate_hz)

    @property
    def live_latency_s(self) -> float:
        """The stated latency of a live value (s): ``live_lag_s`` plus the publishing interval."""
        return self.live_lag_s + self.reading_interval_s

    @property
    def heartbeat_s(self) -> float:
        return self.heartbeat_ms / 1000.0

    @property
    def lost_after_s(self) -> float:
        return self.lost_after_periods * self.heartbeat_s

    @property
    def nmt_master(self) -> bool:
        """0x1F80 bit 0: toecan sends NMT commands (True) or is a managed device (False)."""
        return bool(self.nmt_startup & 0x1)

    @property
    def stale_s(self) -> float:
        if self.stale_after_s is not None:
            return self.stale_after_s
        return max(5.0 / self.sample_rate_hz, 0.3)

    def node_id(self, wheel: str) -> int:
        try:
            return self.node_ids[wheel]
        except KeyError:
            raise ConfigError(f"unknown wheel {wheel!r}; wheels are {', '.join(WHEELS)}") from None

    def replace(self, **changes: object) -> MasterConfig:
        return replace(self, **changes)  # type: ignore[arg-type]

    @classmethod
    def quick(cls, **changes: object) -> MasterConfig:
        """Short captures, windows and dwells for the demo and tests (a few seconds per step).

        50-sample captures (0.5 s at 100 Hz), a 1 s window and settle rule, a
        5 s dwell in the fixture (enough for one drift period). With the
        best IMU grade this stays well inside ±0.02°; with noisier grades the
        shorter averages cost accuracy.
        """
        base = dict(
            calibration=CalibrationPlan(samples_per_capture=50),
            window_s=1.0,
            settle_s=1.0,
            min_drift_period_s=2.0,
            fixture_dwell_s=5.0,
            step_timeout_s=30.0,
        )
        base.update(changes)
        return cls(**base)  # type: ignore[arg-type]
