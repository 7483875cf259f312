"""Alignment conventions (README "Conventions"), one convention per test, with hand-computed values."""

from __future__ import annotations

import json
import math

import pytest

from toecan.alignment import (
    AXLES,
    WHEELS,
    AlignmentResult,
    WheelReading,
    axle,
    compute_alignment,
    deg_to_dms,
    format_dm,
    heading_from_toe,
    is_left,
    parse_dm,
    reference_diameter_mm,
    side,
    toe_deg_from_mm,
    toe_from_heading,
    toe_mm,
    truth_result,
)


def straight(**headings: float) -> dict[str, WheelReading]:
    """All four wheels straight ahead with zero camber, except the headings given."""
    return {w: WheelReading(headings.get(w, 0.0), 0.0, 0.0, 0.0) for w in WHEELS}


def test_side_helpers() -> None:
    assert [side(w) for w in WHEELS] == ["left", "right", "left", "right"]
    assert [axle(w) for w in WHEELS] == ["front", "front", "rear", "rear"]
    assert is_left("RL") and not is_left("RR")
    assert AXLES["rear"] == ("RL", "RR")
    with pytest.raises(ValueError, match="unknown wheel 'fl'"):
        side("fl")


def test_left_wheel_pointing_right_is_toe_in() -> None:
    # Pointing right = clockwise from above = negative heading.
    r = compute_alignment(straight(FL=-0.2))
    assert r.toe_deg["FL"] == pytest.approx(0.2)
    assert toe_from_heading("FL", -0.2) == pytest.approx(0.2)


def test_right_wheel_pointing_right_is_toe_out() -> None:
    r = compute_alignment(straight(FR=-0.2))
    assert r.toe_deg["FR"] == pytest.approx(-0.2)


def test_heading_is_wrapped_before_toe() -> None:
    # 359.9° is 0.1° counter-clockwise: the right wheel points left, toe-in.
    assert toe_from_heading("FR", -359.9) == pytest.approx(0.1)
    assert heading_from_toe("RL", 0.3) == pytest.approx(-0.3)


def test_thrust_angle_positive_when_rear_wheels_point_right() -> None:
    # Both rear wheels 0.3° clockwise: toe_RL = +0.3, toe_RR = -0.3, thrust = (0.3 - (-0.3))/2 = 0.3.
    r = compute_alignment(straight(RL=-0.3, RR=-0.3))
    assert r.thrust_angle_deg == pytest.approx(0.3)
    assert r.total_toe_deg["rear"] == pytest.approx(0.0)


def test_front_toe_against_the_thrust_line() -> None:
    # Rear wheels 0.3° clockwise (thrust +0.3), fronts straight ahead on the runway: each front wheel
    # is 0.3° left of the thrust line: FL toe-out -0.3, FR toe-in +0.3 (toe_FL - thrust, toe_FR + thrust).
    r = compute_alignment(straight(RL=-0.3, RR=-0.3))
    assert r.toe_thrust_deg["FL"] == pytest.approx(-0.3)
    assert r.toe_thrust_deg["FR"] == pytest.approx(0.3)
    assert r.toe_deg["FL"] == pytest.approx(0.0) and r.toe_deg["FR"] == pytest.approx(0.0)
    # Rear toe against the thrust line is the rear toe against the centreline.
    assert r.toe_thrust_deg["RL"] == r.toe_deg["RL"] == pytest.approx(0.3)
    # Steering-wheel angle: (toe_FL_thrust - toe_FR_thrust)/2 = (-0.3 - 0.3)/2 = -0.3: the fronts point
    # 0.3° left of the thrust line.
    assert r.steering_wheel_angle_deg == pytest.approx(-0.3)


def test_steering_wheel_angle_positive_when_fronts_steered_right() -> None:
    # Fronts 1° clockwise, rears straight: (L - R)/2 of the toe = (1 - (-1))/2 = +1.
    r = compute_alignment(straight(FL=-1.0, FR=-1.0))
    assert r.steering_wheel_angle_deg == pytest.approx(1.0)
    assert r.total_toe_deg["front"] == pytest.approx(0.0)


