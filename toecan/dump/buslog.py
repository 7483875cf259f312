"""A deterministic, realistic candump ``-L`` log of a toecan bus, for tests and benchmarks.

At 500 kbit/s, per SYNC (100 Hz, from the master): the SYNC, then each
sensor's TPDO1 (Euler) and TPDO2 (acceleration) with the shared sample
counter as last byte (+1 per SYNC), in arbitration order and bus time; every
10th SYNC the master's three result TPDOs (the third with its own counter);
heartbeats of the four sensors and the master every 100 ms; at the start the
boot-ups and the NMT start; now and then SDO traffic (an expedited upload, a
download, a write refused with abort 0x08000022, a segmented upload of the
device name) and an EMCY with its reset. A few PDOs are dropped on purpose
(``drop_every``), so counter gaps are known.

The generator encodes by the v1 contract (README "Protocol (v1)") with ``struct``, not
with toecan's decoders, so tests that decode the log check those decoders.
"""

from __future__ import annotations

import math
import random
import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, TextIO

from toecan import protocol

__all__ = ["BusLogTruth", "iter_lines", "write_log", "DEVICE_NAME", "T0"]

T0 = 1_700_000_000  # seconds of the first frame
SYNC_PERIOD_US = 10_000
BIT_US = 2  # 500 kbit/s
DEVICE_NAME = "toecan wheel sensor FL"  # 22 bytes (FR, RL, RR alike): a segmented upload of 0x1008
_SENSOR = struct.Struct("<hhhBB")
_RESULTS = struct.Struct("<hhhh")
_TOTALS = struct.Struct("<hhhBB")


@dataclass
class BusLogTruth:
    """What the generated log contains, for tests to compare against."""

    frames: int = 0
    by_cob: Counter = field(default_factory=Counter)
    dropped: Counter = field(default_factory=Counter)  # COB-ID -> frames left out (counter gaps)
    sdo_aborts: int = 0
    emcys: int = 0
    segmented_uploads: int = 0
    first_us: int = 0
    last_us: int = 0
    bits_worst: int = 0  # 55 + 10 n per standard frame
    euler: dict[int, list[tuple[float, float, float]]] = field(default_factory=dict)  # kept if asked

    @property
    def duration_s(self) -> float:
        return (self.last_us - self.first_us) / 1e6


def _bits(n: int) -> int:
    return 55 + 10 * n


def _line(us: int, cob: int, data: bytes, channel: str) -> str:
    return f"({us // 1_000_000:010d}.{us % 1_000_000:06d}) {channel} {cob:03X}#{data.hex().upper()}\n"


def _sdo_sessions(node: int, rng: random.Random) -> list[list[tuple[int, bytes]]]:
    """The SDO exchanges the master runs now and then: lists of (COB-ID, data)."""
    rx, tx = 0x600 + node, 0x580 + node
    yaw_raw = rng.randint(-200, 200)
    name = DEVICE_NAME.replace("FL", protocol.NODE_WHEELS.get(node, "FL")).encode()
    segmented = [(rx, bytes([0x40, 0x08, 0x10, 0x00, 0, 0, 0, 0])),
                 (tx, bytes([0x41, 0x08, 0x10, 0x00]) + len(name).to_bytes(4, "little"))]
    toggle = 0
    for i in range(0, len(name), 7):
        chunk = name[i:i + 7]
        last = i + 7 >= len(name)
        segmented.append((rx, bytes([0x60 | toggle << 4, 0, 0, 0, 0, 0, 0, 0])))
        cmd = toggle << 4 | (7 - len(chunk)) << 1 | (1 if last else 0)
        segmented.append((tx, bytes([cmd]) + chunk.ljust(7, b"\0")))
        toggle ^= 1
    return [
        # expedited upload of yaw 0x2000:01 (INTEGER16)
        [(rx, bytes([0x40, 0x00, 0x20, 0x01, 0, 0, 0, 0])),
         (tx, bytes([0x4B, 0x00, 0x20, 0x01]) + struct.pack("<h", yaw_raw) + b"\0\0")],
        # expedited download: calibration command 0x2100:01 = CAPTURE (2)
        [(rx, bytes([0x2F, 0x00, 0x21, 0x01, 0x02, 0, 0, 0])),
         (tx, bytes([0x60, 0x00, 0x21, 0x01, 0, 0, 0, 0]))],
        # write to 0x2200:01 while OPERATIONAL: abort 0x08000022 (device state)
        [(rx, bytes([0x23, 0x00, 0x22, 0x01]) + struct.pack("<f", 0.01)),
         (tx, bytes([0x80, 0x00, 0x22, 0x01]) + (0x08000022).to_bytes(4, "little"))],
        segmented,
    ]


