"""The steering sweep's results (toecan.steeringresult) and their check against a spec (issue 15)."""

from __future__ import annotations

import json
import math

import pytest

from toecan.alignment import Quantity
from toecan.spec import SpecError, VehicleSpec
from toecan.steeringresult import SteeringResult, steering_paths


def q(value: float, sigma: float = 0.03, valid: bool = True) -> Quantity:
    return Quantity(value, sigma, valid)


def example(**kw: object) -> SteeringResult:
    return SteeringResult.from_wheels(
        {"FL": q(5.5, 0.03), "FR": q(6.9, 0.04)}, {"FL": q(13.1, 0.05), "FR": q(12.9, 0.05)},
        {"FL": q(-0.5, 0.01), "FR": q(-0.4, 0.02)},
        toe_out_on_turns={"left": q(18.4), "right": q(18.7)}, toot_inner_deg=20.0, sweep_deg=20.0, **kw)


def test_included_angle_and_cross_values_by_hand() -> None:
    r = example()
    assert r.value("included_angle_deg", "FL") == pytest.approx(13.1 - 0.5)
    assert r.quantity("included_angle_deg", "FR").sigma_deg == pytest.approx(math.hypot(0.05, 0.02))
    assert r.value("cross_caster_deg") == pytest.approx(5.5 - 6.9)
    assert r.quantity("cross_caster_deg").sigma_deg == pytest.approx(0.05)  # √(0.03² + 0.04²)
    assert r.value("cross_sai_deg") == pytest.approx(0.2)


def test_an_invalid_input_makes_what_depends_on_it_invalid_and_nan() -> None:
    r = SteeringResult.from_wheels({"FL": q(5.5), "FR": q(math.nan, valid=False)}, {"FL": q(13.0), "FR": q(13.0)},
                                   {"FL": q(-0.5), "FR": q(-0.5)})
    assert r.quantity("caster_deg", "FL").valid and not r.quantity("caster_deg", "FR").valid
    assert not r.quantity("cross_caster_deg").valid and math.isnan(r.value("cross_caster_deg"))
    assert r.quantity("cross_sai_deg").valid
    assert not any(r.quantity("toe_out_on_turns_deg", t).valid for t in ("left", "right"))  # not measured
    assert not SteeringResult.missing().any_valid


def test_json_has_values_sigma_and_valid_like_the_alignment_result_and_round_trips() -> None:
    r = example(method="direct")
    d = json.loads(json.dumps(r.to_dict()))
    assert set(d["caster_deg"]) == {"FL", "FR"} and d["sigma"]["caster_deg"]["FR"] == 0.04
    assert d["valid"]["included_angle_deg"] == {"FL": True, "FR": True}
    back = SteeringResult.from_dict(d, r.meta())
    assert [x for _, _, x in back.items()] == [x for _, _, x in r.items()]
    assert (back.method, back.sweep_deg, back.toot_inner_deg) == ("direct", 20.0, 20.0)
    d["valid"]["sai_deg"]["FL"] = "yes"
    with pytest.raises(ValueError, match="valid.sai_deg.FL must be true or false"):
        SteeringResult.from_dict(d)


def test_the_demo_spec_judges_caster_cross_caster_sai_and_toe_out_on_turns() -> None:
    checks = {c.path: c for c in VehicleSpec.load("demo").check_steering(example())}
    assert [c for c in checks] == [n if k is None else f"{n}.{k}" for n, k in steering_paths()]
    assert checks["caster_deg.FL"].status == "in"  # 5.9 ± 0.75
    assert checks["caster_deg.FR"].status == "out"
    assert (checks["caster_deg.FR"].min_deg, checks["caster_deg.FR"].max_deg) == (5.9 - 0.75, 5.9 + 0.75)
    assert checks["cross_caster_deg"].status == "out"  # -1.4 beyond ± 0.75
    assert checks["included_angle_deg.FL"].status == "not specified"
    assert checks["toe_out_on_turns_deg.left"].status == "in" and checks["toe_out_on_turns_deg.left"].nominal_deg == 18.51
    assert checks["caster_deg.FL"].label == "Caster FL"
    assert checks["toe_out_on_turns_deg.right"].label == "Toe-out on turns (outer wheel), right turn"


def test_steering_entries_in_a_spec_file_are_checked_like_the_others() -> None:
    base = {"format": "toecan-spec/1", "name": "x", "source": "y"}
    spec = VehicleSpec.from_dict({**base, "values": {"caster_deg": {"FL": {"nominal_deg": 6.0, "tolerance_deg": 0.5}},
                                                     "toe_out_on_turns_deg": {"left": {"min_deg": 18.0}}}})
    assert VehicleSpec.from_dict(spec.to_dict()) == spec
    checks = {c.path: c.status for c in spec.check_steering(example())}
    assert checks["caster_deg.FL"] == "in" and checks["caster_deg.FR"] == "not specified"
    assert checks["toe_out_on_turns_deg.left"] == "in" and checks["toe_out_on_turns_deg.right"] == "not specified"
    with pytest.raises(SpecError, match="values.caster_deg.RL: unknown key; allowed: FL, FR, front"):
        VehicleSpec.from_dict({**base, "values": {"caster_deg": {"RL": {"nominal_deg": 6.0}}}})
    with pytest.raises(SpecError, match="given for the axle and for a wheel"):
        VehicleSpec.from_dict({**base, "values": {"sai_deg": {"front": {"nominal_deg": 13},
                                                              "FL": {"nominal_deg": 13}}}})
    with pytest.raises(TypeError, match="needs a SteeringResult"):
        spec.check_steering(object())  # type: ignore[arg-type]


