"""toecan demo: its JSON contract, its accuracy at the best IMU grade, its text, and its helpers."""

from __future__ import annotations

import contextlib
import io
import json
import math
from typing import Any

import pytest

from toecan.alignment import AXLES, WHEELS, truth_result
from toecan.cli import main
from toecan.cli.demo import text_summary
from toecan.demo import DEMO_GRADE, LIVE_HEADER, errors_deg, format_errors, format_live_row, run_demo
from toecan.protocol import EULER_DEG_PER_LSB
from toecan.sim import Vehicle


@pytest.mark.slow
def test_the_demo_measures_the_vehicle_within_0_02_deg_and_reports_json_and_text(demo_run: Any) -> None:
    result, lines, live = demo_run.result, demo_run.lines, demo_run.live  # the session's one demo (conftest.py)
    assert result.grade == DEMO_GRADE == "navigation" and result.seed == 0

    d = json.loads(json.dumps(result.to_dict(), allow_nan=False))  # strict JSON, as --json prints it
    veh = Vehicle.demo()
    for part in ("measured", "truth"):
        assert set(d[part]["toe_deg"]) == set(WHEELS) and set(d[part]["camber_deg"]) == set(WHEELS)
        assert set(d[part]["total_toe_deg"]) == {"front", "rear"}
        assert isinstance(d[part]["thrust_angle_deg"], float)
    # FL came in 0.20° out of its band and was adjusted live into it: the truth is the simulator's after that
    adj = d["demo"]["adjust"]
    assert adj["wheel"] == "FL" and adj["truth_toe_before_deg"] == pytest.approx(veh.toe_deg["FL"] + 0.20)
    assert adj["truth_toe_after_deg"] == pytest.approx(adj["truth_toe_before_deg"] + adj["asked_deg"], abs=1e-5)
    assert d["truth"]["toe_deg"] == pytest.approx({**veh.toe_deg, "FL": adj["truth_toe_after_deg"]})
    # about the steering axis: with the demo's 5.9° caster FL's camber rose ≈ sin(caster)·0.18° (inner wheel, left)
    assert adj["truth_camber_before_deg"] == pytest.approx(veh.camber_deg["FL"])
    assert adj["truth_camber_after_deg"] - adj["truth_camber_before_deg"] == pytest.approx(
        -math.sin(math.radians(veh.caster_deg["FL"])) * adj["asked_deg"], rel=0.1)
    assert d["truth"]["camber_deg"] == pytest.approx({**veh.camber_deg, "FL": adj["truth_camber_after_deg"]})
    assert d["verdict"]["before"]["status"] == "out" and d["verdict"]["after"]["status"] == "in"
    assert d["before"]["toe_thrust_deg"]["FL"] == pytest.approx(adj["toe_before_deg"], abs=1e-4)
    assert adj["in_band"] and abs(adj["toe_after_deg"] - 0.05) <= 0.02  # the band: 0.05 ± 0.10 (demo spec)
    live_toe = adj["live_toe_deg"]  # the live value moved from out of the band into it
    assert len(live_toe) >= 3 and live_toe[0] > 0.15 and live_toe[-1] <= 0.15
    assert d["truth"]["total_toe_deg"]["front"] == pytest.approx(adj["truth_toe_after_deg"] + veh.toe_deg["FR"])
    # the target: every toe and total toe within 0.02° of the truth, camber within 0.02°
    m, t = d["measured"], d["truth"]
    for w in WHEELS:
        assert m["toe_deg"][w] == pytest.approx(t["toe_deg"][w], abs=0.02)
        assert m["camber_deg"][w] == pytest.approx(t["camber_deg"][w], abs=0.02)
        # (three values each rounded to 1e-5° in the JSON: the adjusted wheel's truth is the simulator's REAL32)
        assert d["errors"]["toe_deg"][w] == pytest.approx(m["toe_deg"][w] - t["toe_deg"][w], abs=1.5e-5)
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
    for step in ("calibrate", "zero", "mount", "runout", "measure", "adjust"):
        assert f"step: {step}" in text and f"{step} done" in text
    assert "technician: Turn FL's tie rod until the live toe is in the green band (+0.05° ± 0.10°)" in text
    assert "live toe FL" in text and "in the green band" in text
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


def test_the_demo_adjusts_fl_into_the_specs_band_unless_told_not_to(monkeypatch: pytest.MonkeyPatch) -> None:
    import toecan.demo
    from toecan.demo import DEMO_ADJUST_WHEEL, adjust_band
    from toecan.spec import VehicleSpec

    assert DEMO_ADJUST_WHEEL == "FL" and adjust_band(VehicleSpec.load("demo"), "FL") == pytest.approx((0.05, 0.10))
    assert adjust_band(None, "FL") is None
    no_toe = VehicleSpec.from_dict({"format": "toecan-spec/1", "name": "x", "source": "test",
                                    "values": {"thrust_angle_deg": {"nominal_deg": 0.0, "tolerance_deg": 0.25}}})
    assert adjust_band(no_toe, "FL") is None  # nothing to adjust into: the demo runs the job as given
    seen: list[object] = []

    def fake_run_demo(**kw: object) -> None:
        seen.append(kw["adjust"])
        raise KeyboardInterrupt

    monkeypatch.setattr(toecan.demo, "run_demo", fake_run_demo)
    assert main(["demo", "--json"]) == 130 and main(["demo", "--json", "--no-adjust"]) == 130
    assert seen == ["FL", None]
    with pytest.raises(ValueError, match="adjust must be one of"):
        run_demo(adjust="XX")
