"""Never a wrong value published valid (issue 14): every bad input makes that wheel invalid at once.

The first tests drive the readings worker step by step with hand-made sample
sets (no bus, no timing). The last one is the issue's case on the virtual
bus: FR's real TPDO1 switched off, a TPDO1 stream with yaw −32768, pitch
0x7FFF, roll −32768 and a matching counter in its place, then the other bad
inputs in turn; it checks the API readings, the result frames 0x190/0x290/
0x390 (decoded with cantools from dbc/toecan.dbc, as a lift controller
would) and the report.
"""

from __future__ import annotations

import contextlib
import math
import struct
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import canopen
import cantools
import numpy as np
import pytest

from test_master_rig import Rig, fast_config
from toecan.alignment import WHEELS
from toecan.calibration import sensor_frame
from toecan.master import MasterConfig
from toecan.master.device import MasterDevice
from toecan.master.ingest import Sample, SampleSet
from toecan.master.readings import LiveReading, ReadingsEngine
from toecan.protocol import NmtState, StatusFlag
from toecan.report import AlignmentReport
from toecan.sim import GRADES
from toecan.testing import wait_until

ROOT = Path(__file__).resolve().parent.parent
DBC = str(ROOT / "dbc" / "toecan.dbc")
SENSOR_EDS = str(ROOT / "eds" / "toe_sensor.eds")
SIM_EDS = str(ROOT / "eds" / "toe_sensor_sim.eds")
MASTER_EDS = str(ROOT / "eds" / "toe_master.eds")
RATE = 100.0
OK_STATUS = int(StatusFlag.STATIONARY | StatusFlag.CALIBRATION_VALID)
T0 = 1.7e9


# ------------------------------------------------------------------ the readings worker, step by step
class Worker:
    """A ReadingsEngine fed FR's samples one SYNC at a time, its clock given (no thread, no timing)."""

    def __init__(self) -> None:
        self.config = MasterConfig.quick(sync_hz=RATE, window_s=0.5, settle_s=0.5, reading_interval_s=0.01)
        self.events: list[tuple[str, str, dict[str, Any]]] = []
        self.engine = ReadingsEngine(self.config, on_event=lambda k, w, **d: self.events.append((k, w, d)))
        self.epoch = 0
        self.engine._step(("notify", "FR", "configured", {"frame": sensor_frame((0.0, 0.0, 1.0))}), 0.0)
        self.track = self.engine.tracks["FR"]

    def push(self, euler: tuple[float, float, float] = (0.1, 0.2, 0.3), *, status: int = OK_STATUS,
             problem: str = "", n: int = 1, skip: int = 0, late_s: float = 0.0) -> LiveReading:
        self.epoch += skip  # sample sets lost on the way
        for _ in range(n):
            self.epoch += 1
            t = T0 + self.epoch / RATE
            s = Sample("FR", self.epoch, t, euler, (0.0, 0.0, 1.0), status, self.epoch & 0xFF, problem,
                       arrival_s=t + 0.001 + late_s)
            self.engine._step(SampleSet(self.epoch, t, {"FR": s}), 1000.0 + 0.02 * self.epoch)  # each published
        assert self.engine.latest is not None
        return self.engine.latest

    def fr(self) -> Any:
        assert self.engine.latest is not None
        return self.engine.latest.wheels["FR"]

    def input_events(self) -> list[dict[str, Any]]:
        return [d for k, w, d in self.events if k == "input-invalid" and w == "FR"]


@pytest.fixture
def worker() -> Worker:
    w = Worker()
    w.push(n=100)
    w.track.set_reference()
    w.push(n=100)
    assert w.fr().valid, w.fr().reasons
    return w


