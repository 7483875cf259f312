"""The bus closed under a running master (issue 14): one "bus lost" event, the wheels lost, bounded logging.

Before: python-can's receive loop called ``Ingest.on_error`` at once again
after every failed receive, and each call logged an ERROR: ~60 000 "Cannot
operate on a closed bus" lines in 3 s at 0.65 CPU.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path

import can
import pytest

from test_master_rig import fast_config
from toecan import testing
from toecan.alignment import WHEELS
from toecan.master import AlignmentMaster
from toecan.master.events import EventKind
from toecan.master.ingest import Ingest
from toecan.simnode import SimulatedSensors


def test_a_closed_bus_is_reported_once_and_the_receive_loop_stops_spinning(caplog: pytest.LogCaptureFixture) -> None:
    bus = can.Bus(interface="virtual", channel=f"test-bus-lost-{os.getpid()}")
    ingest = Ingest({"FL": 1}, on_sample_set=lambda s: None)
    lost: list[Exception] = []
    ingest.on_bus_lost = lost.append
    notifier = can.Notifier(bus, [ingest], timeout=0.05)
    try:
        with caplog.at_level(logging.DEBUG, logger="toecan.master.ingest"):
            bus.shutdown()  # closed under the running receive loop
            testing.wait_until(lambda: ingest.bus_lost is not None, "bus lost", timeout_s=10.0)
            time.sleep(1.0)  # the loop keeps calling on_error meanwhile
        assert len(lost) == 1 and lost[0] is ingest.bus_lost
        assert "closed" in str(ingest.bus_lost)
        errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
        assert len(errors) == 1 and "the bus is gone" in errors[0].getMessage()
        # backed off: a handful of calls in that second, not tens of thousands
        assert ingest.errors < 50, ingest.errors
    finally:
        notifier.stop(1.0)


def test_other_receive_errors_are_counted_and_logged_at_most_once_a_second(caplog: pytest.LogCaptureFixture) -> None:
    ingest = Ingest({"FL": 1}, on_sample_set=lambda s: None)
    with caplog.at_level(logging.WARNING, logger="toecan.master.ingest"):
        for _ in range(10):
            ingest.on_error(can.CanOperationError("receive buffer overflow"))
            ingest.frames += 1  # frames between the errors: the bus works
        for _ in range(30):  # a datagram on a udp_multicast group that is no frame: the bus works too
            ingest.on_error(can.CanOperationError("could not unpack received message"))
    assert ingest.errors == 40 and ingest.junk_datagrams == 30 and ingest.bus_lost is None
    # the bus's conditions, not the master's faults: warnings, the first of each kind within the second
    assert len(caplog.records) == 1 and "receive buffer overflow" in caplog.records[0].getMessage()
    assert caplog.records[0].levelno == logging.WARNING


def test_the_master_says_bus_lost_once_and_loses_every_wheel(tmp_path: Path) -> None:
    ch = f"test-master-bus-lost-{os.getpid()}"
    master_bus = can.Bus(interface="virtual", channel=ch)
    sensor_bus = can.Bus(interface="virtual", channel=ch)
    try:
        with SimulatedSensors(sensor_bus, grade="navigation", state_dir=tmp_path):
            master = AlignmentMaster(bus=master_bus, config=fast_config())
            events: list = []
            master.on_event(events.append)
            try:
                master.start(wait=True)
                master._engine.wait_for(lambda r: all(lw.samples > 5 for lw in r.wheels.values()), 10.0)
                master_bus.shutdown()
                testing.wait_until(lambda: all(not master.node(w).alive for w in WHEELS), "every wheel lost",
                                   timeout_s=15.0)
                time.sleep(0.5)
                bus_lost = [e for e in events if e.kind is EventKind.BUS_LOST]
                assert len(bus_lost) == 1 and "closed" in bus_lost[0].data["error"]
            finally:
                master.close()
    finally:
        sensor_bus.shutdown()
