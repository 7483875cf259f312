"""The rig's wheels, fed one SYNC's samples at once: per-wheel estimators with their work batched.

The four wheels answer the same SYNC, so their samples arrive together and
their stationarity checks fall due together (every ``check_interval_s`` of
sample time). Judged one by one, each check is a few vectorised numpy
passes over its window, and numpy's per-call cost dominates; the bank stacks
the windows of equal length (``window.estimate_blocks``) and judges them in
one pass, and does the same for the averaging windows before a reading.
Same answers as wheel by wheel (tests/test_estimators.py holds them equal).

Each wheel holds a ``WheelEstimator`` once its calibration is known, and
until then a bare ``StationarityDetector`` (so "still" is known before the
calibration). The bank talks to them through their public streaming API
(``push_rows`` / ``check`` / ``push_drift``, ``stale`` / ``rows`` /
``set_estimate``). Pure math, no CAN.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping

import numpy as np
from numpy.typing import ArrayLike

from toecan.geometry_twins import Rot9, euler_rows

from .samples import EstimatorError, one_sample
from .stationarity import StationarityDetector
from .wheel import WheelEstimator
from .window import WindowEstimate, estimate_blocks

__all__ = ["WheelBank"]


class WheelBank:
    """Per-wheel estimators (or, before calibration, detectors), pushed a SYNC's samples at once.

    ``detector`` makes a wheel's bare ``StationarityDetector`` (at the start
    and whenever ``install(wheel, None)`` starts it afresh).
    """

    def __init__(self, wheels: Iterable[str], detector: Callable[[], StationarityDetector] = StationarityDetector) -> None:
        self._make_detector = detector
        self._estimators: dict[str, WheelEstimator | None] = {}
        self._detectors: dict[str, StationarityDetector] = {}
        for w in wheels:
            self.install(w, None)

    @property
    def wheels(self) -> tuple[str, ...]:
        return tuple(self._detectors)

    def install(self, wheel: str, estimator: WheelEstimator | None) -> None:
        """Start ``wheel`` afresh: with ``estimator`` (calibrated), else with a new bare detector."""
        self._estimators[wheel] = estimator
        self._detectors[wheel] = estimator.detector if estimator is not None else self._make_detector()

    def estimator(self, wheel: str) -> WheelEstimator | None:
        """The wheel's estimator; None while it has no calibration."""
        return self._estimators[wheel]

    def detector(self, wheel: str) -> StationarityDetector:
        """The detector whose verdict says whether the wheel is still (its estimator's, once it has one)."""
        return self._detectors[wheel]

    def push(self, samples: Mapping[str, tuple[float, ArrayLike, ArrayLike]]) -> dict[str, EstimatorError]:
        """One sample per wheel (``(t_s, euler_deg, accel_g)``, a SYNC's worth), the due checks judged together.

        A sample the estimators refuse loses nothing else: the others go on,
        and the refusals come back per wheel (an empty dict: all taken).
        """
        refused: dict[str, EstimatorError] = {}
        taken: list[tuple[WheelEstimator, float, Rot9]] = []
        due: list[tuple[StationarityDetector, float]] = []
        for wheel, (t_s, euler_deg, accel_g) in samples.items():
            est = self._estimators[wheel]
            try:
                t, e, a = one_sample(t_s, euler_deg, accel_g)
                R = euler_rows(*e)
                check = est.push_rows(t, R, a) if est is not None else self._detectors[wheel].push_rows(t, R, a)
            except EstimatorError as exc:
                refused[wheel] = exc
                continue
            if check:
                due.append((self._detectors[wheel], t))
            if est is not None:
                taken.append((est, t, R))
        self._check(due)
        for est, t, R in taken:
            est.push_drift(t, R)
        return refused

    @staticmethod
    def _check(due: list[tuple[StationarityDetector, float]]) -> None:
        """Judge the detectors, each at its time; those holding windows of equal length in one pass."""
        groups: dict[int, list[tuple[StationarityDetector, float]]] = {}
        for det, now in due:
            if det.judgeable:
                groups.setdefault(det.sample_count, []).append((det, now))
            else:
                det.check(now)  # too short to judge: "not still", nothing to compute
        for group in groups.values():
            stats = _batch([det.rows() for det, _ in group])
            for (det, now), w in zip(group, stats):
                det.check(now, w)

    def refresh(self) -> None:
        """Bring the wheels' window estimates up to date at once (each ``window.estimate()`` then answers
        at once): before a reading of all four. Windows of equal length take one vectorised pass."""
        stale: dict[int, list[WheelEstimator]] = {}
        for est in self._estimators.values():
            if est is not None and est.window.stale:
                stale.setdefault(len(est.window), []).append(est)
        for group in stale.values():
            for est, w in zip(group, _batch([est.window.rows() for est in group])):
                est.window.set_estimate(w)


def _batch(blocks: list[np.ndarray]) -> list[WindowEstimate]:
    return estimate_blocks(np.stack(blocks))
