"""Heartbeat supervision in bus time (``toecan.master.supervision``): a lagging receive path loses no live wheel.

The unit tests drive a ``NodeSupervisor`` with fake links (no SDO) and a
``BusClock`` on a fake wall clock: frames are put on a "wire" with their
timestamps and handed to the supervisor at a later processing time, the
way a lagging Notifier thread hands them over; ``check()`` runs every 5 ms
of that clock. The last tests run the real master on a virtual bus with a
listener that stalls its Notifier thread.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import canopen
import pytest

from test_master_rig import Rig, fast_config
from toecan.alignment import WHEELS
from toecan.master import MasterConfig
from toecan.master.supervision import SILENCE_MARGIN_S, BusClock, NodeLink, NodeSupervisor, StoredCalibration
from toecan.protocol import NmtState

WALL0 = 1.7e9  # the fake wall clock's epoch (time.time()-like, as socketcan and virtual stamp frames)
HEARTBEAT_S = 0.1
SYNC_S = 0.04  # 25 Hz
LIMIT_S = 3 * HEARTBEAT_S
TICK_S = 0.005


class FakeTime:
    """Monotonic seconds from 0, and a wall clock WALL0 ahead of it (both moved by the test)."""

    def __init__(self) -> None:
        self.t = 0.0

    def mono(self) -> float:
        return self.t

    def wall(self) -> float:
        return WALL0 + self.t


class FakeLink(NodeLink):
    """A node link whose configuration needs no SDO (the supervision is under test, not the SDO client)."""

    def probe(self, timeout_s: float = 0.3) -> bool:
        return True

    def configure(self, heartbeat_ms: int, samples_per_capture: int, stationarity_limit_deg: float
                  ) -> StoredCalibration:
        return StoredCalibration((0.0, 0.0, 1.0), (1.0, 0.0, 0.0), 0.0, False)

    def nmt(self, command: Any) -> None:
        pass


@dataclass(frozen=True)
class Frame:
    t_wire: float  # when it was on the wire (s since the fake clock's 0); its timestamp is WALL0 + t_wire
    kind: str  # "sync" or "hb"
    wheel: str | None = None
    state: int = NmtState.OPERATIONAL


class Harness:
    """Four configured fake links under a supervisor on the fake clock; records its events."""

    def __init__(self, *, margin_s: float = SILENCE_MARGIN_S) -> None:
        self.time = FakeTime()
        self.clock = BusClock(margin_s, mono=self.time.mono, wall=self.time.wall)
        network = canopen.Network()  # no bus: frames come from the test
        config = MasterConfig(heartbeat_ms=int(HEARTBEAT_S * 1000), sync_hz=1 / SYNC_S)
        links = {w: FakeLink(w, i + 1, network, config) for i, w in enumerate(WHEELS)}
        self.events: list[tuple[str, str, dict[str, Any], float]] = []  # kind, wheel, data, fake time
        self._lock = threading.Lock()
        self.sup = NodeSupervisor(links, config, self._event, clock=self.clock)
        self.sup.start(adopt=True, supervise=False)  # the test runs check() on its own clock
        self.sup.wait_configured(WHEELS, timeout_s=10.0)

    def _event(self, kind: str, wheel: str, **data: Any) -> None:
        with self._lock:
            self.events.append((kind, wheel, data, self.time.t))

    def kinds(self, kind: str) -> list[tuple[str, dict[str, Any], float]]:
        with self._lock:
            return [(w, d, t) for k, w, d, t in self.events if k == kind]

    def deliver(self, frame: Frame) -> None:
        ts = WALL0 + frame.t_wire
        if frame.kind == "hb":
            assert frame.wheel is not None
            self.sup.on_heartbeat(frame.wheel, frame.state, ts)  # the ingest's call, before the clock's listener
        self.clock.on_message(can.Message(arbitration_id=0x80, data=b"", timestamp=ts))

    def run(self, frames: list[Frame], processed_at: Callable[[float], float], until: float) -> dict[str, float]:
        """Hand each frame over at ``processed_at(t_wire)`` (in order, never before it was sent), checking
        every TICK_S; returns the processing time of each wheel's last heartbeat."""
        queue = sorted(frames, key=lambda f: f.t_wire)
        times, p = [], 0.0
        for f in queue:
            p = max(p, f.t_wire, processed_at(f.t_wire))
            times.append(p)
        last_hb: dict[str, float] = {}
        i = 0
        while self.time.t <= until:
            while i < len(queue) and times[i] <= self.time.t:
                self.deliver(queue[i])
                if queue[i].kind == "hb":
                    last_hb[queue[i].wheel or ""] = times[i]
                i += 1
            self.sup.check()
            self.time.t += TICK_S
        return last_hb

    def close(self) -> None:
        self.sup.stop()


