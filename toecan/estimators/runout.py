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
            0.5 * math.hypot(r0.heading_sigma_deg, r1.heading_sigma_deg),
            0.5 * math.hypot(r0.camber_sigma_deg, r1.camber_sigma_deg),
        )

    def compensate(self, reading: WheelReading, position: int) -> WheelReading:
        """``reading`` (taken at wheel position 0 or 1) with the runout removed.

        The sigma adds the runout's own: (σ0² + σ1²)/4.
        """
        p = self._position(position)
        r0, r1 = self._need()
        sign = 1.0 if p == 0 else -1.0
        s_h = 0.5 * math.hypot(r0.heading_sigma_deg, r1.heading_sigma_deg)
        s_c = 0.5 * math.hypot(r0.camber_sigma_deg, r1.camber_sigma_deg)
        return WheelReading(
            reading.heading_deg - sign * self.runout_heading_deg,
            reading.camber_deg - sign * self.runout_camber_deg,
            math.hypot(reading.heading_sigma_deg, s_h),
            math.hypot(reading.camber_sigma_deg, s_c),
            valid=reading.valid,
        )