def test_a_flagged_sample_makes_the_wheel_invalid_at_once_and_for_a_whole_window(worker: Worker) -> None:
    good = worker.fr().reading
    r = worker.push(problem="value out of range: TPDO1 Pitch 32767 counts outside the EDS limits")
    fr = r.wheels["FR"]
    assert not fr.valid and "value out of range" in fr.reasons  # the very next reading
    assert math.isnan(fr.reading.heading_deg) and math.isnan(fr.reading.camber_deg)
    assert math.isnan(r.result.toe_deg["FR"]) and not r.result.valid["toe_deg"]["FR"]
    assert math.isnan(r.result.camber_deg["FR"]) and not r.result.valid["camber_deg"]["FR"]
    assert dict(fr.rejected) == {"value out of range": 1}
    (ev,) = worker.input_events()
    assert ev["reason"] == "value out of range" and "Pitch 32767" in ev["detail"] and ev["count"] == 1
    # good samples again: invalid until a whole window (50 samples) of them has come
    worker.push(n=worker.config.window_samples - 1)
    assert not worker.fr().valid and "value out of range" in worker.fr().reasons
    worker.push()
    assert worker.fr().valid, worker.fr().reasons
    assert worker.fr().reading.heading_deg == pytest.approx(good.heading_deg, abs=1e-9)  # the bad one never entered


def test_a_bad_stream_never_settles_into_a_number_and_is_reported_once(worker: Worker) -> None:
    for _ in range(600):  # six seconds of it: far longer than the window and the stationarity rule
        r = worker.push(problem="value not available: TPDO1 Yaw −32768 (0x8000)")
        assert not r.wheels["FR"].valid and math.isnan(r.result.toe_deg["FR"])
    assert worker.fr().rejected["value not available"] == 600
    assert len(worker.input_events()) == 1  # one event per episode, not one per sample
    worker.push(n=worker.config.window_samples)
    worker.push(problem="value not available: TPDO1 Yaw −32768 (0x8000)")
    assert len(worker.input_events()) == 2  # a new episode after a clean window


@pytest.mark.parametrize("status, reason", [
    (OK_STATUS | StatusFlag.IMU_FAULT, "IMU fault"),
    (OK_STATUS & ~StatusFlag.CALIBRATION_VALID, "sensor says calibration not valid"),
])
def test_the_sensor_status_is_believed(worker: Worker, status: int, reason: str) -> None:
    problem = "IMU fault: TPDO1 status 0x0B" if status & StatusFlag.IMU_FAULT else ""
    r = worker.push(status=status, problem=problem)
    assert not r.wheels["FR"].valid and reason in r.wheels["FR"].reasons
    assert math.isnan(r.result.toe_deg["FR"])


def test_a_one_sample_jump_is_refused_and_the_stream_goes_on(worker: Worker) -> None:
    good = worker.fr().reading
    r = worker.push((30.1, 0.2, 0.3))  # 30° in 10 ms: 3000°/s
    assert not r.wheels["FR"].valid and "impossible jump" in r.wheels["FR"].reasons
    assert "30.00°" in worker.input_events()[0]["detail"]
    worker.push(n=worker.config.window_samples)  # back where it was: a glitch
    assert worker.fr().valid and worker.fr().reading.heading_deg == pytest.approx(good.heading_deg, abs=1e-9)
    assert not worker.track.reference_lost


def test_a_jump_that_stays_loses_the_heading_reference(worker: Worker) -> None:
    worker.push((30.1, 0.2, 0.3), n=2)  # the output moved for good: G0 moved under the master
    assert worker.track.reference_lost
    worker.push((30.1, 0.2, 0.3), n=300)  # it settles there, but the heading has nothing to stand on
    fr = worker.fr()
    assert not fr.valid and "reference lost: zero again" in fr.reasons and fr.still
    assert [e["reason"] for e in worker.input_events()] == ["impossible jump", "jump held"]
    assert "zero again" in worker.input_events()[-1]["detail"]


def test_a_jumped_stream_is_not_let_back_in_by_the_time_that_passes(worker: Worker) -> None:
    # Found on the bus: the allowance grows with the time since the last accepted sample; after a few
    # lost sets a jumped stream fitted into it and settled, valid, 90° off.
    worker.push((90.1, 0.2, 0.3))
    r = worker.push((90.1, 0.2, 0.3), skip=12)  # 130 ms later: 90° would be "reachable" at 1000°/s
    assert "jump held" in r.wheels["FR"].reasons and worker.track.reference_lost
    worker.push((90.1, 0.2, 0.3), n=300)
    assert not worker.fr().valid


def test_a_turn_at_the_fastest_plausible_rate_is_no_jump(worker: Worker) -> None:
    # 900°/s (9° per sample at 100 Hz): faster than a hand or a wheel turns the sensor, but possible
    for k in range(1, 41):
        worker.push((0.1 + 9.0 * k, 0.2, 0.3))
    assert worker.fr().rejected == {} and worker.input_events() == []


