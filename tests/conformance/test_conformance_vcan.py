"""The same CiA 301 checklist over vcan (SocketCAN): the sensor as a separate ``toecan sim`` process, the
master device on its own SocketCAN socket, the client on others; frames cross the kernel."""

from __future__ import annotations

import pytest
from cia301_checklist import report, run_checklist
from cia301_dut import Dut

pytestmark = pytest.mark.vcan


def _run(dut: Dut) -> None:
    results = run_checklist(dut)
    failed = [r.id for r, why in results if why is not None]
    print(report(dut, results))
    assert results and not failed, report(dut, results)


def test_the_sensor_node_conforms_to_the_cia301_checklist_over_vcan(sensor_dut: Dut) -> None:
    _run(sensor_dut)


def test_the_master_device_conforms_to_the_cia301_checklist_over_vcan(master_dut: Dut) -> None:
    _run(master_dut)
