"""The bus budget: how much of a CAN bus toecan's own frames take, per SYNC rate and bit rate.

Pure arithmetic (no CAN): a classical CAN frame with an 11-bit identifier and
``n`` data bytes is 47 + 8n bits, plus at most one stuff bit per four of the
34 + 8n bits stuffing applies to (the worst case a load budget must assume).
Per SYNC: the SYNC frame (0 bytes) and each sensor's TPDO1 and TPDO2 (8 bytes
each); every ``result_every``-th SYNC the master's four result TPDOs
(8 bytes each: toe, camber, totals, and the steering sweep's caster/SAI); per heartbeat period one 1-byte heartbeat from each sensor
and from the master. SDO traffic (configuration, captures) comes in bursts
and is left out: the share keeps room for it and for the other devices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["frame_bits", "BusLoad", "bus_load", "max_sync_hz", "DEFAULT_SHARE", "BITRATES", "RESULT_TPDOS"]

#: The share of the bit rate toecan's periodic frames may take by default (the rest: SDO, the PLC, others).
DEFAULT_SHARE = 0.5
#: The bit rates of CiA 301's table the README's budget shows.
BITRATES = (125_000, 250_000, 500_000, 1_000_000)
#: The master's result TPDOs sent every ``result_every``-th SYNC (0x190, 0x290, 0x390, 0x490).
RESULT_TPDOS = 4


def frame_bits(data_bytes: int) -> int:
    """Worst-case bits of a classical CAN frame, 11-bit identifier, ``data_bytes`` 0..8, stuffing included."""
    if not 0 <= data_bytes <= 8:
        raise ValueError(f"a classical CAN frame carries 0..8 data bytes, got {data_bytes}")
    return 47 + 8 * data_bytes + (34 + 8 * data_bytes - 1) // 4


@dataclass(frozen=True)
class BusLoad:
    """toecan's periodic traffic: bits per second and the share of ``bitrate`` it takes."""

    bits_per_s: float
    bitrate: int

    @property
    def share(self) -> float:
        return self.bits_per_s / self.bitrate


def _bits_per_s(sync_hz: float, sensors: int, result_every: int, heartbeat_ms: int) -> float:
    per_sync = frame_bits(0) + 2 * sensors * frame_bits(8) + RESULT_TPDOS * frame_bits(8) / result_every
    heartbeats = (sensors + 1) * frame_bits(1) * 1000.0 / heartbeat_ms
    return sync_hz * per_sync + heartbeats


def bus_load(sync_hz: float, bitrate: int, *, sensors: int = 4, result_every: int = 10,
             heartbeat_ms: int = 100) -> BusLoad:
    """toecan's worst-case load at ``sync_hz`` on a ``bitrate`` bus (e.g. 100 Hz, 125 kbit/s: 97%)."""
    if not bitrate > 0:
        raise ValueError(f"the bit rate must be > 0, got {bitrate!r}")
    return BusLoad(_bits_per_s(sync_hz, sensors, result_every, heartbeat_ms), int(bitrate))


def max_sync_hz(bitrate: int, share: float = DEFAULT_SHARE, *, sensors: int = 4, result_every: int = 10,
                heartbeat_ms: int = 100) -> float:
    """The highest whole SYNC rate (Hz) whose load stays within ``share`` of ``bitrate`` (0 if none fits)."""
    budget = share * bitrate - _bits_per_s(0.0, sensors, result_every, heartbeat_ms)
    per_sync = _bits_per_s(1.0, sensors, result_every, heartbeat_ms) - _bits_per_s(0.0, sensors, result_every,
                                                                                   heartbeat_ms)
    return float(max(math.floor(budget / per_sync), 0))