def test_a_late_answer_carrying_a_newer_sample_is_no_jump(worker: Worker) -> None:
    # The sensor answered this SYNC 0.3 s late with its newest sample (a simulator beside a stalled
    # master): 150° from the last one is 15000°/s by the SYNC times, but only 500°/s by the frame's.
    worker.push((150.1, 0.2, 0.3), late_s=0.3)
    assert worker.fr().rejected == {} and worker.input_events() == []


def test_a_late_answer_does_not_hide_a_jump_too_fast_even_for_its_arrival(worker: Worker) -> None:
    r = worker.push((150.1, 0.2, 0.3), late_s=0.05)  # 150° in 61 ms of arrival time: 2500°/s
    assert "impossible jump" in r.wheels["FR"].reasons


def test_an_arrival_time_of_another_clock_widens_nothing(worker: Worker) -> None:
    r = worker.push((150.1, 0.2, 0.3), late_s=3600.0)  # a timestamp an hour off: not a late answer
    assert "impossible jump" in r.wheels["FR"].reasons


def test_a_gap_in_the_samples_is_stillness_unknown_never_motion_until_a_window_is_judged(worker: Worker) -> None:
    # A stall (0.7 s without samples: longer than the 0.5 s stillness window) of a sensor that never moved.
    # The check after the gap cannot judge; the samples after it make the window judgeable again before the
    # next check (every 0.1 s) judges it: meanwhile the wheel is not still because stillness is unknown, not
    # because it moves (a load-only flake of test_master_procedure: 'moving' on still sensors).
    reasons = [worker.push(skip=70).wheels["FR"].reasons]
    reasons += [worker.push().wheels["FR"].reasons for _ in range(120)]
    assert not any("moving" in r for r in reasons), reasons
    assert "stillness unknown: samples missing" in reasons[0] and "settling" in set().union(*reasons)
    assert worker.fr().valid, worker.fr().reasons
    # and motion still reads as motion: a judged window that turns
    for k in range(1, 30):
        r = worker.push((0.1 + 0.5 * k, 0.2, 0.3))
    assert "moving" in r.wheels["FR"].reasons


def test_a_wait_for_the_sensors_counts_their_samples_not_only_the_wall_clock(monkeypatch: pytest.MonkeyPatch) -> None:
    # A process a loaded machine stalls gets its sample sets late: a wait's timeout is its samples' too.
    import toecan.master.readings as readings

    worker = Worker()  # FR calibrated, never zeroed: never valid, so every wait below times out

    def feed(n: int) -> threading.Thread:  # the sets trickle in, one per 10 ms or later
        def run() -> None:
            for _ in range(n):
                time.sleep(0.01)
                worker.push()
        t = threading.Thread(target=run, daemon=True)
        t.start()
        return t

    never: Callable[[LiveReading], bool] = lambda r: False  # noqa: E731
    t = feed(100)
    first = worker.engine.sets
    with pytest.raises(TimeoutError):
        worker.engine.wait_for(never, 0.05)  # the wall clock alone: over before 60 sets came
    assert worker.engine.sets - first < 60
    first = worker.engine.sets
    monkeypatch.setattr(readings, "SETS_WAIT_FACTOR", 1e4)  # however slowly this machine feeds them
    with pytest.raises(TimeoutError):
        worker.engine.wait_for(never, 0.05, sets=60)
    assert worker.engine.sets - first >= 60
    t.join()
    monkeypatch.undo()
    with pytest.raises(TimeoutError):  # no sets at all (a bus that stopped): SETS_WAIT_FACTOR timeouts, then over
        worker.engine.wait_for(never, 0.05, sets=60)


@pytest.mark.parametrize("state, reason", [
    (NmtState.STOPPED, "NMT stopped"), (NmtState.PRE_OPERATIONAL, "NMT pre-operational"),
    (0x42, "NMT state 0x42 unknown"),
])
def test_a_heartbeat_state_other_than_operational_makes_the_wheel_invalid(worker: Worker, state: int,
                                                                          reason: str) -> None:
    worker.engine._step(("notify", "FR", "nmt", {"state": int(state)}), 5000.0)
    assert reason in worker.fr().reasons and not worker.fr().valid
    worker.engine._step(("notify", "FR", "nmt", {"state": int(NmtState.OPERATIONAL)}), 5000.01)
    worker.push()
    assert worker.fr().valid