def test_common_heading_offset_leaves_total_toe_and_thrust_referenced_values() -> None:
    # Vehicle yawed by 0.5° on the runway (every heading +0.5°) on top of a real alignment.
    base = dict(FL=-0.10, FR=0.05, RL=-0.08, RR=0.12)
    square = compute_alignment(straight(**base))
    yawed = compute_alignment(straight(**{w: h + 0.5 for w, h in base.items()}))
    for a in AXLES:
        assert yawed.total_toe_deg[a] == pytest.approx(square.total_toe_deg[a], abs=1e-12)
    for w in ("FL", "FR"):
        assert yawed.toe_thrust_deg[w] == pytest.approx(square.toe_thrust_deg[w], abs=1e-12)
    assert yawed.steering_wheel_angle_deg == pytest.approx(square.steering_wheel_angle_deg, abs=1e-12)
    # Against the centreline (runway) the yaw shows: left -0.5, right +0.5, thrust -0.5.
    assert yawed.toe_deg["FL"] == pytest.approx(square.toe_deg["FL"] - 0.5)
    assert yawed.toe_deg["RR"] == pytest.approx(square.toe_deg["RR"] + 0.5)
    assert yawed.thrust_angle_deg == pytest.approx(square.thrust_angle_deg - 0.5)


def test_total_toe_sums_left_and_right() -> None:
    # FL 0.1° toe-in, FR 0.05° toe-in.
    r = compute_alignment(straight(FL=-0.1, FR=0.05))
    assert r.total_toe_deg["front"] == pytest.approx(0.15)


def test_camber_and_cross_camber() -> None:
    readings = {
        "FL": WheelReading(0.0, -0.40, 0.0, 0.0),
        "FR": WheelReading(0.0, -0.90, 0.0, 0.0),
        "RL": WheelReading(0.0, -1.20, 0.0, 0.0),
        "RR": WheelReading(0.0, -1.00, 0.0, 0.0),
    }
    r = compute_alignment(readings)
    assert dict(r.camber_deg) == {"FL": -0.40, "FR": -0.90, "RL": -1.20, "RR": -1.00}
    assert r.cross_camber_deg["front"] == pytest.approx(0.50)  # left - right = -0.40 - (-0.90)
    assert r.cross_camber_deg["rear"] == pytest.approx(-0.20)


def test_invalid_wheel_invalidates_exactly_its_dependents() -> None:
    readings = straight(FL=-0.1, FR=0.05, RL=-0.08)
    readings["RR"] = WheelReading(123.0, 45.0, 0.01, 0.01, valid=False)  # stale numbers must not leak
    r = compute_alignment(readings)
    d = r.to_dict()
    dependent = [
        ("toe_deg", "RR"), ("camber_deg", "RR"), ("toe_thrust_deg", "RR"), ("toe_thrust_deg", "FL"),
        ("toe_thrust_deg", "FR"), ("total_toe_deg", "rear"), ("cross_camber_deg", "rear"),
        ("thrust_angle_deg", None), ("steering_wheel_angle_deg", None),
    ]
    for name, key in dependent:
        q = r.quantity(name, key)
        assert not q.valid and math.isnan(q.value_deg) and math.isnan(q.sigma_deg), (name, key)
        assert (d[name] if key is None else d[name][key]) is None
        assert (d["valid"][name] if key is None else d["valid"][name][key]) is False
    independent = [
        ("toe_deg", "FL"), ("toe_deg", "FR"), ("toe_deg", "RL"), ("toe_thrust_deg", "RL"),
        ("camber_deg", "FL"), ("total_toe_deg", "front"), ("cross_camber_deg", "front"),
    ]
    for name, key in independent:
        q = r.quantity(name, key)
        assert q.valid and math.isfinite(q.value_deg), (name, key)
    assert r.total_toe_deg["front"] == pytest.approx(0.15)
    assert dict(r.wheels_valid) == {"FL": True, "FR": True, "RL": True, "RR": False}
    # 18 values in all; only the 9 listed as dependent are invalid.
    assert sum(not q.valid for _, _, q in r.quantities()) == 9 == len(list(r.quantities())) - 9
    # JSON has null, not NaN.
    assert "NaN" not in json.dumps(d)


