"""What an IMU sample looks like: one ``Sample``, a ``SampleBlock`` of arrays, and the bus quantisation.

The quantisation is the v1 contract's INTEGER16 scaling (sensor TPDO1/TPDO2, README "Protocol (v1)"):
Euler angles 180/32768 ° per LSB, accelerations 16/32768 g per LSB.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toecan.protocol.objects import ACCEL_G_PER_LSB, EULER_DEG_PER_LSB

__all__ = ["EULER_LSB_DEG", "ACCEL_LSB_G", "Sample", "SampleBlock", "quantize_euler_deg", "quantize_accel_g"]

Array = NDArray[np.float64]

# The old names of the contract's scalings (objects 0x2000 Euler, 0x2001 acceleration), kept for
# callers that import them from toecan.sim; the values are toecan.protocol's.
EULER_LSB_DEG = EULER_DEG_PER_LSB
ACCEL_LSB_G = ACCEL_G_PER_LSB


def quantize_euler_deg(euler_deg: ArrayLike) -> Array:
    """Round to the INTEGER16 180/32768 ° grid; yaw and roll wrap so +180° becomes −180° (count −32768)."""
    e = np.asarray(euler_deg, dtype=float)
    counts = np.rint(e / EULER_DEG_PER_LSB)
    counts = np.where(counts >= 32768, counts - 65536, counts)
    counts = np.clip(counts, -32768, 32767)
    return counts * EULER_DEG_PER_LSB


def quantize_accel_g(accel_g: ArrayLike) -> Array:
    """Round to the INTEGER16 16/32768 g grid, clipped to the representable ±16 g."""
    counts = np.clip(np.rint(np.asarray(accel_g, dtype=float) / ACCEL_G_PER_LSB), -32768, 32767)
    return counts * ACCEL_G_PER_LSB


@dataclass(frozen=True)
class Sample:
    """One IMU sample: time (s), Euler set (yaw, pitch, roll; deg), acceleration in G (g), flags."""

    t_s: float
    euler_deg: tuple[float, float, float]
    accel_g: tuple[float, float, float]
    fault: bool
    stationary_truth: bool


@dataclass(frozen=True)
class SampleBlock:
    """Consecutive samples as arrays: ``t_s (n,)``, ``euler_deg (n,3)``, ``accel_g (n,3)``, ``fault (n,)``,
    ``stationary_truth (n,)`` (the simulator's truth, for tests: False while the housing moves).

    Integer indexing gives a ``Sample``; slices and masks give a ``SampleBlock``.
    """

    t_s: Array
    euler_deg: Array
    accel_g: Array
    fault: NDArray[np.bool_]
    stationary_truth: NDArray[np.bool_]

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    def __getitem__(self, index: int | slice | Sequence[int] | NDArray[np.integer] | NDArray[np.bool_]) -> "Sample | SampleBlock":
        if isinstance(index, (int, np.integer)):
            i = int(index)
            return Sample(
                float(self.t_s[i]),
                tuple(float(x) for x in self.euler_deg[i]),  # type: ignore[arg-type]
                tuple(float(x) for x in self.accel_g[i]),  # type: ignore[arg-type]
                bool(self.fault[i]),
                bool(self.stationary_truth[i]),
            )
        return SampleBlock(
            self.t_s[index], self.euler_deg[index], self.accel_g[index], self.fault[index], self.stationary_truth[index]
        )

    def __iter__(self) -> Iterator[Sample]:
        for i in range(len(self)):
            yield self[i]  # type: ignore[misc]

    @staticmethod
    def empty() -> "SampleBlock":
        return SampleBlock(
            np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=bool), np.zeros(0, dtype=bool)
        )

    @staticmethod
    def concat(blocks: Sequence["SampleBlock"]) -> "SampleBlock":
        """One block of several, in order."""
        if not blocks:
            return SampleBlock.empty()
        return SampleBlock(
            np.concatenate([b.t_s for b in blocks]),
            np.concatenate([b.euler_deg for b in blocks]),
            np.concatenate([b.accel_g for b in blocks]),
            np.concatenate([b.fault for b in blocks]),
            np.concatenate([b.stationary_truth for b in blocks]),
        )
