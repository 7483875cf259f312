"""Any content of a file a user hands in is data (issue 14): deeply nested JSON is a clear error, not a
RecursionError escaping the CLI (the vehicle specification and the --before report; state, world and
vehicle files are covered in test_nvm_hostile.py and test_sim.py)."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from toecan.cli.jobargs import before_from_args
from toecan.spec import SpecError, VehicleSpec

DEEP = "[" * 100_000  # json.loads recurses once per level: RecursionError, which is no ValueError


def test_a_deeply_nested_specification_is_a_spec_error(tmp_path: Path) -> None:
    path = tmp_path / "deep.json"
    path.write_text(DEEP, encoding="utf-8")
    with pytest.raises(SpecError, match=r"deep\.json: JSON nested too deeply"):
        VehicleSpec.load(path)


def test_a_deeply_nested_before_report_is_a_clear_value_error(tmp_path: Path) -> None:
    path = tmp_path / "before.json"
    path.write_text(DEEP, encoding="utf-8")
    with pytest.raises(ValueError, match=r"--before .*before\.json: not a toecan report JSON \(JSON nested too deep"):
        before_from_args(argparse.Namespace(before=str(path)))