def wire(t_end: float, *, t_start: float = 0.0, stop: dict[str, float] | None = None,
         sync_until: float | None = None) -> list[Frame]:
    """SYNC every 40 ms and every wheel's heartbeat every 100 ms; a wheel in ``stop`` sends none from then."""
    stop = stop or {}
    frames = []
    n = 0
    while (t := t_start + n * SYNC_S) < (t_end if sync_until is None else sync_until):
        frames.append(Frame(t, "sync"))
        n += 1
    for k, w in enumerate(WHEELS):
        n = 0
        while (t := t_start + 0.013 * k + n * HEARTBEAT_S) < min(t_end, stop.get(w, t_end)):
            frames.append(Frame(t, "hb", w))
            n += 1
    return frames


@pytest.fixture
def harness() -> Any:
    h = Harness()
    yield h
    h.close()


def max_processing_gap(frames: list[Frame], processed_at: Callable[[float], float], wheel: str) -> float:
    """The longest wall-clock gap between two of the wheel's heartbeats as the receive path hands them over."""
    hb = sorted(f.t_wire for f in frames if f.kind == "hb" and f.wheel == wheel)
    p, done = 0.0, []
    for t in sorted(f.t_wire for f in frames):
        p = max(p, t, processed_at(t))
        if t in hb:
            done.append(p)
    return max(b - a for a, b in zip(done, done[1:]))


# ------------------------------------------------------------------------------------------------ units
def test_a_stalled_receive_thread_loses_no_live_wheel(harness: Harness) -> None:
    """Frames handed over up to 0.9 s late (one stall, then a catch-up), stamped correctly: nobody lost."""
    t0 = harness.time.t

    def stall(t_wire: float) -> float:  # everything sent in [1.0, 1.9) s waits until 1.9 s
        return t0 + 1.9 if t0 + 1.0 <= t_wire < t0 + 1.9 else t_wire

    frames = wire(3.0, t_start=t0)
    # the scenario fools a wall-clock supervisor: heartbeats handed over more than 3 periods apart
    assert max_processing_gap(frames, stall, "FL") > LIMIT_S + 0.5
    harness.run(frames, stall, until=t0 + 3.2)
    assert harness.kinds("lost") == []
    assert all(link.alive for link in harness.sup.links.values())


def _run_with_a_stall(harness: Harness, frames: list[Frame], stall: tuple[float, float], until: float) -> None:
    """The whole process is frozen during ``stall``: nothing is sent, handed over or checked then."""
    queue = sorted(frames, key=lambda f: f.t_wire)
    i = 0
    while harness.time.t <= until:
        if stall[0] <= harness.time.t < stall[1]:
            harness.time.t = stall[1]
        while i < len(queue) and queue[i].t_wire <= harness.time.t:
            harness.deliver(queue[i])
            i += 1
        harness.sup.check()
        harness.time.t += TICK_S


