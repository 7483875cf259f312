"""Sample sets → per-wheel estimators → live readings (toe, total toe, thrust, camber), as a stream.

One worker thread (``toecan-master-readings``) owns every estimator: the
Notifier thread only enqueues sample sets (``submit``), the procedure asks
for estimator work with ``call(fn)`` (run on the worker, result returned),
and wheel-state changes (lost, rebooting, back) come in with ``notify``. So
no estimator is touched by two threads and nothing slow runs on the
Notifier thread.

Per wheel (``WheelTrack``) a ``toecan.estimators.WheelEstimator`` once the
wheel's calibration is known (before that only a ``StationarityDetector``):
averaging window, stationarity, gyro drift from every still period, runout.
The four live in one ``toecan.estimators.WheelBank``, which pushes a sample
set's samples together and batches their stationarity checks and window
statistics; a track holds the master's policy for its wheel.
A ``LiveReading`` is published every ``reading_interval_s`` (and at once
when a wheel changes state): ``toecan.alignment.compute_alignment`` of the
four wheel readings, so every value carries its validity and 1σ.

Latency: a value is its window's mean, so while a wheel turns steadily it
is the wheel's value ``MasterConfig.live_lag_s`` (half the window) before
the reading's ``t_s``, published within ``reading_interval_s`` of that set
(``MasterConfig.live_latency_s``).

Live adjustment (``WheelTrack.begin_adjust`` / ``end_adjust``, the
procedure's ``adjust_toe``): the wheel's drift rate is frozen and its
reading stays valid while it turns within ``adjust_trend_limit_deg``
(``WheelLive.adjusting``; see ``WheelEstimator``, "Live adjustment").

A wheel's reading is valid only when all of these hold: heartbeat alive,
NMT state OPERATIONAL, samples fresh (none missing for ``stale_after_s``),
no bad input for a whole window (below), the sensor's status says its
calibration is valid, calibrated, referenced (zeroed in the fixture),
still, and still for a whole window (so the averaging window holds no
motion; during a live adjustment of it: its window readable, above).
Otherwise it is invalid and its values NaN in the result: never a stale
value as current.

Bad input. A sample the ingest flagged (``Sample.problem``: a value outside
the EDS limits or "not available", IMU fault or saturated, a reserved
status bit, two producers on one COB-ID), or one whose orientation moved
from the last accepted sample faster than ``max_rate_deg_per_s`` (an
impossible jump), never reaches an estimator. The wheel is invalid at once,
with the problem as its reason, and stays so until a whole window of good
samples has come since the last bad one; each bad sample is counted
(``WheelLive.rejected``), and the first of an episode (per kind) is
reported as an ``input-invalid`` event. A jump that persists (the next
samples agree with the jumped-to value, not with the one before: "jump
held") means the sensor's G0 moved under the master: the estimators start
afresh on the new values and a zeroed wheel's reference is lost (zero
again).

Reboot of a referenced wheel (its gyro restarted: the heading reference is
gone). Assumption, documented and flagged: the wheel did not move while its
sensor was away. Once the returned sensor is settled, its new reference is
its current window, the vertical is carried over from the old one, and its
heading and camber continue from the last valid values (``reanchored`` set,
heading 1σ increased by ``reanchor_sigma_deg`` in quadrature). If the
wheel was moving between its last valid reading and the loss, that
assumption has nothing to stand on: the wheel stays invalid ("reference
lost") until it is zeroed again. Rolling a re-anchored wheel needs a new
runout step (the old runout belongs to the old reference).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from concurrent.futures import Future
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, TypeVar

import numpy as np

from toecan.alignment import WHEELS, AlignmentResult, WheelReading, compute_alignment
from toecan.calibration import GravityReference, SensorFrame
from toecan.estimators import EstimatorError, Rot9, StationarityDetector, WheelBank, WheelEstimator
from toecan.estimators.fullres import FullResWindow
from toecan.geometry_twins import euler_rows, rotation_between_deg
from toecan.protocol import NmtState, StatusFlag

from .config import MasterConfig
from .ingest import Sample, SampleSet
from .stream import Stream

__all__ = ["WheelLive", "LiveReading", "WheelTrack", "ReadingsEngine"]

log = logging.getLogger("toecan.master.readings")
T = TypeVar("T")

#: How many seconds of raw samples each wheel keeps for the procedure (capture averages).
_HISTORY_S = 30.0
#: Frame timestamps this close to the wall clock are taken to be on it (``ReadingsEngine.wait_for(fresh=True)``).
_SAME_CLOCK_S = 5.0
#: Status bits as plain ints (IntFlag's ``&`` costs microseconds per sample).
_IMU_FAULT = int(StatusFlag.IMU_FAULT)
_CALIBRATION_VALID = int(StatusFlag.CALIBRATION_VALID)


#: ``ReadingsEngine.wait_for(sets=…)`` waits for the samples of its timeout at most this many timeouts long.
SETS_WAIT_FACTOR = 4.0

#: The longest a TPDO may come after its SYNC and still widen the jump allowance to its arrival (s); a
#: larger gap is a clock of another epoch, not a late answer. The ingest stamps the arrival on the clock of
#: the SYNC times (the frames' own in observed mode, the master's in marked mode), so a gap is the time
#: the answer really took: seconds when this master's process stalls under CPU load (a SYNC stamped, then
#: the process starved before the sensor's answer), which must not be taken for a jump of the sensor.
_MAX_ANSWER_LAG_S = 30.0


#: ``WheelTrack.discard_until_epoch`` while a ZERO is under way (every epoch is before it).
_HOLD_EPOCH = 2**62


@dataclass(frozen=True)
class WheelLive:
    """One wheel in a live reading.

    ``reading``: heading and camber with 1σ (runout-compensated and
    re-anchored where that applies); ``valid`` False with ``reasons`` saying
    why. ``still_for_s``: how long the sensor has been still (0 while
    moving). ``drift_deg_per_s``: the yaw drift estimated so far (removed
    from the heading when drift correction is on), NaN σ while unknown.
    """

    wheel: str
    valid: bool
    reading: WheelReading
    reasons: tuple[str, ...]
    alive: bool
    still: bool
    still_for_s: float
    settled: bool
    referenced: bool
    calibrated: bool
    reanchored: bool
    runout_compensated: bool
    position: int
    drift_deg_per_s: float
    drift_sigma_deg_per_s: float
    samples: int
    rejected: Mapping[str, int] = field(default_factory=lambda: MappingProxyType({}))  # bad samples refused, per kind
    full_resolution: bool = False  # the reading is of the sensor's full-resolution window (0x2220), not its PDOs
    adjusting: bool = False  # a live adjustment of this wheel is under way (drift frozen, the reading follows)


@dataclass(frozen=True)
class LiveReading:
    """The alignment now: ``result`` (toe both references, total toe, thrust, camber, cross camber,
    each with validity and 1σ) and the per-wheel state behind it."""

    epoch: int
    t_s: float
    result: AlignmentResult
    wheels: Mapping[str, WheelLive]

    @property
    def valid(self) -> bool:
        return all(w.valid for w in self.wheels.values())


def _accel_matrix_ppm(config: MasterConfig) -> np.ndarray | None:
    """The accelerometer matrix error the gravity camber's σ carries (3×3 ppm): the datasheet's scale
    factor on the diagonal and cross-axis off it; None when neither is configured."""
    if config.accel_scale_ppm is None and config.accel_cross_axis_ppm is None:
        return None
    m = np.full((3, 3), float(config.accel_cross_axis_ppm or 0.0))
    np.fill_diagonal(m, float(config.accel_scale_ppm or 0.0))
    return m


def detector_for(config: MasterConfig) -> StationarityDetector:
    """A wheel's stationarity detector as ``config`` sets it (before its calibration is known)."""
    return StationarityDetector(config.settle_s, config.spread_limit_deg, config.trend_limit_deg)