# ------------------------------------------------------------------ on the bus: API, 0x190/0x290/0x390, report
class Results(can.Listener):
    """The lift controller's view: the master's result TPDO sets, decoded with cantools."""

    def __init__(self) -> None:
        self.db = cantools.database.load_file(DBC)
        self.sets: list[dict[str, Any]] = []
        self._cur: dict[str, Any] = {}
        self.lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id not in (0x190, 0x290, 0x390):
            return
        values = self.db.decode_message(msg.arbitration_id, msg.data, decode_choices=False)
        with self.lock:
            if msg.arbitration_id == 0x190:
                self._cur = {}
            self._cur.update(values)
            if msg.arbitration_id == 0x390 and "ToeFR" in self._cur and "CamberFR" in self._cur:
                self.sets.append(dict(self._cur))

    def count(self) -> int:
        with self.lock:
            return len(self.sets)

    def since(self, k: int) -> list[dict[str, Any]]:
        with self.lock:
            return self.sets[k:]


class Faker(can.Listener):
    """A third party on the bus: answers each FR TPDO2 (0x282) with a TPDO1 (0x182) of the same counter."""

    def __init__(self, bus: can.BusABC, make: Callable[[int, int], tuple[int, int, int, int]]) -> None:
        self.bus = bus
        self.make = make  # (counter, TPDO2 status) → yaw, pitch, roll counts and the status to send

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id == 0x282 and len(msg.data) == 8:
            yaw, pitch, roll, status = self.make(msg.data[7], msg.data[6])
            data = struct.pack("<hhhBB", yaw, pitch, roll, status, msg.data[7])
            self.bus.send(can.Message(arbitration_id=0x182, data=data, is_extended_id=False))


class Bench:
    """Four simulated sensors holding their true calibration, the master zeroed and mounted, its device on."""

    def __init__(self, state_dir: Path) -> None:
        g = GRADES["navigation"]
        cfg = fast_config(arw_deg_per_rt_h=g.arw_deg_per_rt_h, bias_prior_deg_per_h=g.turn_on_bias_deg_per_h,
                          sdo_timeout_s=3.0, sdo_attempts=6, step_timeout_s=90.0,
                          heartbeat_ms=200, lost_after_periods=10.0,  # a loaded machine stalls the sensors
                          sync_hz=25.0)
        self.rig = Rig(state_dir, start=False, config=cfg)
        self.net = canopen.Network()
        self.net.connect(interface="virtual", channel=self.rig.channel)  # the lift controller's and the tester's
        self.sensors: dict[str, canopen.RemoteNode] = {}
        for i, w in enumerate(WHEELS):
            node = canopen.RemoteNode(i + 1, SIM_EDS)
            node.sdo.RESPONSE_TIMEOUT = 2.0
            self.net.add_node(node)
            self.sensors[w] = node
            frame = sensor_frame(self.rig.sensor(w).k_true)
            for sub, v in enumerate([*frame.k, *frame.i, 0.001], start=1):
                node.sdo[0x2200][sub].raw = float(v)
            node.sdo[0x2200][8].raw = 1
        self.plc = canopen.RemoteNode(0x10, MASTER_EDS)  # the lift controller reads the master's counters
        self.plc.sdo.RESPONSE_TIMEOUT = 2.0
        self.net.add_node(self.plc)
        self.results = Results()
        self.net.notifier.add_listener(self.results)
        self.real_fr: list[bytes] = []
        self.net.subscribe(0x182, lambda cob, data, ts: self.real_fr.append(bytes(data)))
        self.master = self.rig.master
        self.master.start()
        self.device = MasterDevice(self.master).start()
        self.master.zero()
        self.master.mount()
        self.fake_bus: can.BusABC | None = None
        self.fake_notifier: can.Notifier | None = None

    def readings(self) -> Any:
        return self.master.readings(maxsize=10000)

    def fr_valid(self, timeout_s: float = 30.0) -> LiveReading:
        return self.master._engine.wait_for(lambda r: r.wheels["FR"].valid, timeout_s)

    def fake_tpdo1(self, make: Callable[[int, int], tuple[int, int, int, int]], *, replace: bool = True) -> None:
        """FR's real TPDO1 off (COB-ID invalid, bit 31), a third party's in its place (or beside it)."""
        if replace:
            self.sensors["FR"].sdo[0x1800][1].raw = 0x80000182
        self.fake_bus = can.Bus(interface="virtual", channel=self.rig.channel)
        self.fake_notifier = can.Notifier(self.fake_bus, [Faker(self.fake_bus, make)])

    def real_tpdo1(self) -> None:
        if self.fake_notifier is not None:
            self.fake_notifier.stop()
            assert self.fake_bus is not None
            self.fake_bus.shutdown()
            self.fake_notifier = self.fake_bus = None
        self.sensors["FR"].sdo[0x1800][1].raw = 0x182

    def refused(self) -> dict[int, int]:
        """The master's bad-input counters 0x3006:09..13, read by SDO through the master's EDS."""
        return {sub: int(self.plc.sdo[0x3006][sub].raw) for sub in range(0x09, 0x14)}

    def wait_refused(self, before: dict[int, int], sub: int, timeout_s: float = 20.0) -> dict[int, int]:
        """Wait until 0x3006 ``sub`` and FR's 0x3006:0A have gone up from ``before``; the counters then."""
        return wait_until(lambda: (lambda now: now if now[sub] > before[sub] and now[FR_INVALID] > before[FR_INVALID]
                                   else None)(self.refused()), f"0x3006:{sub:02X} and 0x3006:0A going up", timeout_s)

    def last_real_counts(self) -> tuple[int, int, int]:
        yaw, pitch, roll = struct.unpack_from("<hhh", self.real_fr[-1])
        return yaw, pitch, roll

    def close(self) -> None:
        if self.fake_notifier is not None:
            self.real_tpdo1()
        self.device.stop()
        self.net.disconnect()
        self.rig.close()