def _stalled_wire(t0: float, stall: tuple[float, float], *, fl_resumes: bool) -> list[Frame]:
    """SYNCs and heartbeats that stop while the process is frozen; after it the SYNC comes first and
    the heartbeats 30 ms later (the in-process sender's thread runs later); FL may never come back."""
    before = [f for f in wire(stall[0], t_start=t0)]
    after = [f for f in wire(t0 + 3.0, t_start=stall[1]) if f.kind == "sync"]
    for f in wire(t0 + 3.0, t_start=stall[1] + 0.03):
        if f.kind == "hb" and (fl_resumes or f.wheel != "FL"):
            after.append(f)
    return before + after


def test_a_stall_of_the_whole_process_loses_no_wheel_whose_sender_stalled_with_it(harness: Harness) -> None:
    """Simulated sensors in the master's process freeze with it for 0.5 s; after it the first SYNC is
    handed over before any heartbeat: no wheel is lost."""
    t0 = harness.time.t
    stall = (t0 + 1.0, t0 + 1.5)
    _run_with_a_stall(harness, _stalled_wire(t0, stall, fl_resumes=True), stall, until=t0 + 3.0)
    assert harness.kinds("lost") == []
    assert harness.sup.stalls == 1


def test_a_node_that_stops_during_a_stall_is_still_lost_soon_after_it(harness: Harness) -> None:
    t0 = harness.time.t
    stall = (t0 + 1.0, t0 + 1.5)
    _run_with_a_stall(harness, _stalled_wire(t0, stall, fl_resumes=False), stall, until=t0 + 3.0)
    lost = harness.kinds("lost")
    assert [w for w, _, _ in lost] == ["FL"]
    # judged again lost_after_s after the stall ended, at the latest one tick later
    assert stall[1] + LIMIT_S - 1e-9 <= lost[0][2] <= stall[1] + LIMIT_S + TICK_S + 1e-9


def test_a_receive_path_lagging_for_seconds_loses_no_live_wheel(harness: Harness) -> None:
    """A lag that grows to 0.9 s and stays there with ±0.3 s jitter (UML, a loaded lift-controller PC)."""
    t0 = harness.time.t

    def lag(t_wire: float) -> float:
        u = t_wire - t0
        jitter = 0.3 * ((int(u * 37) % 7) - 3) / 3  # deterministic, between -0.3 and +0.3 s
        return t_wire + min(u, 0.9) + (jitter if u > 1.0 else 0.0)

    frames = wire(5.0, t_start=t0)
    assert max_processing_gap(frames, lag, "RR") > LIMIT_S
    harness.run(frames, lag, until=t0 + 7.0)
    assert harness.kinds("lost") == []


def test_a_node_that_stops_is_lost_after_3_periods_of_bus_time(harness: Harness) -> None:
    """FL stops at 1.5 s; the receive path lags by 0.5 s throughout: FL is lost once a frame 0.3 s younger
    than its last heartbeat has been handed over, the others stay alive."""
    t0 = harness.time.t
    frames = wire(3.0, t_start=t0, stop={"FL": t0 + 1.5})
    last_fl = max(f.t_wire for f in frames if f.kind == "hb" and f.wheel == "FL")
    handed = harness.run(frames, lambda t: t + 0.5, until=t0 + 3.5)
    lost = harness.kinds("lost")
    assert [w for w, _, _ in lost] == ["FL"]
    _, data, t_lost = lost[0]
    # 3 periods of bus time, never less, at most one SYNC period more (the frame that passes the limit)
    assert LIMIT_S <= data["silent_s"] <= LIMIT_S + SYNC_S + 1e-9
    first_past = min(f.t_wire for f in frames if f.t_wire >= last_fl + LIMIT_S)
    assert t_lost == pytest.approx(first_past + 0.5, abs=TICK_S + 1e-9)  # when that frame was handed over
    assert handed["FL"] == pytest.approx(last_fl + 0.5)
    assert not harness.sup.links["FL"].alive and harness.sup.links["FL"].lost
    assert all(harness.sup.links[w].alive for w in ("FR", "RL", "RR"))


