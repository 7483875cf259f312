"""Scripted technician procedures on a ``SimulatedSensor``, recorded sample by sample.

The intrinsic calibration's faces procedure (``toecan.intrinsic.faces_procedure``):
the technician turns and tips the sensor from one still pose to the next on
the level platform; the recording holds every sample, and the still windows
say which samples each pose's average is taken from.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from toecan.sim.samples import SampleBlock
from toecan.sim.sensor import SimulatedSensor

__all__ = ["StillRecording", "record_still_poses"]


@dataclass(frozen=True)
class StillRecording:
    """Every sample of a procedure and the (start, stop) index ranges of its still poses."""

    block: SampleBlock
    windows: list[tuple[int, int]]


def record_still_poses(
    sensor: SimulatedSensor,
    steps: Sequence[tuple[str, object]],
    *,
    dwell_s: float = 2.0,
    settle_s: float = 0.5,
    turn_s: float = 1.5,
    tip_s: float = 2.0,
) -> StillRecording:
    """Carry out ``steps`` (``("turn", deg)`` / ``("tip", support_rotvec_deg)``), still ``dwell_s`` at each pose.

    The first pose is where the sensor is. After each motion the technician
    waits ``settle_s`` before the pose's window starts.
    """
    rate = sensor.rate_hz
    blocks: list[SampleBlock] = []
    windows: list[tuple[int, int]] = []
    n = 0

    def take(seconds: float, still: bool) -> None:
        nonlocal n
        k = max(1, int(round(seconds * rate)))
        b = sensor.read(k)
        if still:
            windows.append((n, n + k))
        blocks.append(b)
        n += k

    take(settle_s, False)
    take(dwell_s, True)
    for kind, arg in steps:
        if kind == "turn":
            sensor.turn(float(arg), duration_s=turn_s)  # type: ignore[arg-type]
            take(turn_s + settle_s, False)
        elif kind == "tip":
            sensor.tip(arg, duration_s=tip_s)
            take(tip_s + settle_s, False)
        else:
            raise ValueError(f"unknown step {kind!r}; steps are 'turn' and 'tip'")
        take(dwell_s, True)
    return StillRecording(SampleBlock.concat(blocks), windows)
