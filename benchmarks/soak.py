"""Soak: an hour (or more) of four wheels standing still, faster than real time; does the master's cost stay flat?

Issues 13 and 14: the open drift period kept every still sample and its ARW
estimate ran over all of them for every reading, so a standing master's CPU
per reading and its memory grew with the time the wheels stood still.

The master's own path runs as in service, in this process and without a
bus: four simulated sensors (``toecan.sim``, on their wheels, zeroed after
10 s) give their samples; each SYNC epoch is marked
(``Ingest.mark_sync``) and its eight TPDO frames, encoded with the DBC
codecs, go through ``toecan.master.ingest.Ingest`` into the
``ReadingsEngine`` (calibrated estimators, drift correction, a live reading
every 0.1 s of simulated time). The simulated hours run as fast as the
machine allows: the engine is stepped directly with simulated time. Only
the master's part is timed (``time.process_time``); generating and encoding
the samples is not.

First, one ``DriftEstimator`` alone fed a still heading for an hour: its
cost per estimate and its memory (tracemalloc) after 1, 10, 30 and 60 min,
the figures issue 13 quotes. Then, per ``--every`` simulated minutes the CPU per reading (the sample
sets in between included) and per sample set, the RSS, Python's traced
memory with ``--tracemalloc``, and how many samples the open drift periods
keep. At the start (after the first minute) and at the end, ``--latency-s``
seconds in real time with the readings worker on its own thread, the SYNC
epochs paced at the SYNC rate: the SYNC-to-reading latency (from marking
the SYNC to the reading of its set on the stream) p50/p99/max.

    .venv/bin/python benchmarks/soak.py [--hours 1] [--hz 100] [--grade industrial] [--arw datasheet|estimated]
        [--every 10] [--latency-s 10] [--tracemalloc] [--estimator-only]

Figures, not a test: nothing here passes or fails.
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import statistics
import sys
import threading
import time
import tracemalloc

import can
import numpy as np

from toecan.alignment import WHEELS
from toecan.calibration import sensor_frame
from toecan.master import MasterConfig
from toecan.master import readings as readings_module
from toecan.master.ingest import Ingest, SampleSet
from toecan.master.readings import LiveReading, ReadingsEngine
from toecan.protocol import sensor_codecs
from toecan.sim import GRADES, SimulatedSensor, Vehicle

NODE_IDS = {"FL": 1, "FR": 2, "RL": 3, "RR": 4}
STATUS = 0x03  # stationary, calibration valid
CHUNK_S = 10.0  # samples generated per sensor at a time


def rss_mb() -> float:
    """Resident set size now (MB), from /proc; NaN where there is none."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


def kept_samples(engine: ReadingsEngine) -> int:
    """Samples the four open drift periods hold (the structure that used to grow)."""
    n = 0
    for track in engine.tracks.values():
        est = track.estimator
        period = getattr(getattr(est, "drift", None), "_period", None)
        if period is not None:
            n += len(getattr(period, "t", ()))
    return n