class WheelTrack:
    """The estimator state of one wheel (used on the readings worker thread only).

    Its estimator (or, before calibration, detector) lives in ``bank``, which
    the engine pushes the four wheels' samples through together: the track
    vets a sample (``accept``), and after the bank took it, ``after_push``
    follows up (motion since the last valid reading, re-anchoring).
    """

    def __init__(self, wheel: str, config: MasterConfig, bank: WheelBank | None = None) -> None:
        self.wheel = wheel
        self.config = config
        self.frame: SensorFrame | None = None
        self.calibration_sigma_deg = 0.0
        self.gravity: GravityReference | None = None  # this power cycle's, from the calibration poses
        self._bank = bank if bank is not None else WheelBank((wheel,), detector=lambda: detector_for(config))
        self._bank.install(wheel, None)
        self.alive = False
        self.suspended = False  # boot-up seen, not yet configured again
        self.fault = False
        self.referenced = False
        self.position = 0
        self.samples = 0
        # bad input (see the module docstring)
        self.nmt_state: int | None = None  # the latest heartbeat's state (None: not told yet)
        self.sensor_calibrated = True  # the last accepted sample's status bit 1
        self.rejected: dict[str, int] = {}  # bad samples per kind
        self.problem = ""  # the kind of the latest bad sample ("" none since the wheel was started)
        self.good_since_problem = 0  # accepted samples since then
        self._reported: set[str] = set()  # kinds reported in the current episode
        self.events: list[tuple[str, str]] = []  # (kind, detail) to report, taken by the engine
        self._prev: tuple[float, Rot9] | None = None  # the last accepted sample: time, eq. (1) rows
        self._jumped: tuple[float, Rot9] | None = None  # the last sample refused as a jump
        self.discard_until_epoch = -1
        self.last_t: float | None = None
        self.last_arrival: float | None = None
        self.history: deque[tuple[float, tuple[float, float, float], tuple[float, float, float]]] = deque(
            maxlen=max(int(_HISTORY_S * config.sample_rate_hz), 100)
        )
        # re-anchoring
        self.last_valid: WheelReading | None = None
        self.last_valid_R: np.ndarray | None = None
        self.moved_since_valid = False
        self.needs_anchor = False
        self.reference_lost = False
        self.reanchored = False
        self._old_up: np.ndarray | None = None
        self._old_R: np.ndarray | None = None
        self._anchor_reading: WheelReading | None = None
        self._offset_h = 0.0
        self._offset_c = 0.0
        self._offset_sigma = 0.0
        self._offset_sigma_c = 0.0
        # the sensor's full-resolution window (0x2220) latched in the current still period: the readings
        # use its mean while the sensor stays still (the truth does not move), at its time
        self.fine: FullResWindow | None = None

    @property
    def estimator(self) -> WheelEstimator | None:
        """The wheel's estimator (None until its calibration is known)."""
        return self._bank.estimator(self.wheel)

    def _new_estimator(self) -> WheelEstimator | None:
        if self.frame is None:
            return None
        c = self.config
        return WheelEstimator(
            self.wheel,
            self.frame,
            window_samples=c.window_samples,
            settle_s=c.settle_s,
            spread_limit_deg=c.spread_limit_deg,
            trend_limit_deg=c.trend_limit_deg,
            drift_correction=c.drift_correction,
            arw_deg_per_rt_h=c.arw_deg_per_rt_h,
            bias_prior_deg_per_h=c.bias_prior_deg_per_h,
            min_drift_period_s=c.min_drift_period_s,
            camber_source=c.camber_source,
            calibration_sigma_deg=self.calibration_sigma_deg,
            gravity_reference=self.gravity,
            accel_noise_g=c.accel_noise_g,
            euler_noise_deg=c.euler_noise_deg,
            accel_matrix_sigma_ppm=_accel_matrix_ppm(c),
            adjust_trend_limit_deg=c.adjust_trend_limit_deg,
        )

    # -- state changes -------------------------------------------------------

    def set_frame(self, frame: SensorFrame, sigma_deg: float = 0.0, gravity: GravityReference | None = None) -> None:
        """A (new) calibration: the estimator starts afresh; the wheel must be zeroed again.

        ``gravity``: the calibration poses' gravity reference (camber from gravity); None when the
        calibration was restored from the sensor (its accelerometer bias is not known then).
        """
        self.frame = frame
        self.gravity = gravity
        self.calibration_sigma_deg = float(sigma_deg) if math.isfinite(sigma_deg) else 0.0
        self.restart(self.discard_until_epoch)
        self.referenced = False
        self.needs_anchor = False
        self.reference_lost = False

    def restart(self, discard_until_epoch: int) -> None:
        """Samples up to ``discard_until_epoch`` belong to an old G0 (before a ZERO or a reboot)."""
        self.discard_until_epoch = discard_until_epoch
        self._bank.install(self.wheel, self._new_estimator())
        self.reanchored = False
        self._offset_h = self._offset_c = self._offset_sigma = self._offset_sigma_c = 0.0
        self.position = 0
        self.fine = None
        self._prev = self._jumped = None  # a new G0 (ZERO, reboot): the next sample starts the jump check

    def hold_samples(self) -> None:
        """Keep every sample out until the next ``restart``: a ZERO is under way, a sample may be of either G0."""
        self.discard_until_epoch = _HOLD_EPOCH

    def recalibrated(self, frame: SensorFrame, sigma_deg: float = 0.0) -> None:
        """A calibration told by the sensor (it was configured): ``set_frame``, except that a wheel waiting
        to re-anchor (same sensor, calibration restored) still re-anchors."""
        keep = self.needs_anchor, self._old_R, self._old_up, self.last_valid
        self.set_frame(frame, sigma_deg)
        if keep[0] and self.frame is not None:
            self.needs_anchor, self._old_R, self._old_up, self.last_valid = keep

    @property
    def reanchor_offset_deg(self) -> float:
        """The heading offset (deg) the last re-anchoring added to keep the heading continuous."""
        return self._offset_h

    def rebooted(self, epoch: int) -> None:
        """The gyro restarted: keep what re-anchoring needs, start a fresh estimator.

        The gravity reference goes: a power cycle draws a new accelerometer bias.
        """
        self.gravity = None
        est = self.estimator
        if self.referenced and not self.reference_lost and est is not None and est.up_G0 is not None:
            if self.last_valid is not None and self.last_valid_R is not None and not self.moved_since_valid:
                self.needs_anchor = True
                self._old_up = est.up_G0.copy()
                self._old_R = self.last_valid_R.copy()
            else:
                self.reference_lost = True
                self.needs_anchor = False
        self.restart(epoch)

    # -- samples -------------------------------------------------------------

    def accept(self, s: Sample, now_mono: float) -> tuple[float, tuple[float, float, float], tuple[float, float, float]] | None:
        """The sample for the estimators as ``(t, euler_deg, accel_g)``, or None when it is kept out of them
        (before the last restart, or bad input: counted and reported, see the module docstring).

        ``now_mono`` is the engine's clock (the one ``live`` judges freshness on)."""
        if s.epoch <= self.discard_until_epoch:
            return None
        t = s.t_s
        if self.last_t is not None and t <= self.last_t:
            t = self.last_t + 1e-6  # sample times must increase for the estimators
        self.last_t = t
        self.last_arrival = now_mono
        self.samples += 1
        self.fault = bool(s.status & _IMU_FAULT)
        rows = euler_rows(*s.euler_deg)
        problem = s.problem or self._jump(t, rows, s.arrival_s)
        if problem:
            self._refuse(problem)
            return None
        self._prev = (t, rows)
        self._jumped = None
        self.good_since_problem += 1
        if self.good_since_problem >= self.config.window_samples:
            self._reported.clear()  # a whole window clean: the episode is over
        self.sensor_calibrated = bool(s.status & _CALIBRATION_VALID)
        self.history.append((t, s.euler_deg, s.accel_g))
        return t, s.euler_deg, s.accel_g

    def _jump(self, t: float, rows: Rot9, arrival_s: float = math.nan) -> str:
        """"" or why this sample cannot follow the last accepted one (faster than ``max_rate_deg_per_s``).

        A sample that agrees with the one refused just before (not with the
        last accepted one) means the jump held, however much time has passed
        meanwhile: the allowance, which grows with the time since the last
        accepted sample, must not let a jumped stream back in.
        """
        prev = self._prev
        if prev is None:
            return ""
        jumped = self._jumped
        if jumped is not None and self._reachable(jumped, t, rows):
            # the jumped-to orientation holds: the sensor's output moved under the master for good
            step = rotation_between_deg(prev[1], rows)
            self._prev = None
            self.restart(self.discard_until_epoch)
            if self.referenced:
                self.reference_lost = True
                self.needs_anchor = False
            return (f"jump held: the orientation stays {step:.2f}° from where it was {t - prev[0]:.3f} s "
                    "before" + ("; the heading reference is lost: zero again" if self.referenced else ""))
        # A node that answered the SYNC late may send a newer sample than the SYNC's time (the
        # simulator beside a stalled master): its values are at most as new as the frame.
        newest = arrival_s if t < arrival_s <= t + _MAX_ANSWER_LAG_S else t
        if self._reachable(prev, newest, rows):
            return ""
        self._jumped = (t, rows)
        step = rotation_between_deg(prev[1], rows)
        return (f"impossible jump: {step:.2f}° in {t - prev[0]:.3f} s "
                f"(more than {self.config.max_rate_deg_per_s:g}°/s)")

    def _reachable(self, since: tuple[float, Rot9], t: float, rows: Rot9) -> bool:
        """Could the sensor have turned from ``since`` to ``rows`` by ``t`` (the newest time ``rows`` can be
        of) at ``max_rate_deg_per_s``?"""
        c = self.config
        dt = max(t - since[0], 1.0 / c.sample_rate_hz)
        return rotation_between_deg(since[1], rows) <= c.max_rate_deg_per_s * dt

    def _refuse(self, problem: str) -> None:
        """A bad sample: counted, kept out of the estimators; the wheel is invalid for a window."""
        kind, _, detail = problem.partition(": ")
        self.rejected[kind] = self.rejected.get(kind, 0) + 1
        self.problem = kind
        self.good_since_problem = 0
        if kind not in self._reported:
            self._reported.add(kind)
            self.events.append((kind, detail or kind))

    def after_push(self) -> None:
        """After the bank took this wheel's sample: motion since the last valid reading, re-anchoring."""
        if not self.still or self.adjusting:  # a wheel being adjusted moves, however slowly
            self.moved_since_valid = True
            self.fine = None
        if self.needs_anchor and self.settled:
            self._reanchor()

    # -- live adjustment -------------------------------------------------------

    @property
    def adjusting(self) -> bool:
        """A live adjustment of this wheel is under way (``begin_adjust``)."""
        est = self.estimator
        return est is not None and est.adjusting

    def begin_adjust(self) -> None:
        """The technician starts turning this wheel's tie rod: drift frozen, readings follow the turn
        (``WheelEstimator.begin_adjust``)."""
        if self.estimator is None:
            raise EstimatorError(f"{self.wheel}: no calibration, no live adjustment possible")
        self.estimator.begin_adjust()

    def end_adjust(self) -> None:
        if self.estimator is not None:
            self.estimator.end_adjust()

    # -- derived state -------------------------------------------------------

    @property
    def _det(self) -> StationarityDetector:
        return self._bank.detector(self.wheel)

    @property
    def still(self) -> bool:
        return bool(self._det.stationary)

    @property
    def still_for_s(self) -> float:
        """Time since the detector first found the sensor still (0 while moving).

        Counted from that verdict, not from the start of its window: the tail
        of a smooth motion can already pass the spread and trend limits, so
        only samples after the verdict are sure to be at rest.
        """
        d = self._det
        if not d.stationary or d.since_s is None or self.last_t is None:
            return 0.0
        return self.last_t - d.since_s

    @property
    def settled(self) -> bool:
        """Still, and (with an estimator) still for a whole window since: the window holds no motion."""
        if self.estimator is None:
            return self.still
        return self.still and self.still_for_s >= self.config.window_s - 0.5 / self.config.sample_rate_hz and (
            self.estimator.window.full
        )

    def heading_now_deg(self) -> float:
        """The heading of the latest accepted sample (deg; NaN before a reference): the caster sweep's live
        steer angle (``WheelEstimator.instant_heading_deg``), valid while the wheel moves."""
        est = self.estimator
        if est is None or self._prev is None or not self.referenced:
            return math.nan
        return est.instant_heading_deg(self._prev[1])

    def fresh(self, now_mono: float) -> bool:
        return self.last_arrival is not None and now_mono - self.last_arrival <= self.config.stale_s

    def accel_mean(self, t0: float, t1: float) -> np.ndarray | None:
        """Mean acceleration (g, in G) of the samples with time in [t0, t1]; None if there are none."""
        a = [acc for t, _, acc in self.history if t0 <= t <= t1]
        return np.mean(np.array(a), axis=0) if a else None

    # -- procedure operations --------------------------------------------------

    def set_fine(self, fine: FullResWindow | None) -> FullResWindow | None:
        """Keep the sensor's full-resolution window just latched (None: read from the PDOs) for the
        readings of this still period, stamped with the mean time of the window it stands for."""
        est = self.estimator
        if fine is None or est is None or not self.still or not len(est.window):
            self.fine = None
        elif fine.t_mean_s is None:
            w = est.window.estimate()
            self.fine = dataclasses.replace(fine, t_mean_s=w.t_mean_s, pdo_accel_mean_g=w.accel_mean_g)
        else:
            self.fine = dataclasses.replace(fine, pdo_accel_mean_g=self._pdo_accel_mean(fine))
        return self.fine

    def _pdo_accel_mean(self, fine: FullResWindow) -> np.ndarray | None:
        """The mean of the accepted PDO accelerometer samples of ``fine``'s window (its ``n`` samples about
        its mean time), the PDO mean the node's mean corrects; None where the history does not hold
        nearly all of them (a gap: the reading's own window stands in)."""
        if fine.t_mean_s is None:
            return None
        rate = self.config.sample_rate_hz
        half = 0.5 * (fine.n - 1) / rate + 0.5 / rate
        t0, t1 = fine.t_mean_s - half, fine.t_mean_s + half
        a = [acc for t, _, acc in self.history if t0 <= t <= t1]
        if len(a) < 0.9 * fine.n:
            return None
        return np.mean(np.array(a), axis=0)

    def set_reference(self, fine: FullResWindow | None = None) -> None:
        if self.estimator is None:
            raise EstimatorError(f"{self.wheel}: no calibration, no reference possible")
        self.estimator.set_reference(fine=self.set_fine(fine))
        self.referenced = True
        self.reference_lost = False
        self.needs_anchor = False
        self.reanchored = False
        self.position = 0
        self.last_valid = None
        self.moved_since_valid = False

    def _reanchor(self) -> None:
        est = self.estimator
        assert est is not None and self._old_R is not None and self._old_up is not None and self.last_valid is not None
        w = est.window.estimate()
        up_new = w.R_mean @ self._old_R.T @ self._old_up
        est.set_reference(up_G0=up_new)
        raw = est.reading()
        lv = self.last_valid
        self._offset_h = lv.heading_deg - raw.heading_deg
        self._offset_c = lv.camber_deg - raw.camber_deg
        extra = self.config.reanchor_sigma_deg
        self._offset_sigma = math.hypot(lv.heading_sigma_deg, extra)
        self._offset_sigma_c = math.hypot(lv.camber_sigma_deg, extra)
        self.needs_anchor = False
        self.reanchored = True
        self.moved_since_valid = False

    def live(self, now_mono: float) -> WheelLive:
        reasons: list[str] = []
        if not self.alive:
            reasons.append("lost")
        if self.suspended:
            reasons.append("rebooting")
        if self.alive and not self.fresh(now_mono):
            reasons.append("no samples")
        if self.nmt_state is not None and self.nmt_state != NmtState.OPERATIONAL:
            try:
                reasons.append(f"NMT {NmtState(self.nmt_state).label}")
            except ValueError:
                reasons.append(f"NMT state 0x{self.nmt_state:02X} unknown")
        if self.problem and self.good_since_problem < self.config.window_samples:
            reasons.append(self.problem)
        if self.fault and self.problem != "IMU fault":
            reasons.append("IMU fault")
        if self.frame is None:
            reasons.append("not calibrated")
        elif not self.sensor_calibrated:
            reasons.append("sensor says calibration not valid")
        if self.reference_lost:
            reasons.append("reference lost: zero again")
        elif self.needs_anchor:
            reasons.append("re-anchoring")
        elif not self.referenced:
            reasons.append("not zeroed")
        est = self.estimator
        if est is not None and est.follows:
            pass  # a live adjustment: the window's mean follows the turn (``WheelEstimator``, "Live adjustment")
        elif not self.still:
            # a window with a gap in its samples (a stall, lost frames) cannot say still; that is not motion.
            # The verdict's own basis counts, not the window now: samples that arrived after the check that
            # found the gap make the window judgeable before the next check judges it
            reasons.append("moving" if self._det.judged else "stillness unknown: samples missing")
        elif not self.settled:
            reasons.append("settling")
        reading = WheelReading.missing()
        if est is not None and self.referenced and not self.needs_anchor and not self.reference_lost and len(est.window):
            raw = est.reading(self.position, fine=self.fine)
            if math.isfinite(raw.heading_deg) and math.isfinite(raw.camber_deg):
                if self.reanchored:
                    raw = WheelReading(
                        raw.heading_deg + self._offset_h,
                        raw.camber_deg + self._offset_c,
                        math.hypot(raw.heading_sigma_deg, self._offset_sigma),
                        math.hypot(raw.camber_sigma_deg, self._offset_sigma_c),
                        valid=raw.valid,
                    )
                reading = raw
        valid = not reasons and reading.valid
        if not valid:
            if reading.valid:  # numbers exist but are not trustworthy now: hand out none
                reading = WheelReading.missing()
        else:
            self.last_valid = reading
            self.last_valid_R = est.window.estimate().R_mean if est is not None else None
            self.moved_since_valid = False
        rate, rate_sigma = (est.drift.estimate() if est is not None else (0.0, math.nan))
        return WheelLive(
            wheel=self.wheel,
            valid=valid,
            reading=reading,
            reasons=tuple(reasons),
            alive=self.alive,
            still=self.still,
            still_for_s=self.still_for_s,
            settled=self.settled,
            referenced=self.referenced,
            calibrated=self.frame is not None,
            reanchored=self.reanchored,
            runout_compensated=bool(est is not None and est.runout.ready),
            position=self.position,
            drift_deg_per_s=rate,
            drift_sigma_deg_per_s=rate_sigma,
            samples=self.samples,
            rejected=MappingProxyType(dict(self.rejected)),
            full_resolution=self.fine is not None and reading.valid,
            adjusting=bool(est is not None and est.adjusting),
        )


