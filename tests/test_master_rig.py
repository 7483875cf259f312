"""Shared rig of the master tests (no tests here): simulated sensors and an AlignmentMaster on one virtual channel.

Each wheel's simulated sensor runs on a bus object of its own, so a test can
kill one (its heartbeat stops) and start it again with the same state
directory (a reboot: new G0, non-volatile memory and world restored).
"""

from __future__ import annotations

import itertools
import os
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import can

from toecan.alignment import WHEELS
from toecan.master import AlignmentMaster, CalibrationPlan, MasterConfig, MasterEvent, SimOperator
from toecan.sim import GRADES, Vehicle
from toecan.simnode import SimulatedSensors

_n = itertools.count(1)


def fast_config(**changes: Any) -> MasterConfig:
    """Shorter than MasterConfig.quick(): 20-sample captures, 0.5 s windows, 2.5 s fixture dwell."""
    base: dict[str, Any] = dict(
        calibration=CalibrationPlan(samples_per_capture=20),
        window_s=0.5,
        settle_s=0.5,
        min_drift_period_s=1.0,
        fixture_dwell_s=2.5,
        step_timeout_s=20.0,
        boot_timeout_s=10.0,
        # A loaded 2-core CI machine stalls whole processes for up to ~1 s: 10 heartbeat periods before a wheel
        # counts as lost, so that only a real loss (a stopped or killed sensor) is one. Tests of the 3-period
        # product default build their own MasterConfig.
        lost_after_periods=10.0,
        # Their SDO answers come late on such a machine, not never (the sensors share the stalled process):
        # 5 s per attempt, as test_master_retry found (1 s failed at load 10; 'no valid SDO answer' in
        # test_master_procedure beside four busy loops)
        sdo_timeout_s=5.0,
    )
    base.update(changes)
    return MasterConfig(**base)


class Rig:
    """Four simulated sensors (one bus object each) and a master with a fast SimOperator."""

    def __init__(
        self,
        state_dir: Path,
        *,
        grade: str = "navigation",
        seed: int = 0,
        config: MasterConfig | None = None,
        vehicle: Vehicle | None = None,
        observed: bool = True,
        start: bool = True,
    ) -> None:
        self.channel = f"test-master-{os.getpid()}-{next(_n)}"
        self.state_dir = state_dir
        self.grade = grade
        self.seed = seed
        self.vehicle = vehicle or Vehicle.demo()
        self.sims: dict[str, SimulatedSensors] = {}
        self._buses: dict[str, can.BusABC] = {}
        for w in WHEELS:
            self.start_sensor(w)
        self.events: list[MasterEvent] = []
        self._events_lock = threading.Lock()
        if config is None:  # the sensors' datasheet figures, as an integrator configures them
            g = GRADES[grade]
            config = fast_config(arw_deg_per_rt_h=g.arw_deg_per_rt_h, bias_prior_deg_per_h=g.turn_on_bias_deg_per_h)
        if observed:
            self.master = AlignmentMaster.open("virtual", self.channel, config=config)
        else:  # a plain virtual bus does not return the master's own SYNC: epochs are marked at send time
            self.master_bus = can.Bus(interface="virtual", channel=self.channel)
            self.master = AlignmentMaster(self.master_bus, config=config)
        self.master.on_event(self._record)
        self.master.operator = SimOperator(self.master, turn_s=0.5, transfer_s=0.5, mount_s=0.5, roll_s=0.5)
        if start:
            self.master.start()

    def _record(self, ev: MasterEvent) -> None:
        with self._events_lock:
            self.events.append(ev)

    def kinds(self, wheel: str | None = None) -> list[str]:
        with self._events_lock:
            return [e.kind.value for e in self.events if wheel is None or e.wheel == wheel]

    def wait_event(self, kind: str, wheel: str | None = None, timeout_s: float = 10.0,
                   after: int = 0) -> MasterEvent:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._events_lock:
                for e in self.events[after:]:
                    if e.kind.value == kind and (wheel is None or e.wheel == wheel):
                        return e
            time.sleep(0.01)
        raise AssertionError(f"no {kind} event for {wheel} within {timeout_s} s; events: {self.kinds()}")

    def start_sensor(self, wheel: str) -> None:
        bus = can.Bus(interface="virtual", channel=self.channel)
        sims = SimulatedSensors(bus, vehicle=self.vehicle, wheels=[wheel], grade=self.grade, seed=self.seed,
                                state_dir=self.state_dir)
        sims.start()
        self.sims[wheel] = sims
        self._buses[wheel] = bus

    def kill_sensor(self, wheel: str) -> None:
        """The sensor goes silent (power lost): heartbeat and PDOs stop."""
        self.sims.pop(wheel).stop()
        self._buses.pop(wheel).shutdown()

    def sensor(self, wheel: str) -> Any:
        return self.sims[wheel].sensor(wheel)

    def inject(self, frames: Iterable[tuple[int, bytes]]) -> None:
        """Frames from a third party on the bus (like cansend)."""
        with can.Bus(interface="virtual", channel=self.channel) as bus:
            for cob, data in frames:
                bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False))

    def wait_reading(self, predicate: Callable[[Any], bool], timeout_s: float = 10.0) -> Any:
        return self.master._engine.wait_for(predicate, timeout_s)

    def close(self) -> None:
        self.master.close()
        if hasattr(self, "master_bus"):
            self.master_bus.shutdown()
        for w in list(self.sims):
            self.kill_sensor(w)
