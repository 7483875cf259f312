"""A stall of the master's own process is no impossible jump; a still sensor's jump still is (issue 14).

Under CPU load (load 20-40 on two cores) a web smoke run logged "impossible jump" on a rear wheel while
the vehicle was rolled, and a "jump held" then loses a zeroed wheel's reference. These tests feed the
ingest (``toecan.master.ingest.Ingest``) and the readings worker the exact frame sequences such a stall
makes, one wheel turning at a plausible 150°/s, on a clock the test owns (no threads, no timing):

- marked mode (udp_multicast): the master's receive path stalls while its SYNC thread marks on;
- observed mode (virtual, SocketCAN): a sensor held up between building its TPDOs and sending them,
  then answering the SYNCs queued meanwhile with its newest sample;
- observed mode: the whole process starved for 2.5 s right after a SYNC went out (the sensor's answer
  carries a sample 2.5 s newer than that SYNC), then python-can's SYNC task catching up in a burst.

Before the fix the first two re-stamped a held-up frame with the current SYNC's time (a stale value
with a fresh time: "impossible jump"), the third capped the late-answer allowance at 2 s; each then
took the next sample for a "jump held" and lost the reference. A still sensor's jump of 24.7° between
two samples on time is still refused at once, before and after a stall.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import can
import pytest

from test_master_ingest import sync
from toecan.calibration import sensor_frame
from toecan.master import MasterConfig
from toecan.master.ingest import Ingest, SampleSet
from toecan.master.readings import ReadingsEngine
from toecan.protocol import sensor_codecs

RATE = 100.0
NODE = 4  # RR
T0 = 1.7e9
TURN_DEG_PER_S = 150.0  # a wheel rolled, a sensor turned by hand: fast, but far below 1000°/s


class Line:
    """RR on a SYNC line: the ingest in ``mode``, every sample set handed to the readings worker at once.

    ``yaw(t)`` is the sensor's true heading at time t; ``answer(t)`` the TPDO pair it sends in answer to
    a SYNC with its sample of time t (stamped ``sent``); frames go to the ingest with ``deliver``.
    """

    def __init__(self, mode: str, yaw: Callable[[float], float]) -> None:
        self.mode = mode
        self.yaw = yaw
        self.config = MasterConfig.quick(sync_hz=RATE, window_s=0.5, settle_s=0.5, reading_interval_s=0.01)
        self.events: list[tuple[str, str, dict[str, Any]]] = []
        self.engine = ReadingsEngine(self.config, on_event=lambda k, w, **d: self.events.append((k, w, d)))
        self.engine._step(("notify", "RR", "configured", {"frame": sensor_frame((0.0, 0.0, 1.0))}), 0.0)
        self.track = self.engine.tracks["RR"]
        self.sets: list[SampleSet] = []
        self.ingest = Ingest({"RR": NODE}, on_sample_set=self.sets.append, mode=mode)
        self.ingest.set_active("RR", True)
        self.k = 0  # SYNCs sent
        self.counter = 0

    def t(self, k: int | None = None) -> float:
        return T0 + (self.k if k is None else k) / RATE

    def send_sync(self, t_s: float | None = None) -> float:
        """The master sends SYNC k (stamped ``t_s``); in observed mode its frame is what marks the epoch."""
        self.k += 1
        t = self.t() if t_s is None else t_s
        if self.mode == "marked":
            self.ingest.mark_sync(t)
        else:
            self.ingest.on_message_received(sync(t))
        return t

    def answer(self, t_sample: float, sent: float) -> list[can.Message]:
        self.counter = (self.counter + 1) & 0xFF
        c1, c2 = sensor_codecs(NODE)
        ok = [1, 1, 0, 0, 0, self.counter]  # stationary, calibration valid, no capture, fault or saturation
        return [can.Message(arbitration_id=c.frame_id, data=c.encode(values + ok), is_extended_id=False,
                            timestamp=sent)
                for c, values in ((c1, [self.yaw(t_sample), 0.5, 0.2]), (c2, [0.0, 0.0, 1.0]))]

    def deliver(self, frames: list[can.Message], now: float | None = None) -> None:
        for m in frames:
            self.ingest.on_message_received(m)
        self.drain(now)

    def drain(self, now: float | None = None) -> None:
        while self.sets:
            s = self.sets.pop(0)
            self.engine._step(s, 1000.0 + ((s.t_s if now is None else now) - T0))  # the engine's clock

    def on_time(self, n: int) -> None:
        """n SYNCs, each answered at once with the sample of its time."""
        for _ in range(n):
            t = self.send_sync()
            self.deliver(self.answer(t + 0.0005, t + 0.001))

    def jumps(self) -> list[dict[str, Any]]:
        return [d for k, w, d in self.events if k == "input-invalid" and "jump" in d["reason"]]

    def rr(self) -> Any:
        assert self.engine.latest is not None
        return self.engine.latest.wheels["RR"]


def turning(t_start: float, t_end: float) -> Callable[[float], float]:
    """Still at 10°, a steady turn at TURN_DEG_PER_S from t_start to t_end, then still again."""
    def yaw(t: float) -> float:
        deg = 10.0 + TURN_DEG_PER_S * (min(max(t, t_start), t_end) - t_start)
        return (deg + 180.0) % 360.0 - 180.0
    return yaw


def zeroed(mode: str, turn_from_k: int, turn_s: float) -> Line:
    """A Line whose wheel stood still for 2 s and was zeroed, turning from SYNC ``turn_from_k`` for ``turn_s``."""
    t_start = T0 + turn_from_k / RATE
    line = Line(mode, turning(t_start, t_start + turn_s))
    line.on_time(100)
    line.track.set_reference()
    line.on_time(100)
    assert line.rr().valid, line.rr().reasons
    return line


def settle_and_check(line: Line) -> None:
    """The wheel comes to rest: valid again, its reference kept, no jump said."""
    line.on_time(200)
    assert line.jumps() == [], line.jumps()
    assert line.track.rejected == {} and not line.track.reference_lost
    assert line.rr().valid, line.rr().reasons


def test_marked_mode_receive_path_stalled_while_the_sync_thread_marks_on() -> None:
    line = zeroed("marked", turn_from_k=220, turn_s=1.0)
    line.on_time(30)  # turning
    backlog: list[can.Message] = []
    for _ in range(30):  # 0.3 s: the SYNC thread marks each epoch, the sensor answers, the frames wait
        t = line.send_sync()
        backlog += line.answer(t + 0.0005, t + 0.001)
    line.deliver(backlog)  # the receive path takes them all at once
    settle_and_check(line)
    stats = line.ingest.stats().wheels["RR"]
    assert stats.late >= 27 and stats.reanchors == 0, stats  # late by their counters, not re-stamped


def test_a_sensor_held_up_before_sending_then_answering_the_queued_syncs() -> None:
    line = zeroed("observed", turn_from_k=220, turn_s=1.0)
    line.on_time(30)
    t = line.send_sync()
    held = line.answer(t + 0.0005, t + 0.001)  # built, then the sensor's thread was starved for 0.25 s
    queued = [line.send_sync() for _ in range(25)]
    sent = queued[-1] + 0.002
    for m in held:
        m.timestamp = sent
    line.deliver(held)
    for _ in queued:  # the SYNCs queued meanwhile, answered with the newest sample
        line.deliver(line.answer(sent, sent + 0.0001))
    settle_and_check(line)
    stats = line.ingest.stats().wheels["RR"]
    assert stats.reanchors == 0 and stats.late >= 24, stats


def test_the_whole_process_starved_after_a_sync_went_out_then_the_sync_task_catching_up() -> None:
    line = zeroed("observed", turn_from_k=220, turn_s=3.0)
    line.on_time(30)
    t = line.send_sync()
    woke = t + 2.5  # nothing ran for 2.5 s: the sensor answers with its sample of now
    line.deliver(line.answer(woke, woke + 0.0005), now=woke)
    for i in range(250):  # python-can's cyclic task sends the missed SYNCs back to back, each answered at once
        ts = line.send_sync(woke + 0.001 + i * 1e-5)
        line.deliver(line.answer(ts, ts + 2e-6), now=ts)
    assert line.jumps() == [], line.jumps()
    line.k = int(round((woke + 0.01 - T0) * RATE))  # the SYNC line goes on from now
    settle_and_check(line)


@pytest.mark.parametrize("stall", ["marked", "held", "starved"])
def test_a_still_sensor_that_jumps_is_refused_at_once_after_a_stall(stall: str) -> None:
    """Issue 14's rule holds beside the stalls: a still sensor's 24.7° jump on time invalidates it at once."""
    jump_at = [float("inf")]
    line = Line("marked" if stall == "marked" else "observed", lambda t: 10.0 + (24.7 if t >= jump_at[0] else 0.0))
    line.on_time(100)
    line.track.set_reference()
    line.on_time(100)
    if stall == "marked":
        backlog = []
        for _ in range(30):
            t = line.send_sync()
            backlog += line.answer(t + 0.0005, t + 0.001)
        line.deliver(backlog)
    elif stall == "held":
        t = line.send_sync()
        held = line.answer(t + 0.0005, t + 0.001)
        queued = [line.send_sync() for _ in range(25)]
        line.deliver(held)
        for q in queued:
            line.deliver(line.answer(q, q + 0.0001))
    else:
        t = line.send_sync()
        line.deliver(line.answer(t + 2.5, t + 2.5005), now=t + 2.5)
        line.k += 250
    line.on_time(200)
    assert line.rr().valid and line.jumps() == [], (line.rr().reasons, line.jumps())
    jump_at[0] = line.t() + 0.05
    while not line.jumps() and line.t() < jump_at[0] + 1.0:
        line.on_time(1)
    r = line.rr()
    assert not r.valid and "impossible jump" in r.reasons, r.reasons
    assert line.jumps()[0]["reason"] == "impossible jump" and "24.70° in 0.010 s" in line.jumps()[0]["detail"]


class _EngineOnThisThread:
    """The readings engine as the procedure sees it, its ``call`` run at once (the test steps the worker)."""

    def __init__(self, engine: ReadingsEngine) -> None:
        self.tracks = engine.tracks

    def call(self, fn: Callable[[], Any], timeout_s: float = 10.0) -> Any:
        return fn()


def test_samples_of_the_new_g0_reaching_the_readings_before_the_restart_are_no_jump() -> None:
    # ZERO in the fixture: the sensor's output steps from its heading in the old G0 (24.7° here) to ~0.
    # The procedure restarts the wheel after the SDO answer; if its thread stalls there, samples of the
    # new G0 reach the readings first: that step is no jump of a still sensor.
    from toecan.master.procedure import Procedure
    from toecan.master.context import ProcedureContext

    g0 = [24.7]
    line = Line("observed", lambda t: g0[0])
    line.on_time(100)

    class Link:
        def write(self, index: int, sub: int, fmt: str, value: int) -> None:
            g0[0] = 0.0  # the sensor zeroed and answered ...
            line.on_time(5)  # ... and the procedure's thread resumed five SYNCs later

    ctx = ProcedureContext(config=line.config, engine=_EngineOnThisThread(line.engine),  # type: ignore[arg-type]
                           links={"RR": Link()}, operator=lambda: None,  # type: ignore[dict-item]
                           epoch=lambda: line.ingest.epoch, emit=lambda *a, **k: None)
    Procedure(ctx)._zero_sensor("RR")
    line.on_time(150)
    assert line.jumps() == [] and line.track.rejected == {}, line.jumps()
    line.track.set_reference()
    line.on_time(10)
    assert line.rr().valid, line.rr().reasons