class Soak:
    def __init__(self, hz: float, grade: str, arw: str, seed: int) -> None:
        g = GRADES[grade]
        self.hz = hz
        self.config = MasterConfig(
            sync_hz=hz,
            arw_deg_per_rt_h=g.arw_deg_per_rt_h if arw == "datasheet" else None,
            bias_prior_deg_per_h=g.turn_on_bias_deg_per_h,
            stale_after_s=1e12,  # freshness is judged on the wall clock, which the fast phases outrun
        )
        self.engine = ReadingsEngine(self.config)
        self.threaded = False
        self.ingest = Ingest(NODE_IDS, on_sample_set=self._on_set, mode="marked")
        for w in WHEELS:
            self.ingest.set_active(w, True)
        self.codecs = {w: sensor_codecs(n) for w, n in NODE_IDS.items()}
        vehicle = Vehicle.demo()
        self.sensors: dict[str, SimulatedSensor] = {}
        for i, w in enumerate(WHEELS):
            s = SimulatedSensor(grade, seed=seed + i, rate_hz=hz, name=w)
            s.place_in_fixture(duration_s=1.0)
            s.mount(w, vehicle.toe_deg[w], vehicle.camber_deg[w], duration_s=1.0)
            s.advance(2.0)
            self.sensors[w] = s
            self.engine._step(("notify", w, "configured", {"frame": sensor_frame(s.k_true)}), 0.0)
        self.t0 = time.time() - 1e5  # the epochs' clock (any increasing time will do)
        self.epoch = 0
        self.sim_s = 0.0
        self._frames: list[list[can.Message]] = []
        self.readings = 0
        self.cpu_s = 0.0
        self.sets = 0
        self.sync_wall: dict[int, float] = {}
        self.latencies: list[float] = []
        self._seen_epochs: set[int] = set()
        self.engine.stream.add_callback(self._on_reading)

    # -- the master's path ------------------------------------------------------------------
    def _on_set(self, s: SampleSet) -> None:
        self.sets += 1
        if self.threaded:
            self.engine.submit(s)
        else:
            self.engine._step(s, s.t_s)  # simulated time drives the publishing interval

    def _on_reading(self, r: LiveReading) -> None:
        self.readings += 1
        if self.threaded and r.epoch not in self._seen_epochs and r.epoch in self.sync_wall:
            self._seen_epochs.add(r.epoch)
            self.latencies.append(time.perf_counter() - self.sync_wall[r.epoch])

    # -- the sensors' side (not timed) -----------------------------------------------------------
    def _refill(self, seconds: float = CHUNK_S) -> None:
        """Generate and encode the next ``seconds`` of samples (ahead of the epochs that send them)."""
        n = int(round(seconds * self.hz))
        blocks = {w: s.read(n) for w, s in self.sensors.items()}
        frames: list[list[can.Message]] = []
        ahead = len(self._frames)
        for k in range(n):
            counter = (self.epoch + ahead + len(frames) + 1) & 0xFF
            epoch_frames = []
            for w, (c1, c2) in self.codecs.items():
                b = blocks[w]
                e, a = b.euler_deg[k], b.accel_g[k]
                epoch_frames.append(can.Message(arbitration_id=c1.frame_id, is_extended_id=False,
                                                data=c1.encode([*e.tolist(), 1, 1, 0, 0, 0, counter])))
                epoch_frames.append(can.Message(arbitration_id=c2.frame_id, is_extended_id=False,
                                                data=c2.encode([*a.tolist(), 1, 1, 0, 0, 0, counter])))
            frames.append(epoch_frames)
        self._frames = frames[::-1] + self._frames  # popped from the end: the oldest last

    def _epoch_frames(self) -> list[can.Message]:
        if not self._frames:
            self._refill()
        return self._frames.pop()

    def step(self, wall: float | None = None) -> None:
        """One SYNC epoch: mark it, hand its eight frames to the ingest."""
        frames = self._epoch_frames()
        self.epoch += 1
        self.sim_s = self.epoch / self.hz
        t = self.t0 + self.sim_s
        c0 = time.process_time()
        if wall is not None:
            self.sync_wall[self.epoch + 0] = wall
        self.ingest.mark_sync(t)
        for m in frames:
            self.ingest.on_message_received(m)
        self.cpu_s += time.process_time() - c0

    def _wall_clock_publishing(self) -> None:
        """Between simulated and wall-clock phases: the publishing interval starts afresh on the new clock."""
        self.engine._last_set_pub_mono = self.engine._last_pub_mono = -math.inf

    def zero(self) -> None:
        for track in self.engine.tracks.values():
            track.set_reference()

    # -- phases -------------------------------------------------------------------------------------
    def run_fast(self, seconds: float) -> None:
        for _ in range(int(round(seconds * self.hz))):
            self.step()

    def latency(self, seconds: float) -> tuple[float, float, float, int, float]:
        """Real-time pacing with the worker thread: SYNC → reading p50, p99, max (ms), readings, CPU/reading."""
        self._refill(seconds + 1.0)  # encoded beforehand: the pacing loop only sends
        self._wall_clock_publishing()
        self.threaded = True
        self.latencies.clear()
        self._seen_epochs.clear()
        self.sync_wall.clear()
        worker = threading.Thread(target=self.engine._run, name="soak-readings", daemon=True)
        worker.start()
        period = 1.0 / self.hz
        r0, c0 = self.readings, time.process_time()
        next_t = time.perf_counter()
        end = next_t + seconds
        while next_t < end:
            now = time.perf_counter()
            if now < next_t:
                time.sleep(next_t - now)
            self.step(wall=time.perf_counter())
            next_t += period
        time.sleep(0.3)
        self.engine._queue.put(readings_module._STOP)
        worker.join(5.0)
        self.threaded = False
        self._wall_clock_publishing()
        cpu = time.process_time() - c0  # includes the worker thread and the (untimed-elsewhere) encoding
        lat = sorted(x * 1000.0 for x in self.latencies)
        n = self.readings - r0
        if not lat:
            return math.nan, math.nan, math.nan, n, math.nan
        p99 = lat[min(len(lat) - 1, int(math.ceil(0.99 * len(lat))) - 1)]
        return statistics.median(lat), p99, lat[-1], n, cpu / max(n, 1) * 1000.0