def test_sigma_propagation_by_hand() -> None:
    s = {"FL": 0.03, "FR": 0.04, "RL": 0.012, "RR": 0.016}
    c = {"FL": 0.05, "FR": 0.12, "RL": 0.09, "RR": 0.12}
    r = compute_alignment({w: WheelReading(0.0, 0.0, s[w], c[w]) for w in WHEELS})
    assert r.sigma["toe_deg"]["FR"] == 0.04
    assert r.sigma["total_toe_deg"]["front"] == pytest.approx(0.05)  # √(0.03² + 0.04²)
    assert r.sigma["total_toe_deg"]["rear"] == pytest.approx(0.02)  # √(0.012² + 0.016²)
    assert r.sigma["thrust_angle_deg"] == pytest.approx(0.01)  # ½·0.02
    assert r.sigma["toe_thrust_deg"]["FL"] == pytest.approx(math.sqrt(0.03**2 + 0.01**2))
    assert r.sigma["toe_thrust_deg"]["FR"] == pytest.approx(math.sqrt(0.04**2 + 0.01**2))
    assert r.sigma["toe_thrust_deg"]["RR"] == 0.016
    # ½·√(0.03² + 0.04² + 0.012² + 0.016²) = ½·√(0.0025 + 0.0004)
    assert r.sigma["steering_wheel_angle_deg"] == pytest.approx(0.5 * math.sqrt(0.0029))
    assert r.sigma["cross_camber_deg"]["front"] == pytest.approx(0.13)  # √(0.05² + 0.12²)
    assert r.sigma["cross_camber_deg"]["rear"] == pytest.approx(0.15)  # √(0.09² + 0.12²)


def test_unknown_sigma_stays_unknown() -> None:
    readings = straight()
    readings["FL"] = WheelReading(0.0, 0.0)  # sigmas default to NaN = unknown
    r = compute_alignment(readings)
    assert math.isnan(r.sigma["total_toe_deg"]["front"]) and r.valid["total_toe_deg"]["front"]
    assert r.sigma["total_toe_deg"]["rear"] == 0.0


def test_bad_readings_give_specific_errors() -> None:
    with pytest.raises(ValueError, match="missing RR"):
        compute_alignment({w: WheelReading(0, 0) for w in ("FL", "FR", "RL")})
    with pytest.raises(ValueError, match="unknown wheel"):
        compute_alignment({**straight(), "LF": WheelReading(0, 0)})
    with pytest.raises(TypeError, match=r"readings\['FL'\] must be a WheelReading"):
        compute_alignment({**straight(), "FL": (0.0, 0.0)})  # type: ignore[dict-item]
    with pytest.raises(ValueError, match="marked valid"):
        WheelReading(math.nan, 0.0)
    with pytest.raises(ValueError, match="heading_sigma_deg must be ≥ 0"):
        WheelReading(0.0, 0.0, -0.1)
    with pytest.raises(TypeError, match="must be a number"):
        WheelReading("0.1", 0.0)  # type: ignore[arg-type]


def test_to_dict_keys_and_round_trip() -> None:
    r = compute_alignment(
        {"FL": WheelReading(-0.1, -0.5, 0.02, 0.03), "FR": WheelReading(0.07, -0.6, 0.02, 0.03),
         "RL": WheelReading(-0.05, -1.0, 0.02, 0.03), "RR": WheelReading.missing()}
    )
    d = json.loads(json.dumps(r.to_dict(), allow_nan=False))
    for name in ("toe_deg", "toe_thrust_deg", "camber_deg"):
        assert set(d[name]) == set(WHEELS) == set(d["sigma"][name]) == set(d["valid"][name])
    for name in ("total_toe_deg", "cross_camber_deg"):
        assert set(d[name]) == {"front", "rear"}
    assert {"thrust_angle_deg", "steering_wheel_angle_deg", "sigma", "valid"} <= set(d)
    back = AlignmentResult.from_dict(d)
    assert back.to_dict() == r.to_dict()
    assert back.toe_deg["FL"] == pytest.approx(0.1)


