"""examples/lift_controller.py across processes on SocketCAN (vcan): the same run as over udp_multicast.

toecan sim, toecan master --operator lift-controller and the example PLC script, each its own process on
the vcan channel; the bus settings of test_system_vcan (one UML CPU for every process).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from test_lift_controller_example import run_three
from toecan.testing.bus import BusConfig

pytestmark = pytest.mark.vcan


def test_the_example_plc_runs_a_whole_alignment_across_processes_on_vcan(can_bus_config: BusConfig,
                                                                       tmp_path: Path) -> None:
    assert can_bus_config.crosses_processes
    bus = ["-i", can_bus_config.interface, "-c", can_bus_config.channel]
    run_three(bus, can_bus_config.env(), tmp_path, ("--sync-hz", "10", "--heartbeat-ms", "250"),
              ("--rate-hz", "25"))
