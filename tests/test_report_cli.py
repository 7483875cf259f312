"""The reports of `toecan master` and `toecan demo`: the job options, --before, meta.bus in both, tables, digits."""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import can
import pytest

from toecan.alignment import WHEELS, WheelReading, compute_alignment
from toecan.cli import main
from toecan.demo import BUS_COUNTERS
from toecan.report import AlignmentReport
from toecan.simnode import SimulatedSensors

VIN = "WVWZZZAUZFW123456"
JOB_ARGS = ["--make", "Volkswagen", "--model", "Golf VII", "--vin", VIN.lower(), "--plate", "B-TC 1234",
            "--technician", "A. Mechanic", "--shop", "Example Garage", "--date", "2026-12-16"]
JOB = {"make": "Volkswagen", "model": "Golf VII", "vin": VIN, "plate": "B-TC 1234", "technician": "A. Mechanic",
       "shop": "Example Garage", "date": "2026-12-16"}
# the loaded 2-core CI machine: a slower bus keeps the in-process sensors' heartbeats on time
GENTLE = ["--sync-hz", "25", "--heartbeat-ms", "500"]


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("command", ["demo", "master"])
@pytest.mark.parametrize(("argv", "message"), [
    (["--vin", "WVWZZZ"], "VIN must be 17 characters"),
    (["--date", "16.12.2026"], "ISO date YYYY-MM-DD"),
    (["--shop", "x" * 101], "at most 100"),
])
def test_bad_job_options_exit_2_before_any_work(command: str, argv: list[str], message: str) -> None:
    rc, out, err = run_cli([command, *(["-i", "virtual", "-c", "test-jobargs"] if command == "master" else []),
                            *argv])
    assert rc == 2 and message in err and "Traceback" not in err and out == ""


def test_master_before_must_be_a_report(tmp_path: Path) -> None:
    bad = tmp_path / "before.json"
    bad.write_text('{"hello": 1}', encoding="utf-8")
    rc, _, err = run_cli(["master", "-i", "virtual", "-c", "test-before", "--before", str(bad)])
    assert rc == 2 and "not a toecan report JSON" in err and str(bad) in err
    rc, _, err = run_cli(["master", "-i", "virtual", "-c", "test-before", "--before", str(tmp_path / "none.json")])
    assert rc == 2 and "cannot read it" in err


def _before_report(path: Path) -> dict[str, object]:
    toe = {"FL": 0.30, "FR": 0.05, "RL": 0.10, "RR": 0.10}
    readings = {w: WheelReading(-toe[w] if w in ("FL", "RL") else toe[w], -0.5, 0.001, 0.001) for w in WHEELS}
    before = AlignmentReport(compute_alignment(readings))
    path.write_text(before.to_json(), encoding="utf-8")
    return before.to_dict()["measured"]


@pytest.mark.slow
def test_master_report_has_the_job_the_before_the_verdict_and_tables(tmp_path: Path) -> None:
    ch = f"test-report-cli-{os.getpid()}"
    before = _before_report(tmp_path / "before.json")
    bus = can.Bus(interface="virtual", channel=ch)
    try:
        with SimulatedSensors(bus, grade="navigation", seed=5, state_dir=tmp_path / "state"):
            rc, out, err = run_cli(["master", "-i", "virtual", "-c", ch, "--operator", "sim", "--quick", "--json",
                                    *GENTLE, "--spec", "demo", "--before", str(tmp_path / "before.json"),
                                    "--html", str(tmp_path / "r.html"), *JOB_ARGS])
            assert rc == 0, err
            d = json.loads(out)
            assert d["job"] == JOB
            assert d["before"] == before
            assert d["verdict"]["before"]["status"] == "out" and d["verdict"]["after"]["status"] in ("in", "out")
            assert set(d["meta"]["bus"]) == set(BUS_COUNTERS)  # the demo's meta.bus has the same counters
            long_floats = re.findall(r"-?\d+\.\d{9,}", out)
            assert not long_floats, long_floats[:5]  # rounded to what the measurement carries
            page = (tmp_path / "r.html").read_text(encoding="utf-8")
            root = ET.fromstring(page)
            job = {tr.find("th").text: tr.find("td").text for tr in root.find(".//*[@id='job']").iter("tr")}
            assert job["VIN"] == VIN and job["Vehicle"] == "Volkswagen Golf VII"
            assert root.find(".//*[@id='verdict-before']").get("data-status") == "out"

            # the text report: no raw JSON in the metadata, the nodes as a grid (sensors hold their calibration now)
            rc, out, err = run_cli(["master", "-i", "virtual", "-c", ch, "--operator", "sim", "--quick", *GENTLE,
                                    *JOB_ARGS])
            assert rc == 0, err
            assert '{"' not in out and "nodes: {" not in out
            lines = out.splitlines()
            lines = lines[lines.index("toecan alignment report"):]  # after the procedure's event lines
            assert lines[1].startswith("After: ") and any(re.match(r"^VIN: +" + VIN + "$", ln) for ln in lines)
            grid = next(i for i, ln in enumerate(lines) if ln.strip() == "nodes:")
            assert "node_id" in lines[grid + 1].split()
            assert [ln.split()[0] for ln in lines[grid + 2:grid + 6]] == list(WHEELS)
    finally:
        bus.shutdown()


@pytest.mark.slow
def test_demo_report_has_meta_bus_the_job_rounded_floats_and_a_readable_calibration_sigma(demo_run: Any) -> None:
    # the session's one demo run (conftest.py; test_demo asserts its accuracy), given a job like JOB
    result, lines = demo_run.result, demo_run.lines
    d = json.loads(json.dumps(result.to_dict(), allow_nan=False))  # what `toecan demo --json` prints
    assert set(d["meta"]["bus"]) == set(BUS_COUNTERS) and d["meta"]["bus"]["lost_frames"] == 0
    assert d["meta"]["sync_mode"] == "observed"
    assert d["job"] == demo_run.job and d["verdict"]["after"]["status"] == "in"
    text = json.dumps(d)
    assert not re.search(r"\d\.\d{9,}", text), re.findall(r"-?\d+\.\d{9,}", text)[:5]
    stored = [ln for ln in lines if "z-axis stored: σ" in ln]
    assert len(stored) == 4, lines
    for ln in stored:  # navigation grade: σ ~1e-4°, never "σ 0.0000°"
        sigma = re.search(r"σ ([0-9.]+)°", ln).group(1)
        assert float(sigma) > 0 and re.search(r"[1-9]", sigma), ln