# ------------------------------------------------------------------ in the reports
def _report(**kw: object) -> object:
    from toecan.alignment import truth_result
    from toecan.report import AlignmentReport

    camber = {"FL": -0.5, "FR": -0.5, "RL": -1.0, "RR": -1.0}
    toe = {"FL": 0.05, "FR": 0.05, "RL": 0.10, "RR": 0.10}
    truth_steering = SteeringResult.from_wheels({"FL": q(5.5, 0), "FR": q(6.9, 0)}, {"FL": q(13.1, 0), "FR": q(12.9, 0)},
                                                {"FL": q(-0.5, 0), "FR": q(-0.4, 0)})
    return AlignmentReport(truth_result(toe, camber), spec=VehicleSpec.load("demo"), truth=truth_result(toe, camber),
                           steering=example(), steering_truth=truth_steering, **kw)  # type: ignore[arg-type]


def test_reports_carry_caster_sai_and_included_angle_beside_the_other_quantities() -> None:
    import xml.etree.ElementTree as ET

    from toecan.report import AlignmentReport

    rep = _report()
    data = json.loads(rep.to_json())  # type: ignore[attr-defined]
    m = data["measured"]
    assert m["caster_deg"] == {"FL": 5.5, "FR": 6.9} and m["sigma"]["caster_deg"]["FR"] == 0.04
    assert m["valid"]["included_angle_deg"] == {"FL": True, "FR": True} and "toe_deg" in m["valid"]
    assert m["included_angle_deg"]["FL"] == pytest.approx(12.6)
    assert data["truth"]["caster_deg"] == {"FL": 5.5, "FR": 6.9}
    assert data["steering"] == {"method": "camber_change", "sweep_deg": 20.0, "toot_inner_deg": 20.0}
    statuses = {c["quantity"]: c["status"] for c in data["checks"]["after"]}
    assert statuses["caster_deg.FR"] == "out" and statuses["cross_caster_deg"] == "out"
    assert data["verdict"]["after"]["status"] == "out"  # caster FR out of 5.9 ± 0.75
    back = AlignmentReport.from_json(rep.to_json())  # type: ignore[attr-defined]
    assert back.steering is not None and back.steering.value("caster_deg", "FR") == 6.9
    assert back.to_dict()["checks"] == data["checks"]
    text = rep.to_text(colour=False)  # type: ignore[attr-defined]
    line = next(ln for ln in text.splitlines() if ln.startswith("Caster FR "))
    assert "+6.90" in line and "OUT" in line and "+5.900°" in line  # value, status, truth
    page = rep.to_html()  # type: ignore[attr-defined]
    ids = {e.get("id"): e for e in ET.fromstring(page).iter() if e.get("id")}
    assert ids["after-caster-FR"].get("data-status") == "out" and "caster +6.90" in (ids["after-caster-FR"].text or "")
    assert ids["after-sai-FL"].get("data-status") == "in"


def test_toe_out_on_turns_is_not_judged_when_the_sweep_did_not_measure_it() -> None:
    ten = SteeringResult.from_wheels({"FL": q(5.9), "FR": q(5.9)}, {"FL": q(13.0), "FR": q(13.0)},
                                     {"FL": q(-0.5), "FR": q(-0.5)}, sweep_deg=10.0)
    paths = [c.path for c in VehicleSpec.load("demo").check_steering(ten)]
    assert "caster_deg.FL" in paths and not any(p.startswith("toe_out_on_turns_deg") for p in paths)
    assert "toe_out_on_turns_deg.left" in [c.path for c in VehicleSpec.load("demo").check_steering(example())]


def test_the_sweeps_instructions_and_the_terminals_stop() -> None:
    import io

    from toecan.master import Instruction, TerminalOperator
    from toecan.master.liftcontroller import PROMPT_CODES
    from toecan.master.operator import Action
    from toecan.protocol import PromptCode

    assert Instruction(Action.STEER, ("FL",), 10.0).text.startswith("Turn the steering until FL is at 10° to the left")
    assert "FR is at 20° to the right" in Instruction(Action.STEER, ("FR",), -20.0).text
    assert Instruction(Action.STEER, ("FL", "FR"), 0.0).text.startswith("Turn the steering back to straight ahead")
    assert [PROMPT_CODES[a] for a in (Action.LOCK_BRAKE, Action.LOCK_HEADS, Action.STEER, Action.UNLOCK_HEADS)] == [
        PromptCode.LOCK_BRAKE, PromptCode.LOCK_HEAD, PromptCode.STEER, PromptCode.UNLOCK_HEAD]
    out = io.StringIO()
    term = TerminalOperator(input=io.StringIO(""), output=out)
    term.steer_feedback("FL +7.2° (target +10°)", False)
    term.steer_feedback("stop, you are there: FL +9.9°", True)
    assert out.getvalue().splitlines() == ["    FL +7.2° (target +10°)", "    STOP: stop, you are there: FL +9.9°"]


def test_a_caster_plan_refuses_what_the_sweep_cannot_do() -> None:
    from toecan.master import CasterPlan, ConfigError, MasterConfig

    assert CasterPlan().method == "camber_change" and not CasterPlan().measures_toe_out_on_turns
    assert CasterPlan(sweep_deg=20.0).measures_toe_out_on_turns
    for bad, text in (({"sweep_deg": 30.0}, "sweep_deg must be 5..25"), ({"method": "gauge"}, "method must be"),
                      ({"max_short_deg": 12.0}, "must be below sweep_deg"), ({"rest_timeout_s": 0.0}, "must be >")):
        with pytest.raises(ConfigError, match=text):
            CasterPlan(**bad)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="caster must be a CasterPlan"):
        MasterConfig(caster={"sweep_deg": 10})  # type: ignore[arg-type]
