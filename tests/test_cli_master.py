"""toecan master: the whole procedure unattended against simulated sensors, its JSON, its failures."""

from __future__ import annotations

import contextlib
import io
import json
import os
from pathlib import Path

import can
import pytest

from toecan.alignment import WHEELS
from toecan.cli import main
from toecan.simnode import SimulatedSensors


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


@pytest.mark.slow
def test_operator_sim_runs_to_the_end_and_prints_the_report_json_then_live_json_lines(tmp_path: Path) -> None:
    ch = f"test-cli-master-{os.getpid()}"
    bus = can.Bus(interface="virtual", channel=ch)
    try:
        with SimulatedSensors(bus, grade="navigation", seed=2, state_dir=tmp_path) as sims:
            rc, out, err = run_cli(["master", "-i", "virtual", "-c", ch, "--operator", "sim", "--json", "--quick"])
            assert rc == 0, err
            d = json.loads(out)  # one JSON object
            truth = sims.vehicle
            for w in WHEELS:
                assert d["measured"]["toe_deg"][w] == pytest.approx(truth.toe_deg[w], abs=0.02)
                assert d["measured"]["camber_deg"][w] == pytest.approx(truth.camber_deg[w], abs=0.02)
                # the truth comes from the simulated sensors' own 0x5F01 (REAL32)
                assert d["truth"]["toe_deg"][w] == pytest.approx(truth.toe_deg[w], abs=1e-6)
            assert d["meta"]["calibrated"] == list(WHEELS) and d["meta"]["runout_compensated"] is True
            assert d["meta"]["bus"]["lost_frames"] == 0 and d["meta"]["bus"]["malformed_frames"] == 0
            assert "[step-done] measure" in err  # progress goes to stderr with --json

            # again: the calibrations are stored in the sensors now, so this run skips that step;
            # --live --json prints JSON lines: events, readings, the report last
            rc, out, err = run_cli(["master", "-i", "virtual", "-c", ch, "--operator", "sim", "--json", "--quick",
                                    "--live", "--duration", "1.5"])
            assert rc == 0, err
            records = [json.loads(line) for line in out.splitlines()]
            types = [r["type"] for r in records]
            assert types[-1] == "report" and "reading" in types and "event" in types
            assert records[-1]["meta"]["calibrated"] == []
            readings = [r for r in records if r["type"] == "reading"]
            # a stall of this loaded process (sensors and master share it) leaves a gap in the samples: a
            # reading is then honestly invalid for a moment; nothing else may make one invalid
            timing = {"no samples", "stillness unknown: samples missing", "settling"}
            wheels = [r["wheels"][w] for r in readings for w in WHEELS]
            assert all(lw["valid"] or set(lw["reasons"]) <= timing for lw in wheels), wheels
            assert any(all(r["wheels"][w]["valid"] for w in WHEELS) for r in readings)
            kinds = {r["kind"] for r in records if r["type"] == "event"}
            assert "calibration-stored" not in kinds and "step-done" in kinds
    finally:
        bus.shutdown()


def test_no_sensors_fails_with_a_clear_message() -> None:
    rc, out, err = run_cli(["master", "-i", "virtual", "-c", f"test-cli-empty-{os.getpid()}", "--operator", "sim",
                            "--boot-timeout", "0.5"])
    assert rc == 1
    assert "toecan master: error: the procedure failed: no answer from FL (node 1), FR (node 2)" in err
    assert "Traceback" not in err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--node-ids", "1,2"], "--node-ids needs 4 ids"),
        (["--node-ids", "1,2,x,4"], "comma separated integers"),
        (["--node-ids", "1,1,3,4"], "node ids must be distinct"),
        (["--node-ids", "1,2,3,16"], "node id 16 (0x10) is the alignment master's own"),
        (["--sync-hz", "5000"], "sync_hz must be 0"),
        (["--sync-hz", "nan"], "--sync-hz must be a finite number"),
        (["--duration", "-1", "--live"], "--duration must be a finite number > 0"),
        (["--duration", "5"], "--duration applies only with --live"),
        (["--boot-timeout", "inf"], "--boot-timeout must be a finite number"),
        (["--html", "/nonexistent-dir/report.html"], "--html /nonexistent-dir/report.html: the directory"),
        (["--spec", "no-such-spec"], "no-such-spec"),
        (["--intrinsic", "--calibrate", "never"], "--intrinsic voids the sensors' z-axis calibration"),
        (["--intrinsic", "--operator", "lift-controller"], "--intrinsic does not apply to --operator lift-controller"),
    ],
)
def test_bad_master_arguments_exit_2(argv: list[str], message: str) -> None:
    rc, _, err = run_cli(["master", "-i", "virtual", "-c", "test-cli-args", *argv])
    assert rc == 2 and message in err and "Traceback" not in err


def test_an_unknown_interface_is_a_usage_error_and_a_bus_that_fails_to_open_a_runtime_failure() -> None:
    rc, _, err = run_cli(["master", "-i", "no-such-interface", "-c", "x"])
    assert rc == 2 and "unknown python-can interface 'no-such-interface'" in err
    # the same rule as toecan sim (and dump): a bus that will not open is a runtime failure, status 1
    rc, _, err = run_cli(["master", "-i", "socketcan", "-c", "no-such-can9"])
    assert rc == 1 and "cannot open the CAN bus" in err and "Traceback" not in err


def test_help_states_the_exit_status_rule(capsys: pytest.CaptureFixture[str]) -> None:
    for cmd in ("demo", "sim", "master"):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        out = capsys.readouterr().out
        assert "exit status:" in out and "2    usage error" in out and "130  interrupted" in out, cmd



# -- the API under the command (toecan.masterrun) --------------------------------------------------------


def test_run_master_says_when_the_bus_cannot_open() -> None:
    from toecan.masterrun import BusOpenError, run_master

    with pytest.raises(BusOpenError, match=r"cannot open the CAN bus \(socketcan:no-such-can9\)"):
        run_master("socketcan", "no-such-can9", operator="sim")


def test_calibrate_never_on_sensors_without_a_calibration_stops_before_the_procedure(tmp_path: Path) -> None:
    from toecan.master import MasterConfig
    from toecan.masterrun import CalibrationMissing, run_master

    ch = f"test-cli-master-never-{os.getpid()}"
    bus = can.Bus(interface="virtual", channel=ch)
    try:
        with SimulatedSensors(bus, grade="navigation", seed=3, state_dir=tmp_path):
            steps: list[str] = []
            with pytest.raises(CalibrationMissing) as info:
                run_master("virtual", ch, config=MasterConfig.quick(), operator="sim", calibrate=False,
                           on_event=lambda ev: steps.append(ev.kind.value))
            assert info.value.wheels == WHEELS
            assert "step-started" not in steps  # nothing of the procedure ran
            rc, out, err = run_cli(["master", "-i", "virtual", "-c", ch, "--operator", "sim", "--quick",
                                    "--calibrate", "never"])
            assert rc == 1 and "[step-started]" not in out
            assert "toecan master: error: --calibrate never, but FL, FR, RL, RR hold no calibration" in err
    finally:
        bus.shutdown()
