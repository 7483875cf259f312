"""Per-wheel streaming estimators: decoded samples → averaged orientation → wheel readings.

A sample is ``(t_s, euler_deg, accel_g)``: time in seconds, the Euler set
(yaw, pitch, roll, degrees, G relative to G0, eq. 1) and the acceleration in
G (g). One module per concept, each fed sample by sample (``push``) or by a
block the caller knows to be one still period (``push_block``, the fast path
the accuracy benchmark uses):

- ``window``: ``AveragingWindow``, the last N samples → mean orientation
  (``geometry.mean_rotation``), mean acceleration, spread, standard error.
- ``stationarity``: ``StationarityDetector``, "settled" when the spread stays
  under a limit with no trend over a time window (0.03° over 1.5 s, the rule
  an open-source phone-based aligner uses for a "settled" reading).
- ``drift``: ``DriftEstimator``, the slope (°/s) of an angle while the sensor
  is still, with its uncertainty, combined over several still periods.
- ``fullres``: ``FullResWindow``, a sensor's own mean of its window (object
  0x2220), finer than the mean of its INTEGER16 PDO samples (``refine``).
- ``runout``: ``RunoutCompensator``, two readings 180° of wheel rotation
  apart; mean = true value, half-difference = runout.
- ``wheel``: ``WheelEstimator`` ties them to ``calibration.heading_deg`` /
  ``camber_deg`` and yields ``alignment.WheelReading``.
- ``bank``: ``WheelBank``, the rig's wheels pushed one SYNC's samples at once,
  their checks and window statistics batched.
- ``samples``: the sample checks and ``EstimatorError``.

Pure math, no CAN. Deviations of samples from a mean orientation are rotation
vectors in the gyro body frame G, in degrees.

Cost (the master runs four wheels at 100 Hz on one thread): a streamed sample
costs a few microseconds of scalar ``math`` — eq. (1) and the heading through
the optimised twins in ``toecan.geometry_twins``, one row written into each
sample buffer, O(1) running sums for the open drift period. Window statistics
are vectorised over the buffered array, and only when asked for (a published
reading, a stationarity check every ``check_interval_s``); every answer is
cached until the next sample.
"""

from __future__ import annotations

from toecan.geometry_twins import Rot9, euler_rows, rotation_between_deg, rotation_step_deg

from .bank import WheelBank
from .drift import DriftEstimator, DriftPeriod, fit_drift_period
from .fullres import FullResWindow
from .runout import RunoutCompensator
from .samples import EstimatorError
from .stationarity import StationarityDetector
from .wheel import WheelEstimator
from .window import AveragingWindow, WindowEstimate, window_estimate

__all__ = [
    "EstimatorError",
    "WindowEstimate",
    "window_estimate",
    "AveragingWindow",
    "StationarityDetector",
    "DriftPeriod",
    "fit_drift_period",
    "DriftEstimator",
    "FullResWindow",
    "RunoutCompensator",
    "WheelEstimator",
    "WheelBank",
    "rotation_step_deg",
    "rotation_between_deg",
    "euler_rows",
    "Rot9",
]