def iter_lines(frames: int = 100_000, seed: int = 1, channel: str = "vcan0", drop_every: int = 997,
               truth: BusLogTruth | None = None, keep_euler: bool = False) -> Iterator[str]:
    """The log's lines, ``frames`` of them (the last SYNC cycle may be cut short)."""
    rng = random.Random(seed)
    t = truth if truth is not None else BusLogTruth()
    sensors = list(protocol.DEFAULT_NODE_IDS.values())
    master = protocol.MASTER_NODE_ID
    counters = {n: rng.randrange(256) for n in sensors}
    result_counter = rng.randrange(256)
    base = {n: (rng.uniform(-0.5, 0.5), rng.uniform(-2, 2), rng.uniform(-2, 2)) for n in sensors}
    phase = {n: rng.uniform(0, 2 * math.pi) for n in sensors}
    if keep_euler:
        t.euler = {n: [] for n in sensors}
    euler_lsb = protocol.EULER_DEG_PER_LSB
    accel_lsb = protocol.ACCEL_G_PER_LSB
    produced = 0
    us = T0 * 1_000_000

    def emit(time_us: int, cob: int, data: bytes) -> str:
        nonlocal produced
        if not t.frames:
            t.first_us = time_us
        produced += 1
        t.frames += 1
        t.by_cob[cob] += 1
        t.bits_worst += _bits(len(data))
        t.last_us = time_us
        return _line(time_us, cob, data, channel)

    # start-up: boot-ups, NMT start all, first heartbeats are pre-operational
    for n in sensors + [master]:
        if produced >= frames:
            return
        us += rng.randint(200, 900)
        yield emit(us, 0x700 + n, b"\x00")
    us += 5_000
    if produced < frames:
        yield emit(us, 0x000, b"\x01\x00")
    sessions: list[tuple[int, list[tuple[int, bytes]]]] = []
    cycle = 0
    next_sdo_cycle = 150
    emcy_cycle, reset_cycle = 1234, 1534
    sync_us = us + SYNC_PERIOD_US
    while produced < frames:
        cycle += 1
        sync_us += SYNC_PERIOD_US
        now = sync_us + rng.randint(-30, 30)
        yield emit(now, 0x080, b"")
        if produced >= frames:
            return
        now += _bits(0) * BIT_US
        drop = (rng.choice(sensors), rng.randrange(2)) if drop_every and cycle % drop_every == 0 else None
        samples = {}
        for n in sensors:
            counters[n] = (counters[n] + 1) & 0xFF
            s = cycle * SYNC_PERIOD_US / 1e6
            b = base[n]
            yaw = b[0] + 0.05 * math.sin(0.3 * s + phase[n]) + rng.gauss(0, 0.01)
            pitch = b[1] + 0.02 * math.sin(0.2 * s) + rng.gauss(0, 0.01)
            roll = b[2] + rng.gauss(0, 0.01)
            raw = (round(yaw / euler_lsb), round(pitch / euler_lsb), round(roll / euler_lsb))
            if keep_euler:
                t.euler[n].append(tuple(v * euler_lsb for v in raw))  # type: ignore[arg-type]
            th, ph = math.radians(pitch), math.radians(roll)
            g = (-math.sin(th), math.cos(th) * math.sin(ph), math.cos(th) * math.cos(ph))
            acc = tuple(round((gi + rng.gauss(0, 0.002)) / accel_lsb) for gi in g)
            status = int(protocol.StatusFlag.STATIONARY | protocol.StatusFlag.CALIBRATION_VALID)
            samples[n] = (_SENSOR.pack(*raw, status, counters[n]), _SENSOR.pack(*acc, status, counters[n]))
        for pdo in (0, 1):  # arbitration: all TPDO1 (0x18x) before all TPDO2 (0x28x)
            for n in sensors:
                if drop == (n, pdo):
                    t.dropped[(0x180 if pdo == 0 else 0x280) + n] += 1
                    continue
                now += _bits(8) * BIT_US + rng.randint(0, 20)
                yield emit(now, (0x180 if pdo == 0 else 0x280) + n, samples[n][pdo])
                if produced >= frames:
                    return
        if cycle % 10 == 0:
            result_counter = (result_counter + 1) & 0xFF
            toe = [round(rng.gauss(0.05, 0.002) / protocol.RESULT_DEG_PER_LSB) for _ in sensors]
            camber = [round(rng.gauss(-0.5, 0.002) / protocol.RESULT_DEG_PER_LSB) for _ in sensors]
            totals = (toe[0] + toe[1], toe[2] + toe[3], (toe[2] - toe[3]) // 2)
            for cob, data in ((0x190, _RESULTS.pack(*toe)), (0x290, _RESULTS.pack(*camber)),
                              (0x390, _TOTALS.pack(*totals, 0xFF, result_counter))):
                now += _bits(8) * BIT_US + rng.randint(0, 20)
                yield emit(now, cob, data)
                if produced >= frames:
                    return
            for n in sensors + [master]:  # heartbeats every 100 ms, OPERATIONAL
                now += _bits(1) * BIT_US + rng.randint(0, 50)
                yield emit(now, 0x700 + n, b"\x05")
                if produced >= frames:
                    return
        if cycle == emcy_cycle or cycle == reset_cycle:
            node = sensors[2]
            code = 0xFF00 if cycle == emcy_cycle else 0x0000
            register = 0x81 if cycle == emcy_cycle else 0x00
            now += _bits(8) * BIT_US
            t.emcys += 1
            yield emit(now, 0x080 + node, struct.pack("<HB5s", code, register, b"\0" * 5))
            if produced >= frames:
                return
        if cycle >= next_sdo_cycle and not sessions:
            node = sensors[(cycle // 150) % len(sensors)]
            for exchange in _sdo_sessions(node, rng):
                sessions.append((node, exchange))
            next_sdo_cycle = cycle + 150
        if sessions:  # one request/response pair per cycle, in the gap after the PDOs
            node, exchange = sessions[0]
            for _ in range(2):
                cob, data = exchange.pop(0)
                now += _bits(8) * BIT_US + rng.randint(50, 400)
                if cob & 0x780 == 0x580 and data[0] == 0x80:
                    t.sdo_aborts += 1
                if cob & 0x780 == 0x580 and data[0] == 0x41:
                    t.segmented_uploads += 1
                yield emit(now, cob, data)
                if produced >= frames:
                    return
            if not exchange:
                sessions.pop(0)


def write_log(path: str | Path | TextIO, frames: int = 100_000, seed: int = 1, channel: str = "vcan0",
              drop_every: int = 997, keep_euler: bool = False) -> BusLogTruth:
    """Write the log to a file (or an open text stream); returns what it contains."""
    truth = BusLogTruth()
    lines = iter_lines(frames, seed, channel, drop_every, truth, keep_euler)
    if hasattr(path, "write"):
        for chunk in _chunks(lines):
            path.write(chunk)
        return truth
    with open(path, "w", encoding="ascii", newline="\n") as f:
        for chunk in _chunks(lines):
            f.write(chunk)
    return truth


def _chunks(lines: Iterator[str], size: int = 8192) -> Iterator[str]:
    buf: list[str] = []
    for line in lines:
        buf.append(line)
        if len(buf) >= size:
            yield "".join(buf)
            buf.clear()
    if buf:
        yield "".join(buf)


if __name__ == "__main__":
    import argparse
    import sys

    parser = argparse.ArgumentParser(description="Write a deterministic candump -L log of a toecan bus.")
    parser.add_argument("output", help="file to write, - for stdout")
    parser.add_argument("--frames", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=1)
    a = parser.parse_args()
    info = write_log(sys.stdout if a.output == "-" else a.output, a.frames, a.seed)
    print(f"{info.frames} frames, {info.duration_s:.1f} s", file=sys.stderr)