class Watch:
    """Every live reading and result set published from now on; ``bad_seen``/``restored`` mark the bad period."""

    def __init__(self, bench: Bench) -> None:
        self.bench = bench
        self.seen: list[LiveReading] = []
        self.first_set = bench.results.count()
        self.bad_reading = self.bad_set = self.end_reading = self.end_set = -1

    def bad_seen(self, reason: str, timeout_s: float = 20.0) -> None:
        """Wait until a reading names ``reason``; from a little later on, everything must say invalid."""
        try:
            self.bench.master._engine.wait_for(lambda r: reason in r.wheels["FR"].reasons, timeout_s)
        except TimeoutError:
            fr = self.bench.master.reading().wheels["FR"]
            raise AssertionError(f"FR never said {reason!r}: {fr.reasons}, refused {dict(fr.rejected)}") from None
        self.bad_reading = len(self.seen)
        self.bad_set = self.bench.results.count() + 2  # a set latched before that reading may still be sent

    def restored(self) -> None:
        self.end_reading = len(self.seen)
        self.end_set = self.bench.results.count()


@contextlib.contextmanager
def watching(bench: Bench) -> Iterator[Watch]:
    w = Watch(bench)
    remove = bench.master.on_reading(w.seen.append)
    try:
        yield w
    finally:
        remove()


