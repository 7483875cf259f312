"""The README's conformance statement is the checklist the suite runs: same rows, same words, same devices."""

from __future__ import annotations

from cia301_checklist import CHECKLIST
from cia301_dut import ROOT


def test_the_readme_conformance_table_is_the_checklist() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme.split("## CiA 301 conformance", 1)[1].split("\n## ", 1)[0]
    rows = [line.split(" | ") for line in section.splitlines() if line.startswith("| ") and not line.startswith("| row")]
    table = {cells[0].lstrip("| "): cells[1:] for cells in rows}
    expected = {r.id: [r.service, "yes" if "sensor" in r.kinds else "n/a", "yes" if "master" in r.kinds else "n/a",
                       r.statement + " |"] for r in CHECKLIST}
    assert table == expected
