"""Fixtures of the conformance suite: the two devices started on the test's bus, and the client's ``Dut``.

This is the only place toecan code runs: it starts the devices. The sensor
is a simulated wheel sensor (``sim_sensors``: in this process on the
virtual bus, a separate ``toecan sim`` process over vcan); the master
device is an ``AlignmentMaster`` with its ``MasterDevice`` (node 0x10) and
no wheel sensors, on its own python-can bus (over vcan that is SocketCAN,
crossing the kernel like any other node).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from cia301_dut import MASTER_EDS, SENSOR_EDS, Dut  # noqa: E402


@pytest.fixture
def sensor_dut(sim_sensors: Callable[..., object], can_bus_config: object) -> Iterator[Dut]:
    sims = sim_sensors("FL", seed=3)
    dut = Dut("sensor", sims.node_ids["FL"], SENSOR_EDS, can_bus_config.bus_kwargs(), state_dir=sims.state_dir)
    try:
        dut.wait_state(0x7F, "the sensor's first heartbeat")
        yield dut
    finally:
        dut.close()


@pytest.fixture
def master_dut(can_bus_config: object) -> Iterator[Dut]:
    from toecan.master import AlignmentMaster, MasterConfig
    from toecan.master.device import MasterDevice

    dut = Dut("master", 0x10, MASTER_EDS, can_bus_config.bus_kwargs())
    kwargs = {"receive_own_messages": True} if can_bus_config.interface == "virtual" else {}
    master = AlignmentMaster(can_bus_config.open(**kwargs), config=MasterConfig.quick(), own_bus=True)
    device = None
    try:
        master.start(wait=False)
        device = MasterDevice(master).start()
        dut.wait_state(0x05, "the master device's OPERATIONAL heartbeat")
        yield dut
    finally:
        if device is not None:
            device.stop()
        master.close()
        dut.close()