def test_a_silent_bus_loses_every_wheel_through_the_wall_clock_fallback(harness: Harness) -> None:
    """No frame at all after 1.0 s (cable cut, or the receive path died): every wheel is lost
    lost_after + margin after its last heartbeat, in order."""
    t0 = harness.time.t
    frames = wire(1.0, t_start=t0)
    handed = harness.run(frames, lambda t: t, until=t0 + 1.0 + LIMIT_S + SILENCE_MARGIN_S + 0.2)
    lost = {w: t for w, _, t in harness.kinds("lost")}
    assert sorted(lost) == sorted(WHEELS)
    for w in WHEELS:
        due = handed[w] + LIMIT_S + SILENCE_MARGIN_S
        assert due - 1e-9 <= lost[w] <= due + TICK_S + 1e-9, (w, lost[w], due)


def test_a_wheel_lost_on_a_silent_bus_comes_back_with_its_next_heartbeat(harness: Harness) -> None:
    t0 = harness.time.t
    harness.run(wire(1.0, t_start=t0), lambda t: t, until=t0 + 2.6)
    assert len(harness.kinds("lost")) == 4
    harness.run(wire(3.6, t_start=t0 + 2.7), lambda t: t, until=t0 + 3.6)
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and len(harness.kinds("resumed")) < 4:
        time.sleep(0.01)  # the manager thread handles the resumption
    assert sorted(w for w, _, _ in harness.kinds("resumed")) == sorted(WHEELS)
    assert all(link.alive for link in harness.sup.links.values())


@pytest.mark.parametrize("step_s", [-3600.0, -5.0, 3600.0, 5.0])
def test_a_step_of_the_frame_clock_neither_loses_wheels_nor_hides_a_dead_one(harness: Harness, step_s: float) -> None:
    """The interface's clock steps at 1.0 s (NTP, a hardware clock): bus time continues; FL, stopping at
    2.0 s, is still lost after 3 periods."""
    t0 = harness.time.t
    frames = wire(3.0, t_start=t0, stop={"FL": t0 + 2.0})
    stepped = [Frame(f.t_wire + (step_s if f.t_wire >= t0 + 1.0 else 0.0), f.kind, f.wheel) for f in frames]
    # delivered in wire order at their true time (the stamps lie, the order does not)
    order = sorted(range(len(frames)), key=lambda i: frames[i].t_wire)
    i = 0
    while harness.time.t <= t0 + 3.5:
        while i < len(order) and frames[order[i]].t_wire <= harness.time.t:
            harness.deliver(stepped[order[i]])
            i += 1
        harness.sup.check()
        harness.time.t += TICK_S
    lost = harness.kinds("lost")
    assert [w for w, _, _ in lost] == ["FL"]
    assert LIMIT_S <= lost[0][1]["silent_s"] <= LIMIT_S + SYNC_S + 1e-9
    assert harness.clock.steps >= 1


def test_bus_clock_takes_the_newest_timestamp_and_ignores_small_reorders() -> None:
    ft = FakeTime()
    clock = BusClock(1.0, mono=ft.mono, wall=ft.wall)
    ft.t = 0.5
    assert clock.observe(WALL0 + 0.49) == WALL0 + 0.49
    assert clock.observe(WALL0 + 0.48) == WALL0 + 0.49  # two senders interleaved: bus time stays
    ft.t = 1.4
    assert clock.now() == WALL0 + 0.49  # 0.91 s of silence: within the margin
    ft.t = 2.0
    assert clock.now() == pytest.approx(WALL0 + 0.49 + 0.51 - 1.0 + 0.5)  # 0.5 s beyond the margin
    assert clock.silent_s() == pytest.approx(1.5)
    assert clock.observe(0.0) == WALL0 + 2.0  # a frame without a timestamp: stamped with the wall clock
    assert clock.steps == 0


def test_bus_clock_refuses_a_non_positive_margin() -> None:
    with pytest.raises(ValueError, match="margin_s must be > 0"):
        BusClock(0.0)


