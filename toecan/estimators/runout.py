"""Two-point runout: readings 180° of wheel rotation apart; mean = true value, half-difference = runout.

Pure math, no CAN.
"""

from __future__ import annotations

import math

from toecan.alignment import WheelReading

from .samples import EstimatorError

__all__ = ["RunoutCompensator"]



class RunoutCompensator:
    """Two-point runout: readings at wheel positions 0 and 1 (180° of wheel rotation apart).

    A clamp's wobble adds ``r·cos(α + φ)`` to the heading and ``r·sin(α + φ)``
    to the camber at wheel angle α, which changes sign over 180°: the mean of
    the two readings is the true value, the half-difference ``(v0 − v1)/2`` is
    the runout at position 0 (its negative at position 1). ``compensate``
    removes it from a reading taken at either position.
    """

    def __init__(self) -> None:
        self._readings: dict[int, WheelReading] = {}

    @staticmethod
    def _position(position: int) -> int:
        if position not in (0, 1) or isinstance(position, bool):
            raise EstimatorError(f"runout position must be 0 or 1 (180° apart), got {position!r}")
        return int(position)

    def add(self, position: int, reading: WheelReading) -> None:
        """Store the (uncompensated) reading at wheel position 0 or 1."""
        p = self._position(position)
        if not reading.valid:
            raise EstimatorError(f"the runout reading at position {p} is not valid")
        self._readings[p] = reading

    def clear(self) -> None:
        self._readings.clear()

    @property
    def ready(self) -> bool:
        return len(self._readings) == 2

    def _need(self) -> tuple[WheelReading, WheelReading]:
        if not self.ready:
            missing = [p for p in (0, 1) if p not in self._readings]
            raise EstimatorError(f"runout needs readings at positions 0 and 1; missing {missing}")
        return self._readings[0], self._readings[1]

    @property
    def runout_heading_deg(self) -> float:
        r0, r1 = self._need()
        return (r0.heading_deg - r1.heading_deg) / 2.0

    @property
    def runout_camber_deg(self) -> float:
        r0, r1 = self._need()
        return (r0.camber_deg - r1.camber_deg) / 2.0

    @property
    def true_reading(self) -> WheelReading:
        """The mean of the two readings: the runout-free heading and camber."""
        r0, r1 = self._need()
        return WheelReading(
            (r0.heading_deg + r1.heading_deg) / 2.0,
            (r0.camber_deg + r1.camber_deg) / 2.0,
            _sigma(r0.heading_sigma_deg, r1.heading_sigma_deg, math.nan, 0, None),
            _sigma(r0.camber_sigma_deg, r1.camber_sigma_deg, _common(r0, r1), 0, None),
            camber_common_sigma_deg=_common(r0, r1),
        )

    def compensate(self, reading: WheelReading, position: int) -> WheelReading:
        """``reading`` (taken at wheel position 0 or 1) with the runout removed.

        Its error is ``e − (e_p − e_o)/2`` (p the position's capture, o the other's), and the errors
        of readings of one wheel are not independent: they share the reference, and a gyro's drift
        carries into every later reading. The σ says so (``_sigma``): a reading that is the capture
        itself is the mean of the two captures.
        """
        p = self._position(position)
        r0, r1 = self._need()
        sign = 1.0 if p == 0 else -1.0
        cap = r0 if p == 0 else r1
        # the capture itself (the same window, the same options) or a reading of its own
        h_r = None if reading.heading_deg == cap.heading_deg else reading.heading_sigma_deg
        c_r = None if reading.camber_deg == cap.camber_deg else reading.camber_sigma_deg
        common = _common(r0, r1)
        return WheelReading(
            reading.heading_deg - sign * self.runout_heading_deg,
            reading.camber_deg - sign * self.runout_camber_deg,
            _sigma(r0.heading_sigma_deg, r1.heading_sigma_deg, math.nan, p, h_r),
            _sigma(r0.camber_sigma_deg, r1.camber_sigma_deg, common, p, c_r),
            valid=reading.valid,
            camber_common_sigma_deg=common,
        )


def _common(r0: WheelReading, r1: WheelReading) -> float:
    c = min(r0.camber_common_sigma_deg, r1.camber_common_sigma_deg)
    return c if math.isfinite(c) else math.nan


def _sigma(s0: float, s1: float, common: float, p: int, s_r: float | None) -> float:
    """1σ of ``e_r − (e_p − e_o)/2`` (``s_r`` None: the capture at p itself, i.e. the mean of the two).

    ``common`` finite: every reading's error is a shared part (σ ``common``) plus its own, independent
    of the others'. NaN: the errors are nested — the later capture's (the larger σ) is the earlier's
    plus an independent increment, and so is a later reading's (a gyro's drift and angle random walk).
    """
    if math.isnan(s0) or math.isnan(s1) or (s_r is not None and math.isnan(s_r)):
        return math.nan
    if math.isfinite(common):
        c2 = common * common
        n0, n1 = max(s0 * s0 - c2, 0.0), max(s1 * s1 - c2, 0.0)
        var = c2 + (n0 + n1) / 4.0
        if s_r is not None:
            var += max(s_r * s_r - c2, 0.0)
        return math.sqrt(var)
    lo2, hi2 = min(s0, s1) ** 2, max(s0, s1) ** 2
    d2 = hi2 - lo2  # the increment between the captures
    if s_r is None:
        return math.sqrt(lo2 + d2 / 4.0)
    later = max(s_r * s_r - hi2, 0.0)  # the increment since the later capture
    p_is_later = (s1 >= s0) == (p == 1)
    return math.sqrt(later + lo2 + (d2 / 4.0 if p_is_later else 9.0 * d2 / 4.0))