def assert_never_wrong(w: Watch, good: LiveReading, reason: str) -> None:
    """No reading and no result set says FR valid with another value than the good one of before; while the
    bad input lasted, everything said FR invalid (−32768 and its validity bit clear on the bus); the report
    of such a reading shows FR invalid."""
    toe, camber = good.result.toe_deg["FR"], good.result.camber_deg["FR"]
    assert 0 <= w.bad_reading <= w.end_reading, "the bad period was not marked"
    for k, r in enumerate(w.seen):
        fr = r.wheels["FR"]
        if fr.valid:
            assert k < w.bad_reading or k >= w.end_reading, f"FR valid during the bad input ({reason})"
            assert r.result.toe_deg["FR"] == pytest.approx(toe, abs=0.003), "a wrong FR toe published valid"
            assert r.result.camber_deg["FR"] == pytest.approx(camber, abs=0.003), "a wrong FR camber published valid"
        else:
            assert math.isnan(r.result.toe_deg["FR"]) and math.isnan(r.result.camber_deg["FR"])
            assert not r.result.valid["total_toe_deg"]["front"] and math.isnan(r.result.total_toe_deg["front"])
    bad = w.seen[w.bad_reading:w.end_reading]
    assert bad and all(reason in r.wheels["FR"].reasons for r in bad[:1])
    # the bus, decoded as the lift controller does
    sets = w.bench.results.since(w.first_set)
    during = sets[w.bad_set - w.first_set:w.end_set - w.first_set]
    assert len(during) >= 3, f"only {len(during)} result sets during the bad input"
    for k, s in enumerate(sets):
        if s["ValidFR"]:
            assert not (w.bad_set <= w.first_set + k < w.end_set), f"FR validity bit set during the bad input: {s}"
            assert s["ToeFR"] == pytest.approx(toe, abs=0.003) and s["CamberFR"] == pytest.approx(camber, abs=0.003)
        else:
            assert s["ToeFR"] == -32.768 and s["CamberFR"] == -32.768, s  # −32768: "not available"
            assert s["ValidTotalToeFront"] == 0 and s["TotalToeFront"] == -32.768, s
    # the report of a reading from the bad period: FR invalid, never a number
    report = AlignmentReport(bad[-1].result)
    measured = report.to_dict()["measured"]
    assert measured["toe_deg"]["FR"] is None and measured["camber_deg"]["FR"] is None
    assert measured["total_toe_deg"]["front"] is None
    text = report.to_text(colour=False)
    assert any("FR" in line and "invalid" in line for line in text.splitlines() if line.startswith("Toe (centreline)"))


@pytest.fixture(scope="module")
def bench() -> Iterator[Bench]:
    with tempfile.TemporaryDirectory() as d:
        b = Bench(Path(d))
        try:
            yield b
        finally:
            b.close()


