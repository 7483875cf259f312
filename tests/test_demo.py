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

    # the caster sweep (issue 15), in the same run: caster, SAI, included angle per front wheel in `measured`
    # with sigma and valid like the other quantities, against the truth within the grade's target
    for name in ("caster_deg", "sai_deg", "included_angle_deg"):
        for part in ("measured", "truth"):
            assert set(d[part][name]) == {"FL", "FR"} and set(d[part]["valid"][name]) == {"FL", "FR"}
        for w in ("FL", "FR"):
            assert m["valid"][name][w] is True and 0 < m["sigma"][name][w] < 0.2
            assert m[name][w] == pytest.approx(t[name][w], abs=0.05), (name, w)  # navigation: 0.05°
            assert d["errors"][name][w] == pytest.approx(m[name][w] - t[name][w], abs=1e-4)
    for w in ("FL", "FR"):  # against the thrust line, as toecan reports them
        assert (t["caster_deg"][w], t["sai_deg"][w]) == pytest.approx(veh.steering_truth(w), abs=1e-5)
    assert t["included_angle_deg"]["FL"] == pytest.approx(t["sai_deg"]["FL"] + veh.camber_deg["FL"], abs=1e-5)
    assert m["cross_caster_deg"] == pytest.approx(m["caster_deg"]["FL"] - m["caster_deg"]["FR"], abs=1e-4)
    assert m["valid"]["toe_out_on_turns_deg"] == {"left": False, "right": False}  # a 10° sweep does not reach 20°
    assert d["demo"]["caster_target_deg"] == 0.05 and d["demo"]["caster_within_target"] is True
    assert d["steering"]["method"] == "camber_change" and d["steering"]["sweep_deg"] == 10.0
    statuses = {c["quantity"]: c["status"] for c in d["checks"]["after"]}
    assert statuses["caster_deg.FL"] == "in" and statuses["cross_caster_deg"] == "in"  # demo spec: 5.9 ± 0.75
    assert d["verdict"]["after"]["status"] == "in"
    sweep = d["demo"]["caster_sweep"]
    assert sweep["wheels"]["FL"]["steer_deg"][1] == pytest.approx(10.0, abs=0.5)  # the left turn, FL inner
    assert sweep["wheels"]["FR"]["steer_deg"][2] == pytest.approx(-10.0, abs=0.5)
    assert "step: caster" in text and "caster done" in text
    assert "technician: Lock the brakes with the pedal depressor" in text
    assert "technician: Turn the steering until FL is at 10° to the left" in text
    assert "caster sweep: largest |error| of caster and SAI" in summary and "within ±0.05°: yes" in summary
    assert "Caster FL " in summary and "SAI FR " in summary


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
