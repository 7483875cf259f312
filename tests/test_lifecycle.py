"""One rule for every object with a life (README, Conventions): ``with x:`` runs it.

``__enter__`` is ``start()`` and returns the running object, ``__exit__`` is
``stop()`` / ``close()``. The sensor node, the master and the master's
device follow it alike (the node's ``__enter__`` used to return it stopped).
"""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import canopen
import pytest

from test_master_rig import Rig
from test_node import ScriptedSource
from toecan.alignment import WHEELS
from toecan.master import ConfigError, MasterDevice
from toecan.node import WheelSensorNode
from toecan.protocol import NmtState
from toecan.testing import wait_until
from toecan.testing.bus import BusConfig, FrameWatcher

_n = itertools.count(1)


def test_with_runs_the_sensor_node_and_stops_it() -> None:
    config = BusConfig("virtual", f"test-lifecycle-{os.getpid()}-{next(_n)}")
    watch = FrameWatcher(config)
    network = canopen.Network(config.open())
    network.connect()
    try:
        source = ScriptedSource(accel=(0.0, 0.0, 1.0))
        node = WheelSensorNode(1, source, sample_thread=False)
        network.add_node(node)
        with node as running:
            assert running is node and node.running
            assert node.nmt_state == NmtState.PRE_OPERATIONAL  # booted
            wait_until(lambda: any(bytes(m.data) == b"\x00" for m in watch.frames(0x701)), "the node's boot-up")
        assert not node.running and source.closed
        assert node.nmt_state == NmtState.BOOT_UP
    finally:
        network.disconnect()
        watch.close()


def test_with_a_sensor_node_without_a_network_says_so() -> None:
    node = WheelSensorNode(1, ScriptedSource(accel=(0.0, 0.0, 1.0)), sample_thread=False)
    with pytest.raises(RuntimeError, match="no network"), node:
        pass  # pragma: no cover
    assert not node.running


@pytest.mark.slow
def test_with_runs_the_master_and_its_device_and_stops_them(tmp_path: Path) -> None:
    rig = Rig(tmp_path, start=False)
    try:
        with rig.master as m:
            assert m is rig.master
            assert all(m.node(w).configured and m.node(w).alive for w in WHEELS)  # start() waited for them
            with MasterDevice(m) as device:
                assert device.nmt_state == NmtState.OPERATIONAL  # auto_start
                assert device.node_id in m.network
            assert device.nmt_state == NmtState.BOOT_UP and device.node_id not in m.network
        with pytest.raises(ConfigError, match="closed"):
            m.start()
    finally:
        rig.close()
