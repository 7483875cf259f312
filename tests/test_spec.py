"""Vehicle specifications: the bundled OEM examples, tolerance checks, and errors for malformed files."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from toecan.alignment import WHEELS, WheelReading, compute_alignment, parse_dm, truth_result
from toecan.spec import SpecCheck, SpecError, VehicleSpec


def vehicle(front_total: float = 0.10, thrust: float = 0.0) -> Any:
    """A truth with the given front total toe (split evenly) and thrust angle (rear toe ±thrust)."""
    toe = {"FL": front_total / 2, "FR": front_total / 2, "RL": thrust, "RR": -thrust}
    return truth_result(toe, {w: -0.5 for w in WHEELS})


def by_path(checks: list[SpecCheck]) -> dict[str, SpecCheck]:
    return {c.path: c for c in checks}


def minimal(**values: Any) -> dict[str, Any]:
    return {"format": "toecan-spec/1", "name": "t", "source": "test", "values": values}


def test_bundled_specs_load_and_round_trip() -> None:
    assert {"dodge-caravan", "infiniti", "demo"} <= set(VehicleSpec.available())
    for name in VehicleSpec.available():
        spec = VehicleSpec.load(name)
        assert spec.source.strip() and spec.name.strip()
        assert VehicleSpec.from_dict(json.loads(json.dumps(spec.to_dict()))) == spec


def test_dodge_caravan_figures_from_the_oem_specification() -> None:
    spec = VehicleSpec.load("dodge-caravan")
    assert "OEM" in spec.source
    checks = by_path(spec.check(vehicle(front_total=0.10, thrust=0.0)))
    tt = checks["total_toe_deg.front"]
    assert (tt.nominal_deg, tt.min_deg, tt.max_deg, tt.status) == (0.10, -0.10, 0.30, "in")
    th = checks["thrust_angle_deg"]
    assert (th.nominal_deg, th.min_deg, th.max_deg) == (0.0, -0.30, 0.30)
    # Figures the source does not give stay unspecified.
    assert checks["total_toe_deg.rear"].status == "not specified"
    assert checks["camber_deg.FL"].status == "not specified"
    assert checks["camber_deg.FL"].nominal_deg is None


@pytest.mark.parametrize(
    ("front_total", "thrust", "tt_status", "th_status"),
    [(0.30, 0.0, "in", "in"), (0.31, 0.0, "out", "in"), (-0.11, 0.0, "out", "in"),
     (0.10, 0.30, "in", "in"), (0.10, -0.35, "in", "out")],
)
def test_limits_are_inclusive(front_total: float, thrust: float, tt_status: str, th_status: str) -> None:
    checks = by_path(VehicleSpec.load("dodge-caravan").check(vehicle(front_total, thrust)))
    assert checks["total_toe_deg.front"].status == tt_status
    assert checks["thrust_angle_deg"].status == th_status


def test_infiniti_in_degrees_without_tolerance() -> None:
    spec = VehicleSpec.load("infiniti")
    c = by_path(spec.check(vehicle(front_total=0.5)))["total_toe_deg.front"]
    assert c.nominal_deg == pytest.approx(parse_dm("0°10′12″"))
    assert c.min_deg is None and c.max_deg is None
    assert c.status == "no tolerance"  # the published figure has no tolerance, toecan invents none
    assert "809" in spec.notes  # the diameter the 2.4 mm implies is stated


def test_invalid_value_is_invalid_not_judged() -> None:
    readings = {w: WheelReading(0.0, 0.0, 0.0, 0.0) for w in WHEELS}
    readings["FR"] = WheelReading.missing()
    checks = by_path(VehicleSpec.load("dodge-caravan").check(compute_alignment(readings)))
    c = checks["total_toe_deg.front"]
    assert c.status == "invalid" and math.isnan(c.value_deg) and c.nominal_deg == 0.10
    assert checks["thrust_angle_deg"].status == "in"  # rear wheels are fine
    assert c.to_dict()["value_deg"] is None


def test_axle_key_applies_to_both_wheels_and_wheel_key_to_one() -> None:
    spec = VehicleSpec.from_dict(minimal(
        camber_deg={"front": {"nominal_deg": -0.5, "tolerance_deg": 0.25}, "RR": {"max_deg": -0.6}},
    ))
    r = truth_result({w: 0.0 for w in WHEELS}, {"FL": -0.5, "FR": -0.8, "RL": 0.0, "RR": -0.5})
    checks = by_path(spec.check(r))
    assert checks["camber_deg.FL"].status == "in"
    assert checks["camber_deg.FR"].status == "out"  # -0.8 < -0.5 - 0.25
    assert checks["camber_deg.RL"].status == "not specified"
    assert checks["camber_deg.RR"].status == "out"  # one-sided: -0.5 > -0.6
    assert (checks["camber_deg.RR"].min_deg, checks["camber_deg.RR"].max_deg) == (None, -0.6)


def test_every_result_value_gets_a_check() -> None:
    checks = VehicleSpec.load("demo").check(vehicle())
    assert len(checks) == 18 and len({c.path for c in checks}) == 18
    assert all(SpecCheck.from_dict(c.to_dict()) == c for c in checks)


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"total_toe": {"front": {"nominal_deg": 0.1}}}, r"values\.total_toe: unknown quantity"),
        ({"total_toe_deg": {"FL": {"nominal_deg": 0.1}}}, r"values\.total_toe_deg\.FL: unknown key"),
        ({"total_toe_deg": {"front": {"nominal_mm": 2.4}}}, r"front\.nominal_mm: unknown key.*degrees only"),
        ({"thrust_angle_deg": {"nominal_deg": "0.1"}}, r"thrust_angle_deg\.nominal_deg: expected a finite number"),
        ({"thrust_angle_deg": {"tolerance_deg": 0.3}}, r"tolerance_deg: needs nominal_deg"),
        ({"thrust_angle_deg": {"nominal_deg": 0, "tolerance_deg": -0.3}}, r"must be ≥ 0"),
        ({"thrust_angle_deg": {"nominal_deg": 0, "tolerance_deg": 0.3, "max_deg": 1}}, r"not both"),
        ({"thrust_angle_deg": {"min_deg": 0.3, "max_deg": -0.3}}, r"min_deg 0.3 is above max_deg -0.3"),
        ({"thrust_angle_deg": {"nominal_deg": 1.0, "min_deg": -0.3, "max_deg": 0.3}}, r"outside"),
        ({"thrust_angle_deg": {}}, r"needs nominal_deg"),
        ({"camber_deg": {"front": {"nominal_deg": 0}, "FL": {"nominal_deg": 0}}}, r"camber_deg\.front: given for"),
        ({"camber_deg": {"nominal_deg": 0}}, r"values\.camber_deg\.nominal_deg: unknown key"),
    ],
)
def test_malformed_spec_names_file_and_key(tmp_path: Path, values: dict[str, Any], message: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(minimal(**values)), encoding="utf-8")
    with pytest.raises(SpecError, match=message) as info:
        VehicleSpec.load(path)
    assert str(path) in str(info.value)


def test_file_level_errors(tmp_path: Path) -> None:
    broken = tmp_path / "broken.json"
    broken.write_text('{"format": "toecan-spec/1",', encoding="utf-8")
    with pytest.raises(SpecError, match=r"broken\.json: not valid JSON.*line 1"):
        VehicleSpec.load(broken)
    with pytest.raises(SpecError, match=r"cannot read specification file"):
        VehicleSpec.load(tmp_path / "absent.json")
    with pytest.raises(SpecError, match=r"no bundled specification named 'ford-t'; available: .*dodge-caravan"):
        VehicleSpec.load("ford-t")
    nameless = tmp_path / "nameless.json"
    nameless.write_text(json.dumps({"format": "toecan-spec/1", "source": "x", "values": {}}), encoding="utf-8")
    with pytest.raises(SpecError, match=r"nameless\.json: name: required"):
        VehicleSpec.load(nameless)
    with pytest.raises(SpecError, match=r"format: expected 'toecan-spec/1'"):
        VehicleSpec.from_dict({"format": "v0", "name": "x", "source": "y", "values": {}})