def wait_sets(bench: Bench, k: int, n: int = 15, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while bench.results.count() < k + n:
        assert time.monotonic() < deadline, "result sets stopped"
        time.sleep(0.05)


def events_for(bench: Bench, reason: str) -> list[Any]:
    return [e for e in bench.rig.events if e.kind.value == "input-invalid" and e.wheel == "FR"
            and e.data.get("reason") == reason]


FR_INVALID = 0x0A  # 0x3006:0A: FR's refused samples
# 0x3006 sub-index counting each reason (the EDS's "Values out of range" ... "Impossible jumps")
REASON_SUB = {"value out of range": 0x0D, "value not available": 0x0E, "IMU fault": 0x0F, "saturated": 0x10,
              "bad status": 0x11, "conflicting frames": 0x12, "impossible jump": 0x13}

BAD_STREAMS: dict[str, tuple[str, Callable[[Bench], Callable[[int, int], tuple[int, int, int, int]]]]] = {
    # the stream: yaw −32768, pitch 0x7FFF, roll −32768 with the counter and status of its TPDO2
    "not available": ("value not available", lambda b: lambda ctr, st: (-32768, 0x7FFF, -32768, st)),
    "pitch beyond 90°": ("value out of range",
                         lambda b: (lambda y, p, r: lambda ctr, st: (y, 16385, r, st))(*b.last_real_counts())),
    "saturated": ("saturated", lambda b: (lambda y, p, r: lambda ctr, st: (y, p, r, st | 0x10))(*b.last_real_counts())),
    "status differs": ("bad status",
                       lambda b: (lambda y, p, r: lambda ctr, st: (y, p, r, st & ~0x02))(*b.last_real_counts())),
}


@pytest.mark.parametrize("name", list(BAD_STREAMS))
def test_a_bad_tpdo1_stream_is_never_published_valid(bench: Bench, name: str) -> None:
    reason, make = BAD_STREAMS[name]
    good = bench.fr_valid()
    events_before = len(events_for(bench, reason))
    refused_before = bench.refused()
    with watching(bench) as w:
        bench.fake_tpdo1(make(bench))
        try:
            w.bad_seen(reason)
            time.sleep(2.0)  # longer than the window and the stationarity rule: it must not settle
            wait_sets(bench, bench.results.count(), n=5)
        finally:
            w.restored()
            bench.real_tpdo1()
        back = bench.fr_valid()  # the real stream back: valid again, at the good value
    assert_never_wrong(w, good, reason)
    assert back.result.toe_deg["FR"] == pytest.approx(good.result.toe_deg["FR"], abs=0.003)
    assert len(events_for(bench, reason)) > events_before
    ev = events_for(bench, reason)[-1]
    assert ev.node_id == 2 and reason in ev.message
    assert bench.master.reading().wheels["FR"].rejected[reason] >= 1
    assert bench.master.stats().ingest.wheels["FR"].invalid >= 1
    # on the bus too: the lift controller reads the count per wheel and per reason (0x3006), nothing else moved
    after = bench.wait_refused(refused_before, REASON_SUB[reason])
    for sub in (0x09, 0x0B, 0x0C, *(s for s in REASON_SUB.values() if s != REASON_SUB[reason])):
        assert after[sub] == refused_before[sub], (hex(sub), refused_before, after)
    sub = REASON_SUB[reason]
    assert after[FR_INVALID] - refused_before[FR_INVALID] >= after[sub] - refused_before[sub]  # FR's are all of them


def test_an_imu_fault_is_never_published_valid(bench: Bench) -> None:
    fr = bench.sensors["FR"]
    good = bench.fr_valid()
    refused_before = bench.refused()
    with watching(bench) as w:
        fr.sdo[0x5F00][1].raw = 7  # simulation: IMU fault on (samples flagged, values frozen)
        try:
            w.bad_seen("IMU fault")
            time.sleep(1.0)
            wait_sets(bench, bench.results.count(), n=5)
        finally:
            w.restored()
            fr.sdo[0x5F00][1].raw = 8  # off
        bench.fr_valid()
    assert_never_wrong(w, good, "IMU fault")
    assert events_for(bench, "IMU fault")
    after = bench.wait_refused(refused_before, REASON_SUB["IMU fault"])
    assert after[0x0D] == refused_before[0x0D] and after[0x0E] == refused_before[0x0E]


def test_a_second_producer_on_a_cob_id_is_never_published_valid_and_is_counted(bench: Bench) -> None:
    """FR's real TPDO1 stays on; a third party sends another TPDO1 with the same counter, 0.5° off in yaw."""
    good = bench.fr_valid()
    refused_before = bench.refused()
    with watching(bench) as w:
        y, p, r = bench.last_real_counts()
        bench.fake_tpdo1(lambda ctr, st: (min(y + 91, 32767), p, r, st), replace=False)
        try:
            w.bad_seen("conflicting frames")
            time.sleep(1.0)
            wait_sets(bench, bench.results.count(), n=5)
        finally:
            w.restored()
            bench.real_tpdo1()
        bench.fr_valid()
    assert_never_wrong(w, good, "conflicting frames")
    after = bench.wait_refused(refused_before, REASON_SUB["conflicting frames"])
    assert bench.master.stats().ingest.wheels["FR"].conflicts == after[0x12]  # the ingest's frames, all on FR


def test_a_jump_that_stays_is_never_published_valid(bench: Bench) -> None:
    """Last: it loses FR's heading reference (the sensor's output moved under the master)."""
    good = bench.fr_valid()
    refused_before = bench.refused()
    with watching(bench) as w:
        y, p, r = bench.last_real_counts()
        y90 = (y + 16384 + 32768) % 65536 - 32768  # +90° in 40 ms (2250°/s), and there it stays
        bench.fake_tpdo1(lambda ctr, st: (max(y90, -32767), p, r, st))
        try:
            w.bad_seen("reference lost: zero again")
            time.sleep(2.0)  # it is still at the new value: it must not settle into a number
            wait_sets(bench, bench.results.count(), n=5)
            bench.real_tpdo1()  # the real stream back: still no reference
            time.sleep(1.0)
            wait_sets(bench, bench.results.count(), n=5)
        finally:
            w.restored()
            if bench.fake_notifier is not None:
                bench.real_tpdo1()
    assert_never_wrong(w, good, "reference lost: zero again")
    assert events_for(bench, "impossible jump") and events_for(bench, "jump held")
    after = bench.wait_refused(refused_before, REASON_SUB["impossible jump"])  # both kinds count as jumps
    assert after[0x13] - refused_before[0x13] >= 2
    assert not bench.master.reading().wheels["FR"].valid  # until FR is zeroed again


# ------------------------------------------------------------------ SDO answers are data too
class AnsweringLink:
    """A NodeLink whose SDO answers come from a table (the network path is not under test)."""

    def __new__(cls, answers: dict[tuple[int, int], bytes]) -> Any:
        from toecan.master.supervision import NodeLink

        class _Link(NodeLink):
            def _transfer(self, index: int, subindex: int, data: bytes | None) -> bytes:
                return answers[(index, subindex)]

        return _Link("FR", 2, canopen.Network(), MasterConfig())


def calibration_answers(k: tuple[float, float, float], sigma: float, flag: int) -> dict[tuple[int, int], bytes]:
    frame = sensor_frame((0.0, 0.0, 1.0))
    values = [*k, *frame.i, sigma]
    out = {(0x2200, s): struct.pack("<f", v) for s, v in enumerate(values, start=1)}
    out[(0x2200, 8)] = bytes([flag])
    return out


def test_an_sdo_answer_outside_the_eds_limits_is_refused_with_its_object_named() -> None:
    from toecan.master.errors import SdoError

    link = AnsweringLink({(0x2100, 3): bytes([9]), (0x2100, 4): struct.pack("<H", 5),
                          (0x2200, 7): struct.pack("<f", math.nan)})
    with pytest.raises(SdoError, match=r"0x2100 sub3 of node 2 answered 9: outside the EDS limits 0\.\.8"):
        link.read(0x2100, 3, "B")  # the pose count: at most 8 poses
    with pytest.raises(SdoError, match="outside the EDS limits 10..6000"):
        link.read(0x2100, 4, "H")
    with pytest.raises(SdoError, match="not a finite number"):
        link.read(0x2200, 7, "f")
    assert link.read(0x2100, 3, "B", check_limits=False) == 9  # where the caller sets it right


@pytest.mark.parametrize("k, sigma, flag, valid", [
    ((0.0, 0.0, 1.0), 0.001, 1, True),
    ((0.0, 0.0, 1.0), math.nan, 1, False),  # a NaN uncertainty was taken as 0 (better than it is)
    ((0.0, 0.0, 1.0), -0.5, 1, False),
    ((0.0, 0.0, 1.0), 0.001, 7, False),  # "valid" is 1, nothing else
    ((0.0, math.inf, 1.0), 0.001, 1, False),
])
def test_a_stored_calibration_that_breaks_the_eds_is_no_calibration(
        k: tuple[float, float, float], sigma: float, flag: int, valid: bool) -> None:
    link = AnsweringLink(calibration_answers(k, sigma, flag))
    assert link.read_calibration(check_alive=False).valid is valid


def test_a_sensor_never_sends_not_available_for_a_real_angle() -> None:
    """−32768 now means "not available" (the master refuses it): ±180° goes out as ±32767, one count off at most."""
    from toecan.node import _euler_counts

    lsb = 180.0 / 32768.0
    for x in (-180.0, -179.999, -179.9973, 179.9973, 179.999, 180.0, *np.linspace(-180.0, 180.0, 2001).tolist()):
        yaw, _, roll = _euler_counts((x, 0.0, x))
        assert -32767 <= yaw <= 32767 and yaw == roll
        assert abs(((yaw * lsb - x) + 180.0) % 360.0 - 180.0) <= lsb + 1e-9  # on the circle: at most one count
    assert _euler_counts((180.0, 0.0, -180.0)) == (32767, 0, -32767)
    assert _euler_counts((0.0, 90.0, 0.0))[1] == 16384  # pitch reaches its EDS limit, no further


def test_freshness_is_judged_on_the_engines_clock_not_the_machines_uptime(monkeypatch: pytest.MonkeyPatch) -> None:
    # The engine is driven on its own clock (1000 s + …); a machine booted a minute ago has a far smaller
    # time.monotonic(). A sample's arrival must be stamped on the engine's clock, or every wheel says "no samples".
    import toecan.master.readings as readings

    monkeypatch.setattr(readings.time, "monotonic", lambda: 60.0)
    w = Worker()
    w.push(n=100)
    w.track.set_reference()
    w.push(n=100)
    assert w.fr().valid, w.fr().reasons
