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
              ("--rate-hz", "25"), ("--sdo-timeout", "10"))  # one UML CPU for every process: SDO answers late


def _ip(*args: str) -> None:
    import subprocess

    done = subprocess.run(["ip", "link", *args], capture_output=True, text=True, timeout=30)
    if done.returncode != 0:
        pytest.fail(f"ip link {' '.join(args)} failed (this test needs root, as the vcan harness has in UML): "
                    f"{done.stderr.strip()}")


def test_the_master_reconnects_when_its_socketcan_interface_goes_down_and_comes_back(vcan_channel: str) -> None:
    """The real SocketCAN path: ENETDOWN on receive (wrapped by python-can) is a lost bus; no reconnect while the
    interface is down (binding would succeed there); back up, the new socket receives again. An interface of
    its own, so the shared one stays up for the other tests."""
    import time

    from toecan.master import AlignmentMaster, EventKind
    from toecan.master.config import MasterConfig
    from toecan.testing import wait_until

    ifname = "vcansvc0"
    _ip("add", "dev", ifname, "type", "vcan")
    try:
        _ip("set", "up", ifname)
        config = MasterConfig.quick(sync_hz=10, heartbeat_ms=250, reconnect_min_s=0.2, reconnect_max_s=1.0)
        master = AlignmentMaster.open("socketcan", ifname, config=config)
        events: list = []
        master.on_event(events.append)
        try:
            master.start(wait=False)  # no sensors: its own SYNC comes back through the kernel loopback
            frames = master.stats().ingest.frames
            wait_until(lambda: master.stats().ingest.frames > frames + 5, "SYNC echoes received", timeout_s=30)
            _ip("set", "down", ifname)
            wait_until(lambda: EventKind.BUS_LOST in [e.kind for e in events], "the bus-lost event", timeout_s=30)
            time.sleep(2.0)  # several reconnect attempts meanwhile, all refused: the interface is down
            assert not master.bus_ok and EventKind.BUS_RESTORED not in [e.kind for e in events]
            _ip("set", "up", ifname)
            wait_until(lambda: EventKind.BUS_RESTORED in [e.kind for e in events], "the bus back", timeout_s=30)
            assert master.bus_ok and master.reconnections == 1
            frames = master.stats().ingest.frames
            wait_until(lambda: master.stats().ingest.frames > frames + 5, "frames through the new socket",
                       timeout_s=30)
        finally:
            master.close()
    finally:
        _ip("del", "dev", ifname)