_STOP = object()


class ReadingsEngine:
    """The worker that turns sample sets into live readings; see the module docstring."""

    def __init__(
        self,
        config: MasterConfig,
        on_event: Callable[..., None] | None = None,
    ) -> None:
        self.config = config
        self._bank = WheelBank(WHEELS, detector=lambda: detector_for(config))
        self.tracks: dict[str, WheelTrack] = {w: WheelTrack(w, config, self._bank) for w in WHEELS}
        self.stream: Stream[LiveReading] = Stream("live readings")
        self.latest: LiveReading | None = None
        self._on_event = on_event
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="toecan-master-readings", daemon=True)
        self._last_pub_mono = 0.0  # the last reading published, for whatever reason
        self._last_set_pub_mono = 0.0  # the last reading published for a sample set
        #: the longest the worker stays silent: the publishing interval, and at least two SYNC periods
        self._idle_s = max(config.reading_interval_s, 2.0 / config.sample_rate_hz)
        self._epoch = 0
        self._t = 0.0
        self.sets = 0
        #: SYNC → live reading latencies (s, wall clock) of the last 10,000 readings published after a new set
        self.publish_latency_s: deque[float] = deque(maxlen=10000)
        self._fresh_set = False
        self._fresh_bad: set[str] | None = None  # wheels with new bad input: publish at once

    # -- any thread ------------------------------------------------------------

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._queue.put(_STOP)
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)
        self.stream.close()

    def submit(self, sample_set: SampleSet) -> None:
        """Enqueue a sample set (Notifier thread: never blocks)."""
        self._queue.put(sample_set)

    def notify(self, wheel: str, what: str, **data: Any) -> None:
        """A wheel-state change: lost, suspect (boot-up frame), rebooted, alive, configured."""
        self._queue.put(("notify", wheel, what, data))

    def call(self, fn: Callable[[], T], timeout_s: float = 10.0) -> T:
        """Run ``fn()`` on the worker thread (where the estimators live) and return its result."""
        if threading.current_thread() is self._thread:
            return fn()
        fut: Future[T] = Future()
        self._queue.put(("call", fn, fut))
        return fut.result(timeout=timeout_s)

    def wait_for(
        self, predicate: Callable[[LiveReading], bool], timeout_s: float, check: Callable[[], None] | None = None,
        *, fresh: bool = False, sets: int | None = None,
    ) -> LiveReading:
        """Block until a published reading satisfies ``predicate``; ``TimeoutError`` after ``timeout_s``.

        ``check()`` runs between readings (e.g. to raise when a wheel is lost).
        ``fresh``: only readings of samples taken after this call. The latest
        reading lags the bus; after a motion or a knock it may still say
        "settled" from samples that predate it.
        ``sets``: the timeout is also that many sample sets since the call: a wait for the sensors is a
        wait for their samples, and a process a loaded machine keeps stalling gets fewer of them per
        second of wall clock (after a stall the SYNCs are sent in a burst, late). It ends when both have
        passed, or after ``SETS_WAIT_FACTOR × timeout_s`` of wall clock all the same (a bus that stopped).
        """
        start = time.monotonic()
        deadline = start + timeout_s
        longest = start + timeout_s * SETS_WAIT_FACTOR
        first_set = self.sets
        since_s = self._bus_now() if fresh else -math.inf
        with self.stream.subscribe(maxsize=10) as sub:
            latest = self.latest
            if latest is not None and latest.t_s >= since_s and predicate(latest):
                return latest
            while True:
                if check is not None:
                    check()
                now = time.monotonic()
                left = deadline - now
                if left <= 0:
                    if sets is None or self.sets - first_set >= sets or now >= longest:
                        raise TimeoutError(f"condition not met within {timeout_s:g} s")
                    left = longest - now  # the samples of the timeout have not all come yet
                try:
                    r = sub.get(timeout_s=min(left, 0.25))
                except TimeoutError:
                    continue
                if r.t_s >= since_s and predicate(r):
                    return r

    def _bus_now(self) -> float:
        """Now, on the clock of the readings' ``t_s`` (the SYNC frames' timestamps).

        That is the wall clock on SocketCAN and the virtual bus; an interface
        stamping frames on its own clock gets "newer than the latest reading".
        """
        now = time.time()
        latest = self.latest
        if latest is None or abs(now - latest.t_s) < _SAME_CLOCK_S:
            return now
        return math.nextafter(latest.t_s, math.inf)

    # -- worker thread -------------------------------------------------------------

    def _run(self) -> None:
        while True:
            try:
                item = self._queue.get(timeout=self._idle_s)
            except queue.Empty:
                item = None
            if item is _STOP:
                return
            try:
                self._step(item)
            except Exception:
                log.exception("readings worker: item %r failed", type(item).__name__)

    def _step(self, item: Any, now_mono: float | None = None) -> None:
        """One queue item (``None``: the queue stayed empty for ``_idle_s``), then a reading if one is due.

        A sample set is published once ``reading_interval_s`` has passed since
        the last reading published for a sample set: a republication in
        between (after a notice, a call or an idle wait) does not hold it
        back. An idle wait republishes only when nothing came out for
        ``_idle_s``: while sets flow at the SYNC rate there is nothing new to
        say; once they stop, the readings go on and show why.
        """
        if isinstance(item, tuple) and item[0] == "call":
            _, fn, fut = item
            try:
                value = fn()
            except BaseException as exc:  # handed to the caller
                fut.set_exception(exc)
            else:
                # publish first: when the caller resumes, ``latest`` already reflects the change
                self._publish(time.monotonic() if now_mono is None else now_mono)
                fut.set_result(value)
            return
        now = time.monotonic() if now_mono is None else now_mono
        if isinstance(item, SampleSet):
            self._push(item, now)
        elif isinstance(item, tuple) and item[0] == "notify":
            self._notify(item[1], item[2], item[3])
        if isinstance(item, SampleSet):
            if now - self._last_set_pub_mono >= self.config.reading_interval_s or self._fresh_bad:
                # a wheel that turned invalid is said at once, not one interval later
                self._fresh_bad = None
                self._last_set_pub_mono = now
                self._publish(now)
        elif item is not None or now - self._last_pub_mono >= self._idle_s:
            self._publish(now)

    def _push(self, s: SampleSet, now_mono: float) -> None:
        self.sets += 1
        self._epoch = s.epoch
        self._t = s.t_s
        self._fresh_set = True
        anchoring = []
        accepted = {}
        for wheel, sample in s.samples.items():
            track = self.tracks[wheel]
            anchoring.append((wheel, track, track.needs_anchor))
            vetted = track.accept(sample, now_mono)
            if vetted is not None:
                accepted[wheel] = vetted
        # the wheels answered the same SYNC: the bank runs their due stationarity checks together
        refused = self._bank.push(accepted)
        for wheel, exc in refused.items():
            log.warning("%s: sample dropped: %s", wheel, exc)
        for wheel, track, was_anchoring in anchoring:
            if wheel in accepted and wheel not in refused:
                track.after_push()
            if was_anchoring and track.reanchored and self._on_event is not None:
                self._on_event("reanchored", wheel, offset_deg=track.reanchor_offset_deg)
            if track.events:
                events, track.events = track.events, []
                if self._fresh_bad is None:
                    self._fresh_bad = set()
                self._fresh_bad.add(wheel)
                for kind, detail in events:
                    log.warning("%s: bad input (%s): %s: readings invalid", wheel, kind, detail)
                    if self._on_event is not None:
                        self._on_event("input-invalid", wheel, reason=kind, detail=detail,
                                       count=track.rejected.get(kind, 0))

    def _notify(self, wheel: str, what: str, data: Mapping[str, Any]) -> None:
        track = self.tracks[wheel]
        if what == "lost":
            track.alive = False
        elif what == "suspect":
            track.suspended = True
        elif what == "bogus":
            track.suspended = False
        elif what == "rebooted":
            track.suspended = True
            track.rebooted(int(data.get("epoch", self._epoch)))
        elif what == "configured":
            track.suspended = False
            track.alive = True
            frame = data.get("frame")
            if frame is None and track.frame is not None:  # it holds none now (a new sensor in its place)
                track.frame = None
                track.restart(track.discard_until_epoch)  # no estimator without a calibration
                track.referenced = track.needs_anchor = False
            if frame is not None and (track.frame is None or not np.allclose(track.frame.k, frame.k, atol=1e-7)):
                track.recalibrated(frame, float(data.get("sigma_deg", 0.0)))
        elif what == "alive":
            track.alive = True
            track.suspended = False
        elif what == "nmt":
            track.nmt_state = int(data["state"])

    def _publish(self, now_mono: float) -> None:
        self._last_pub_mono = now_mono
        self._bank.refresh()  # the four wheels' window statistics in one vectorised pass, before each reads its own
        wheels = {w: t.live(now_mono) for w, t in self.tracks.items()}
        result = compute_alignment({w: lw.reading for w, lw in wheels.items()})
        reading = LiveReading(self._epoch, self._t, result, MappingProxyType(wheels))
        self.latest = reading
        if self._fresh_set:
            self._fresh_set = False
            self.publish_latency_s.append(time.time() - self._t)
        self.stream.publish(reading)
