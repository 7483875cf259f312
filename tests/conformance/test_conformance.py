"""CiA 301 conformance of both devices on python-can's virtual bus: every row of ``cia301_checklist``."""

from __future__ import annotations

from cia301_checklist import report, run_checklist
from cia301_dut import Dut


def _run(dut: Dut) -> None:
    results = run_checklist(dut)
    failed = [r.id for r, why in results if why is not None]
    print(report(dut, results))
    assert results and not failed, report(dut, results)


def test_the_sensor_node_conforms_to_the_cia301_checklist(sensor_dut: Dut) -> None:
    _run(sensor_dut)


def test_the_master_device_conforms_to_the_cia301_checklist(master_dut: Dut) -> None:
    _run(master_dut)