def estimator_alone(hz: float, minutes: list[float], seed: int) -> None:
    """One ``DriftEstimator`` (ARW estimated) fed a still heading: its cost per estimate and its memory.

    What issue 13 measured (0.03 ms and 0.4 MB after 1 min still, 1.9 ms and 23 MB after 60 min).
    """
    from toecan.estimators import DriftEstimator

    rng = np.random.default_rng(seed)
    est = DriftEstimator(None, min_duration_s=3.0)
    print("| still min | cost per estimate ms | estimator memory MB (tracemalloc) | kept samples |")
    print("|---|---|---|---|")
    tracing = tracemalloc.is_tracing()
    if not tracing:
        tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    t, h, n_done = 1.7e9, 0.0, 0
    for m in minutes:
        n = int(m * 60 * hz) - n_done
        steps = rng.normal(0.0, 0.09 / 60.0 / math.sqrt(hz), n).tolist()
        noise = rng.normal(0.0, 0.003, n).tolist()
        for k in range(n):
            t += 1.0 / hz
            h += steps[k]
            est.push(t, h + noise[k], True)
        n_done += n
        del steps, noise  # the input is not the estimator's memory
        mem = (tracemalloc.get_traced_memory()[0] - base) / 2**20
        reps, c0 = 0, time.process_time()
        while reps < 20 or time.process_time() - c0 < 0.2:
            est._version += 1  # a new sample since: the estimate is computed afresh, as for every reading
            est.estimate()
            reps += 1
        cost = (time.process_time() - c0) / reps * 1000.0
        kept = len(getattr(est._period, "t", ()))
        print(f"| {m:g} | {cost:.3f} | {mem:.1f} | {kept} |", flush=True)
    if not tracing:
        tracemalloc.stop()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", type=float, default=1.0, help="simulated standing time (default 1 h)")
    ap.add_argument("--hz", type=float, default=100.0, help="SYNC rate (default 100 Hz)")
    ap.add_argument("--grade", default="industrial", choices=sorted(GRADES), help="IMU grade (default industrial)")
    ap.add_argument("--arw", default="estimated", choices=["estimated", "datasheet"],
                    help="ARW estimated from the samples (the master's default, the costly case) or the datasheet's")
    ap.add_argument("--every", type=float, default=10.0, help="print a row every this many simulated minutes")
    ap.add_argument("--latency-s", type=float, default=10.0, help="real-time latency phase at start and end (s)")
    ap.add_argument("--tracemalloc", action="store_true", help="also trace Python's allocations (slower)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--estimator-only", action="store_true", help="only the drift estimator alone (a few seconds)")
    args = ap.parse_args(argv)
    if args.hours <= 0 or args.every <= 0 or args.hz <= 0:
        ap.error("--hours, --every and --hz must be positive")

    print("# toecan soak: four wheels standing still")
    print(f"command: python benchmarks/soak.py {' '.join(sys.argv[1:] if argv is None else argv)}")
    print(f"{args.hours:g} h simulated at {args.hz:g} Hz SYNC, grade {args.grade}, ARW {args.arw}; "
          f"numpy {np.__version__}, Python {sys.version.split()[0]}, pid {os.getpid()}")
    print()
    print("## one drift estimator alone (ARW estimated from the samples)")
    print()
    estimator_alone(args.hz, [1.0, 10.0, 30.0, 60.0], args.seed)
    print()
    print("## the master's path: four wheels")
    print()
    if args.estimator_only:
        return 0
    if args.tracemalloc:
        tracemalloc.start()
    soak = Soak(args.hz, args.grade, args.arw, args.seed)
    soak.run_fast(10.0)
    soak.zero()  # the reference in the fixture ... the wheels stand on from here
    soak.run_fast(50.0)
    gc.collect()
    start = soak.latency(args.latency_s)
    print("| simulated min | CPU per reading ms | CPU per sample set µs | RSS MB | traced MB | kept drift samples "
          "| all wheels valid |")
    print("|---|---|---|---|---|---|---|")

    def row() -> None:
        n_read, n_sets = soak.readings - marks["r"], soak.sets - marks["s"]
        cpu = soak.cpu_s - marks["c"]
        traced = tracemalloc.get_traced_memory()[0] / 2**20 if args.tracemalloc else math.nan
        latest = soak.engine.latest
        valid = bool(latest is not None and latest.valid)
        print(f"| {soak.sim_s / 60:.0f} | {cpu / max(n_read, 1) * 1000:.3f} | {cpu / max(n_sets, 1) * 1e6:.1f} "
              f"| {rss_mb():.1f} | {traced:.1f} | {kept_samples(soak.engine)} | {valid} |", flush=True)
        marks.update(r=soak.readings, s=soak.sets, c=soak.cpu_s)

    marks = {"r": soak.readings, "s": soak.sets, "c": soak.cpu_s}
    rss0 = rss_mb()
    wall0 = time.perf_counter()
    soak.run_fast(60.0)
    row()  # minute 2: the start
    total_s = args.hours * 3600.0
    every_s = args.every * 60.0
    while soak.sim_s < total_s - 1e-9:
        soak.run_fast(min(every_s - (soak.sim_s % every_s or 0.0), total_s - soak.sim_s) or every_s)
        row()
    wall = time.perf_counter() - wall0
    end = soak.latency(args.latency_s)
    print()
    print(f"{soak.sim_s / 3600:.2f} h simulated in {wall:.0f} s of wall time ({soak.sim_s / max(wall, 1e-9):.1f}× real "
          f"time); RSS {rss0:.1f} MB after the first minute, {rss_mb():.1f} MB at the end")
    print()
    print("| SYNC → reading (real time, worker thread) | p50 ms | p99 ms | max ms | readings | CPU per reading ms "
          "(all threads, sample encoding included) |")
    print("|---|---|---|---|---|---|")
    for name, (p50, p99, mx, n, cpu) in (("start (minute 1)", start), (f"end (after {soak.sim_s / 60:.0f} min)", end)):
        print(f"| {name} | {p50:.2f} | {p99:.2f} | {mx:.2f} | {n} | {cpu:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
