"""toecan demo: its JSON contract, its accuracy at the best IMU grade, its text, and its helpers."""

from __future__ import annotations

import contextlib
import io
import json
import math

import pytest

from toecan.alignment import AXLES, WHEELS, truth_result
from toecan.cli import main
from toecan.cli.demo import text_summary
from toecan.demo import DEMO_GRADE, LIVE_HEADER, errors_deg, format_errors, format_live_row, run_demo
from toecan.protocol import EULER_DEG_PER_LSB
from toecan.sim import Vehicle


@pytest.mark.slow
def test_the_demo_measures_the_vehicle_within_0_02_deg_and_reports_json_and_text() -> None:
    lines: list[str] = []
    live: list[object] = []
    result = run_demo(progress=lines.append, live_s=1.0, live=lambda t, r: live.append(r))
    assert result.grade == DEMO_GRADE == "navigation" and result.seed == 0

    d = json.loads(json.dumps(result.to_dict(), allow_nan=False))  # strict JSON, as --json prints it
    veh = Vehicle.demo()
    for part in ("measured", "truth"):
        assert set(d[part]["toe_deg"]) == set(WHEELS) and set(d[part]["camber_deg"]) == set(WHEELS)
        assert set(d[part]["total_toe_deg"]) == {"front", "rear"}
        assert isinstance(d[part]["thrust_angle_deg"], float)
    assert d["truth"]["toe_deg"] == pytest.approx(dict(veh.toe_deg))
    assert d["truth"]["total_toe_deg"]["front"] == pytest.approx(veh.toe_deg["FL"] + veh.toe_deg["FR"])
    # the target: every toe and total toe within 0.02° of the truth, camber within 0.02°
    m, t = d["measured"], d["truth"]
    for w in WHEELS:
        assert m["toe_deg"][w] == pytest.approx(t["toe_deg"][w], abs=0.02)
        assert m["camber_deg"][w] == pytest.approx(t["camber_deg"][w], abs=0.02)
        assert d["errors"]["toe_deg"][w] == pytest.approx(m["toe_deg"][w] - t["toe_deg"][w])
    for a in AXLES:
        assert m["total_toe_deg"][a] == pytest.approx(t["total_toe_deg"][a], abs=0.02)
    assert m["thrust_angle_deg"] == pytest.approx(t["thrust_angle_deg"], abs=0.02)
    assert result.within(0.02) and d["demo"]["within_0_02_deg"] is True
    # full resolution (issue 10, item 4): the readings are the sensors' own window means (0x2220), so the
    # navigation grade's errors stay well inside one INTEGER16 count (0.0055°); from the PDOs' counts the
    # same run missed by up to 1.1 counts in toe (MasterConfig(full_resolution=False))
    lsb = EULER_DEG_PER_LSB
    for w in WHEELS:
        assert abs(d["errors"]["toe_deg"][w]) < 0.25 * lsb and abs(d["errors"]["camber_deg"][w]) < 0.25 * lsb, w
    assert live and all(lw.full_resolution for lw in live[0].wheels.values())  # type: ignore[attr-defined]
    assert d["demo"]["bus"]["lost_frames"] == 0 and d["demo"]["bus"]["sync_mode"] == "observed"
    assert set(d["demo"]["calibrations"]) == set(WHEELS)

    # progress: every step, the technician's actions, the live table
    text = "\n".join(lines)
    for step in ("calibrate", "zero", "mount", "runout", "measure"):
        assert f"step: {step}" in text and f"{step} done" in text
    assert "technician: Turn sensor(s) FL, FR, RL, RR on the platform by +90°" in text
    assert "holding still 5 s for the gyro drift estimate" in text  # the progress it knows is not hidden
    assert LIVE_HEADER in lines and live
    # the text ends with measured against truth and the verdict
    summary = text_summary(result, colour=False)
    assert "toecan alignment report" in summary and "measured − truth (degrees):" in summary
    assert "all within ±0.02°: yes" in summary


def test_errors_are_measured_minus_truth_and_none_where_invalid() -> None:
    truth = truth_result({"FL": 0.05, "FR": 0.07, "RL": 0.12, "RR": 0.08},
                         {"FL": -0.6, "FR": -0.45, "RL": -1.1, "RR": -0.95})
    measured = truth_result({"FL": 0.06, "FR": 0.07, "RL": 0.10, "RR": 0.08},
                            {"FL": -0.6, "FR": -0.40, "RL": -1.1, "RR": -0.95})
    e = errors_deg(measured, truth)
    assert e["toe_deg"]["FL"] == pytest.approx(0.01) and e["toe_deg"]["RL"] == pytest.approx(-0.02)
    assert e["camber_deg"]["FR"] == pytest.approx(0.05)
    assert e["total_toe_deg"]["front"] == pytest.approx(0.01) and e["total_toe_deg"]["rear"] == pytest.approx(-0.02)
    assert e["thrust_angle_deg"] == pytest.approx(-0.01)  # (−0.02 − 0)/2
    text = format_errors(e)
    assert "FL +0.0100" in text and "rear -0.0200" in text


def test_a_live_row_shows_dashes_for_invalid_values() -> None:
    from toecan.alignment import WheelReading, compute_alignment

    r = compute_alignment({"FL": WheelReading.missing(), "FR": WheelReading(0.07, -0.45),
                           "RL": WheelReading(-0.12, -1.1), "RR": WheelReading(0.08, -0.95)})
    row = format_live_row(12.34, r, "--FrRlRr")
    assert row.startswith("  12.3     —    +0.0700 +0.1200 +0.0800")
    assert math.isnan(r.total_toe_deg["front"]) and row.endswith("--FrRlRr")


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["demo", "--grade", "toy"], "unknown IMU grade 'toy'"),
        (["demo", "--seed", "-1"], "--seed must be >= 0"),
        (["demo", "--vehicle", "/nonexistent/car.json"], "vehicle file /nonexistent/car.json not found"),
        (["demo", "--spec", "no-such-spec"], "no-such-spec"),
        (["demo", "--live", "-2"], "--live must be a finite number >= 0"),
    ],
)
def test_bad_demo_arguments_exit_2_with_a_clear_message(argv: list[str], message: str) -> None:
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert main(argv) == 2
    assert message in err.getvalue() and "Traceback" not in err.getvalue()