def test_a_bogus_boot_up_is_recognised_although_its_next_heartbeat_is_handed_over_late(harness: Harness) -> None:
    """cansend 701#00 while FL runs: its OPERATIONAL heartbeat 0.1 s later on the wire, handed over 0.6 s
    of wall clock later (the old wall-clock wait gave up after 2.5 periods and re-configured FL)."""
    t0 = harness.time.t
    harness.run(wire(1.0, t_start=t0), lambda t: t, until=t0 + 1.0)
    harness.deliver(Frame(t0 + 1.0, "hb", "FL", NmtState.BOOT_UP))
    harness.time.t += 0.6
    time.sleep(0.5)  # the manager thread waits for FL's next heartbeat meanwhile
    harness.deliver(Frame(t0 + 1.1, "hb", "FL", NmtState.OPERATIONAL))
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and not harness.kinds("boot"):
        time.sleep(0.01)
    boots = harness.kinds("boot")
    assert [(w, d["bogus"]) for w, d, _ in boots] == [("FL", True)]
    assert harness.sup.links["FL"].bogus_boots == 1 and harness.sup.links["FL"].boots == 0


# ---------------------------------------------------------------------------------- the real master
class Staller:
    """A listener on the master's Notifier that holds the thread once for ``stall_s`` (a lagging receive path)."""

    def __init__(self, stall_s: float) -> None:
        self.stall_s = stall_s
        self.armed = threading.Event()
        self.done = threading.Event()

    def __call__(self, msg: can.Message) -> None:
        if self.armed.is_set() and not self.done.is_set():
            time.sleep(self.stall_s)
            self.done.set()


def test_the_master_loses_no_wheel_when_its_notifier_thread_stalls(tmp_path: Path) -> None:
    """0.8 s of a blocked Notifier thread at a 100 ms heartbeat (lost after 0.3 s): no wheel lost, and a
    sensor really killed afterwards is still lost."""
    rig = Rig(tmp_path, config=fast_config(sync_hz=25.0, heartbeat_ms=100, lost_after_periods=3.0))  # timed below
    try:
        m = rig.master
        staller = Staller(0.8)
        notifier = m.network.notifier
        assert notifier is not None
        notifier.add_listener(staller)
        n = len(rig.events)
        for _ in range(3):
            staller.done.clear()
            staller.armed.set()
            assert staller.done.wait(5.0)
            time.sleep(0.5)  # the backlog is handed over
        assert "node-lost" not in [e.kind.value for e in rig.events[n:]]
        assert all(m.node(w).alive and m.node(w).losses == 0 for w in WHEELS)
        staller.armed.clear()
        rig.kill_sensor("FL")
        lost = rig.wait_event("node-lost", "FL", after=n)
        assert 0.3 <= lost.data["silent_s"] <= 0.3 + 0.04 + 0.01  # bus time: a SYNC period after the limit
    finally:
        rig.close()


def test_the_master_loses_every_wheel_when_the_bus_goes_silent(tmp_path: Path) -> None:
    """Marked epochs on a plain virtual bus: the master does not see its own SYNC, so when every sensor is
    gone no frame arrives at all, and the wall-clock fallback loses the wheels."""
    rig = Rig(tmp_path, config=fast_config(sync_hz=25.0, heartbeat_ms=100, lost_after_periods=3.0), observed=False)
    try:
        assert rig.master.sync_mode == "marked"
        n = len(rig.events)
        for w in WHEELS:
            rig.kill_sensor(w)
        for w in WHEELS:
            lost = rig.wait_event("node-lost", w, after=n, timeout_s=10.0)
            # 3 periods plus the margin after the last heartbeat (the last frames of the others came meanwhile)
            assert 0.3 <= lost.data["silent_s"] <= 0.3 + SILENCE_MARGIN_S, lost
        assert not any(rig.master.node(w).alive for w in WHEELS)
    finally:
        rig.close()