def test_from_dict_names_the_bad_key() -> None:
    d = truth_result({w: 0.0 for w in WHEELS}, {w: 0.0 for w in WHEELS}).to_dict()
    d["camber_deg"]["FR"] = "x"
    with pytest.raises(ValueError, match=r"camber_deg\.FR must be a number"):
        AlignmentResult.from_dict(d)
    d = truth_result({w: 0.0 for w in WHEELS}, {w: 0.0 for w in WHEELS}).to_dict()
    del d["sigma"]["total_toe_deg"]["rear"]
    with pytest.raises(ValueError, match=r"sigma\.total_toe_deg must have exactly the keys front, rear"):
        AlignmentResult.from_dict(d)


def test_truth_result_has_the_measured_structure() -> None:
    toe = {"FL": 0.10, "FR": 0.05, "RL": 0.12, "RR": 0.04}
    camber = {"FL": -0.5, "FR": -0.7, "RL": -1.0, "RR": -1.1}
    t = truth_result(toe, camber)
    assert dict(t.toe_deg) == toe  # vehicle truth toe is against the geometric centreline
    assert t.total_toe_deg["front"] == pytest.approx(0.15)
    assert t.total_toe_deg["rear"] == pytest.approx(0.16)
    assert t.thrust_angle_deg == pytest.approx(0.04)  # (0.12 - 0.04)/2
    assert t.toe_thrust_deg["FL"] == pytest.approx(0.06)
    assert t.toe_thrust_deg["FR"] == pytest.approx(0.09)
    assert t.cross_camber_deg["front"] == pytest.approx(0.2)
    assert t.sigma["toe_deg"]["RR"] == 0.0
    measured = compute_alignment(straight())
    assert t.to_dict().keys() == measured.to_dict().keys()
    with pytest.raises(ValueError, match="truth toe_deg must have exactly the keys"):
        truth_result({"FL": 0.0}, camber)


def test_degrees_minutes_infiniti_example() -> None:
    # Infiniti's published total toe: 2.4 mm = 0°10′12″ = 0.17°.
    assert deg_to_dms(0.17) == (1, 0, 10, 12)  # 0.17·60 = 10.2′, 0.2′·60 = 12″
    assert format_dm(0.17) == "0°10′12″"
    assert parse_dm("0°10′12″") == pytest.approx(0.17, abs=1e-12)
    assert parse_dm("0°10'12\"") == pytest.approx(0.17, abs=1e-12)
    assert parse_dm("0°10.2′") == pytest.approx(0.17, abs=1e-12)
    assert format_dm(0.17, seconds=False) == "0°10′"


def test_degrees_minutes_signs_and_carries() -> None:
    assert format_dm(-0.05, seconds=False) == "-0°03′"  # 3′ exactly
    assert format_dm(-0.30) == "-0°18′00″"
    assert format_dm(0.10, plus=True) == "+0°06′00″"
    assert format_dm(1.99999) == "2°00′00″"  # 59.96″ rounds up and carries into the degrees
    assert parse_dm("-1°30′") == -1.5
    assert parse_dm("2.5°") == 2.5
    with pytest.raises(ValueError, match="not a degrees-minutes angle"):
        parse_dm("ten minutes")
    with pytest.raises(ValueError, match="below 60"):
        parse_dm("0°75′")


def test_toe_in_millimetres_at_a_stated_diameter() -> None:
    # 2.4 mm and 0.17° imply D = 2.4 / tan 0.17° = 2.4 / 0.0029670… ≈ 808.88 mm.
    d = reference_diameter_mm(2.4, 0.17)
    assert d == pytest.approx(2.4 / 0.00296706, rel=1e-5)
    assert toe_mm(0.17, d) == pytest.approx(2.4)
    assert toe_deg_from_mm(2.4, d) == pytest.approx(0.17)
    # At D = 1000 mm, 1° of toe is 1000·tan 1° = 17.455 mm.
    assert toe_mm(1.0, 1000.0) == pytest.approx(17.4551, abs=1e-4)
    assert toe_mm(-1.0, 1000.0) == pytest.approx(-17.4551, abs=1e-4)
    with pytest.raises(ValueError, match="reference diameter must be a positive"):
        toe_mm(0.1, 0.0)
