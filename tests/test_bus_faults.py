"""Frames any bus participant can send never flood the log: counted, logged rate-limited, never at ERROR.

canopen 2.4.1 logged an ERROR for every SDO block request and every 0-byte
heartbeat (issue 14). The client side here is raw python-can frames.
"""

from __future__ import annotations

import logging
import time

import can
import pytest

from toecan import testing
from toecan.testing.bus import BusConfig, FrameWatcher
from toecan import emcy
from toecan.heartbeat import CONSUMER_FAULTS
from toecan.master import AlignmentMaster, MasterConfig
from toecan.master.device import MasterDevice
from toecan.simnode import SimulatedSensors

N = 30
HOSTILE = (
    bytes([0xA4, 0x08, 0x10, 0x00, 0x7F, 0, 0, 0]),  # block upload initiate, then never started
    bytes([0x60]) + bytes(7),  # upload segment, no segmented upload open
    bytes([0x00]) + bytes(7),  # download segment, nothing open
    bytes([0xE0]) + bytes(7),  # ccs 7
    bytes([0x40, 0x17]),  # 2 bytes
    bytes([0xC4, 0x17, 0x10, 0x00, 0x02, 0, 0, 0]),  # block download initiate (every frame after is a segment) ...
    bytes([0x80, 0x17, 0x10, 0x00, 0x00, 0x00, 0x04, 0x05]),  # ... until the client aborts it
)


def _flood(bus: can.BusABC, cob: int, watch: FrameWatcher, answer_cob: int) -> None:
    before = len(watch.frames(answer_cob))
    for _ in range(N):
        for frame in HOSTILE:
            bus.send(can.Message(arbitration_id=cob, data=frame, is_extended_id=False))
    testing.wait_until(lambda: len(watch.frames(answer_cob)) >= before + N * (len(HOSTILE) - 1),  # no answer to the abort
                       "the answers to every request", timeout_s=30.0)


def _own_records(caplog: pytest.LogCaptureFixture) -> list[logging.LogRecord]:
    return [r for r in caplog.records if r.name.startswith(("toecan.sdoserver", "toecan.heartbeat", "toecan.emcy",
                                                             "canopen.network", "canopen.sdo.server"))]


def test_hostile_sdo_and_heartbeat_frames_to_the_master_device_are_counted_not_logged_as_errors(
        caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO)
    config = BusConfig("virtual", f"toecan-faults-{time.monotonic_ns()}")
    master = AlignmentMaster(config.open(receive_own_messages=True), config=MasterConfig.quick(), own_bus=True)
    watch = FrameWatcher(config)
    raw = config.open()
    try:
        master.start(wait=False)
        device = MasterDevice(master).start()
        before_hb = CONSUMER_FAULTS.count("0x701 length")
        before_emcy = emcy.CONSUMER_FAULTS.count("0x081 length")
        for _ in range(N):
            raw.send(can.Message(arbitration_id=0x701, data=b"", is_extended_id=False))
            raw.send(can.Message(arbitration_id=0x081, data=b"\x00\x50\x01", is_extended_id=False))  # 3-byte EMCY
        _flood(raw, 0x610, watch, 0x590)
        testing.wait_until(lambda: CONSUMER_FAULTS.count("0x701 length") == before_hb + N, "the heartbeats counted")
        testing.wait_until(lambda: emcy.CONSUMER_FAULTS.count("0x081 length") == before_emcy + N, "the EMCYs counted")
        faults = device.node.sdo.faults.counts
        assert faults["abort 0x05040001"] == 4 * N, faults  # the segments, ccs 7, the short request
        device.stop()
    finally:
        master.close()
        raw.shutdown()
        watch.close()
    records = _own_records(caplog)
    # no ERROR from any logger (the master's own SDO client gives up on the absent sensors: that one is fair)
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR and r.name != "canopen.sdo.client"]
    assert not errors, [f"{r.name}: {r.getMessage()}" for r in errors][:5]
    assert len(records) <= 10, [r.getMessage() for r in records][:20]  # rate-limited: a line per kind, not per frame


def test_hostile_sdo_frames_to_a_sensor_are_counted_not_logged_as_errors(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO)
    config = BusConfig("virtual", f"toecan-faults-{time.monotonic_ns()}")
    watch = FrameWatcher(config)
    raw = config.open()
    sims = SimulatedSensors(interface=config.interface, channel=config.channel, wheels=["FL"], node_ids={"FL": 1},
                            seed=1).start()
    try:
        watch.wait_for(0x701)
        _flood(raw, 0x601, watch, 0x581)
        server = sims.nodes["FL"].sdo
        testing.wait_until(lambda: server.faults.count("client abort") == N, "the last client abort handled")
        faults = server.faults.counts
        assert faults["abort 0x05040001"] == 4 * N and faults["client abort"] == N, faults
    finally:
        sims.stop()
        raw.shutdown()
        watch.close()
    records = _own_records(caplog)
    assert not [r for r in records if r.levelno >= logging.ERROR], [r.getMessage() for r in records][:5]
    assert len(records) <= 10, [r.getMessage() for r in records][:20]
