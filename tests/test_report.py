"""Alignment reports: JSON contract, in/out marking in text, JSON and SVG, self-contained HTML."""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET

import pytest

from toecan.alignment import WHEELS, WheelReading, compute_alignment, reference_diameter_mm, truth_result
from toecan.report import DRAW_FACTOR, STATUS_COLOURS, AlignmentReport
from toecan.spec import VehicleSpec

CAMBER = {"FL": -0.5, "FR": -0.5, "RL": -1.0, "RR": -1.0}


def result(toe: dict[str, float], missing: tuple[str, ...] = ()) -> object:
    """A measured result with 0.01° toe sigma from toe values (against the centreline)."""
    readings = {}
    for w in WHEELS:
        if w in missing:
            readings[w] = WheelReading.missing()
        else:
            h = -toe[w] if w in ("FL", "RL") else toe[w]
            readings[w] = WheelReading(h, CAMBER[w], 0.01, 0.02)
    return compute_alignment(readings)


GOOD = {"FL": 0.05, "FR": 0.05, "RL": 0.10, "RR": 0.10}  # inside every demo tolerance
BAD_FL = {"FL": 0.30, "FR": 0.05, "RL": 0.10, "RR": 0.10}  # FL toe 0.30 > 0.15, total front 0.35 > 0.30


def report(**kw: object) -> AlignmentReport:
    args: dict[str, object] = {"spec": VehicleSpec.load("demo"), "meta": {"seed": 7, "imu_grade": "mpu6000"}}
    args.update(kw)
    return AlignmentReport(args.pop("after", result(GOOD)), **args)  # type: ignore[arg-type]


def svg_elements(html_text: str) -> dict[str, ET.Element]:
    root = ET.fromstring(html_text)  # the whole page is well-formed XML
    return {e.get("id"): e for e in root.iter() if e.get("id")}


def row(text: str, label: str) -> str:
    lines = [ln for ln in text.splitlines() if ln.startswith(label + " ") or ln.startswith(label + "  ")]
    assert len(lines) == 1, (label, lines)
    return lines[0]


def test_json_carries_the_contract_and_round_trips() -> None:
    truth = truth_result(GOOD, CAMBER)
    rep = report(after=result(GOOD), before=result(BAD_FL), truth=truth,
                 meta={"seed": 7, "imu_grade": "mpu6000", "calibration": {"FL": {"sigma_deg": 0.004}}})
    data = json.loads(rep.to_json())
    assert {"measured", "truth", "before", "spec", "checks", "meta"} <= set(data)
    exact = result(GOOD).to_dict()
    assert data["measured"].keys() == exact.keys()
    for w in WHEELS:  # rounded to what the measurement carries (1e-5°; 1σ to two significant digits)
        assert data["measured"]["toe_deg"][w] == pytest.approx(exact["toe_deg"][w], abs=5e-6)
        assert data["measured"]["sigma"]["toe_deg"][w] == pytest.approx(exact["sigma"]["toe_deg"][w], rel=0.05)
    assert data["truth"].keys() == data["measured"].keys()
    assert data["truth"]["toe_deg"] == GOOD
    assert data["meta"]["seed"] == 7 and data["meta"]["calibration"]["FL"]["sigma_deg"] == 0.004
    assert "time" in data["meta"]
    assert data["spec"]["name"] == "toecan demo vehicle"
    assert len(data["checks"]["after"]) == len(data["checks"]["before"]) == 18
    back = AlignmentReport.from_json(rep.to_json())
    assert back.to_dict() == rep.to_dict()


def test_json_without_optional_parts() -> None:
    data = json.loads(AlignmentReport(result(GOOD)).to_json())
    assert data["truth"] is None and data["before"] is None and data["spec"] is None
    assert {c["status"] for c in data["checks"]["after"]} == {"not specified"}
    with pytest.raises(ValueError, match="format must be 'toecan-report/1'"):
        AlignmentReport.from_dict({"measured": data["measured"]})


def test_out_of_tolerance_is_marked_in_text_json_and_svg() -> None:
    rep = report(after=result(BAD_FL))
    text = rep.to_text(colour=False)
    assert "OUT" in row(text, "Toe (thrust line) FL")
    assert "OUT" in row(text, "Total toe front")
    assert "OUT" not in row(text, "Toe (thrust line) FR")
    assert "OUT OF TOLERANCE" in text
    checks = {c["quantity"]: c["status"] for c in json.loads(rep.to_json())["checks"]["after"]}
    assert checks["toe_thrust_deg.FL"] == "out" and checks["total_toe_deg.front"] == "out"
    assert checks["toe_thrust_deg.FR"] == "in"
    els = svg_elements(rep.to_html())
    assert els["after-wheel-FL"].get("fill") == STATUS_COLOURS["out"]
    assert els["after-wheel-FL"].get("data-status") == "out"
    assert els["after-wheel-FR"].get("fill") == STATUS_COLOURS["in"]
    assert els["after-total-toe-front"].get("fill") == STATUS_COLOURS["out"]
    assert STATUS_COLOURS["out"] != STATUS_COLOURS["in"]


def test_html_is_well_formed_and_self_contained() -> None:
    page = report(before=result(BAD_FL), truth=truth_result(GOOD, CAMBER)).to_html()
    root = ET.fromstring(page)
    assert root.tag == "html"
    svgs = [e for e in root.iter("svg")]
    assert [s.get("id") for s in svgs] == ["before-top-view", "after-top-view"]  # side by side, before first
    assert not re.search(r"https?://", page)
    for e in root.iter():
        for attr in ("src", "href", "{http://www.w3.org/1999/xlink}href"):
            assert e.get(attr) is None, (e.tag, attr)
    assert not any(e.tag in ("link", "script", "img", "iframe") for e in root.iter())
    assert f"×{DRAW_FACTOR:g}" in page  # the exaggeration factor is stated


def test_only_after_view_without_before() -> None:
    els = svg_elements(report().to_html())
    assert "after-top-view" in els and "before-top-view" not in els
    with pytest.raises(ValueError, match="no 'before'"):
        report().to_svg("before")


def test_standalone_svg_parses_with_its_namespace() -> None:
    svg = ET.fromstring(report().to_svg())
    assert svg.tag == "{http://www.w3.org/2000/svg}svg"


def test_invalid_wheel_is_shown_as_invalid_not_as_a_number() -> None:
    rep = report(after=result(GOOD, missing=("RR",)))
    text = rep.to_text(colour=False)
    line = row(text, "Toe (centreline) RR")  # the rear toe row the spec judges: spec, then the value
    assert "invalid" in line and not re.search(r"\d", line.rsplit(")", 1)[1])
    assert "invalid" in row(text, "Thrust angle") and "INCOMPLETE" in text
    data = json.loads(rep.to_json())
    assert data["measured"]["toe_deg"]["RR"] is None and data["measured"]["valid"]["toe_deg"]["RR"] is False
    els = svg_elements(rep.to_html())
    assert els["after-wheel-RR"].get("data-status") == "invalid"
    assert els["after-wheel-RR"].get("fill") == STATUS_COLOURS["invalid"]
    assert els["after-toe-RR"].text == "invalid"
    assert els["after-thrust-angle"].text == "thrust angle invalid"
    assert "after-thrust-line" not in els  # no line drawn for an unknown thrust angle
    # FL's reading is fine: its toe against the centreline is still written (only the thrust line is lost).
    assert els["after-toe-FL"].text == "toe +0.050°"
    assert els["after-wheel-RR"].get("stroke-dasharray") and not els["after-wheel-FL"].get("stroke-dasharray")


def test_drawing_conventions() -> None:
    # Thrust +0.1° (rear wheels pointing right): the thrust line leans right; FL toe-in turns FL clockwise.
    rep = report(after=result({"FL": 0.05, "FR": 0.05, "RL": 0.2, "RR": 0.0}))
    els = svg_elements(rep.to_html())
    line = els["after-thrust-line"]
    assert float(line.get("x2")) > float(line.get("x1"))
    assert float(line.get("y2")) < float(line.get("y1"))  # towards the front (up)
    # FL toe against the thrust line = 0.05 - 0.1 = -0.05 (toe-out): drawn counter-clockwise by 20·0.05°.
    m = re.match(r"rotate\((-?[\d.]+) ", els["after-wheel-FL"].get("transform"))
    assert m and float(m.group(1)) == pytest.approx(-DRAW_FACTOR * 0.05, abs=0.01)


def test_text_colour_only_when_asked_or_on_a_tty(monkeypatch: pytest.MonkeyPatch) -> None:
    rep = report(after=result(BAD_FL))
    assert "\x1b[" in rep.to_text(colour=True)
    assert "\x1b[" not in rep.to_text(colour=False)
    monkeypatch.setattr("sys.stdout.isatty", lambda: False)
    assert "\x1b[" not in rep.to_text()
    monkeypatch.setattr("sys.stdout.isatty", lambda: True)
    assert "\x1b[" in rep.to_text()


def test_text_units() -> None:
    # Front total toe 0.17° (the Infiniti figure): 0°10′12″, and 2.4 mm at the D it implies.
    rep = AlignmentReport(result({"FL": 0.085, "FR": 0.085, "RL": 0.0, "RR": 0.0}), VehicleSpec.load("infiniti"))
    assert "+0.170°" in row(rep.to_text(colour=False), "Total toe front")
    assert "+0°10′12″" in row(rep.to_text(units="dm", colour=False), "Total toe front")
    d = reference_diameter_mm(2.4, 0.17)
    mm = rep.to_text(units="mm", rim_diameter_mm=d, colour=False)
    assert "+2.40 mm" in row(mm, "Total toe front")
    assert f"D = {d:g} mm" in mm
    assert "+0.000°" in row(mm, "Thrust angle")  # only toe goes to millimetres
    assert "no tol." in row(mm, "Total toe front")
    with pytest.raises(ValueError, match="needs rim_diameter_mm"):
        rep.to_text(units="mm")
    with pytest.raises(ValueError, match="units must be one of"):
        rep.to_text(units="rad")


def test_before_and_after_columns() -> None:
    text = report(after=result(GOOD), before=result(BAD_FL), truth=truth_result(GOOD, CAMBER)).to_text(colour=False)
    header = [ln for ln in text.splitlines() if ln.startswith("Quantity")][0]
    assert header.index("Before") < header.index("After") < header.index("Truth")
    line = row(text, "Total toe front")
    assert "+0.350°" in line and "OUT" in line and "+0.100°" in line
    assert "Before: OUT OF TOLERANCE" in text and "After: within tolerance" in text


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="JSON-serialisable"):
        report(meta={"seed": object()})
    with pytest.raises(TypeError, match="after must be an AlignmentResult"):
        AlignmentReport({"toe_deg": {}})  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="spec must be a VehicleSpec"):
        AlignmentReport(result(GOOD), spec="demo")  # type: ignore[arg-type]


def test_spec_text_is_escaped() -> None:
    spec = VehicleSpec.from_dict({"format": "toecan-spec/1", "name": "A <b>&</b> car", "source": "x",
                                  "values": {}})
    page = AlignmentReport(result(GOOD), spec).to_html()
    root = ET.fromstring(page)
    assert root.find("body/h1").text == "Alignment report: A <b>&</b> car"


# --- issue 12: verdict, job, metadata tables, labels, digits, rounding ----------------------------------------

JOB = {"make": "Volkswagen", "model": "Golf VII 1.4 TSI", "vin": "wvwzzzauzfw123456", "plate": "B-TC 1234",
       "technician": "A. Mechanic", "shop": "Example Garage", "date": "2026-12-16"}
NODES_META = {"nodes": {"FL": {"node_id": 1, "lost_frames": 0, "nmt_state": "OPERATIONAL"},
                        "FR": {"node_id": 2, "lost_frames": 3, "nmt_state": "OPERATIONAL"}},
              "timings_s": {"calibrate": 12.31, "zero": 5.2}, "calibrated": ["FL", "FR"], "seed": 7}


def navigation_result(toe: dict[str, float]) -> object:
    """A result with a navigation-grade 1σ (0.0004° per wheel), where ±0.000° would say nothing."""
    readings = {w: WheelReading(-toe[w] if w in ("FL", "RL") else toe[w], CAMBER[w], 0.0004, 0.0006) for w in WHEELS}
    return compute_alignment(readings)


def test_the_verdict_leads_the_html_and_the_text_and_is_in_the_json() -> None:
    rep = report(after=result(GOOD), before=result(BAD_FL))
    page = rep.to_html()
    root = ET.fromstring(page)
    body = list(root.find("body"))
    assert body[0].tag == "h1" and body[1].get("id") == "verdict"  # right under the title
    after = root.find(".//*[@id='verdict-after']")
    before = root.find(".//*[@id='verdict-before']")
    assert after.get("data-status") == "in" and after.find("strong").text == "within tolerance"
    assert before.get("data-status") == "out" and before.find("strong").text == "OUT OF TOLERANCE"
    assert page.index('id="verdict"') < page.index('id="values"') < page.index("<svg")
    text = rep.to_text(colour=False).splitlines()
    assert text[1].startswith("Before: OUT OF TOLERANCE") and text[2].startswith("After: within tolerance")
    v = json.loads(rep.to_json())["verdict"]
    assert v["after"] == {"status": "in", "text": "within tolerance", "in": 14, "out": 0, "invalid": 0}
    assert v["before"]["status"] == "out" and v["before"]["out"] == 2
    assert json.loads(report(after=result(GOOD, missing=("RR",))).to_json())["verdict"]["after"]["status"] == \
        "incomplete"
    assert json.loads(AlignmentReport(result(GOOD)).to_json())["verdict"]["after"]["status"] == "not judged"


def test_the_vehicle_and_job_are_in_the_html_text_and_json() -> None:
    rep = report(job=JOB)
    data = json.loads(rep.to_json())
    assert data["job"] == {**JOB, "vin": "WVWZZZAUZFW123456"}  # a VIN is written in capitals
    root = ET.fromstring(rep.to_html())
    cells = {tr.find("th").text: tr.find("td").text for tr in root.find(".//*[@id='job']").iter("tr")}
    assert cells == {"Vehicle": "Volkswagen Golf VII 1.4 TSI", "Specification": "toecan demo vehicle",
                     "VIN": "WVWZZZAUZFW123456", "Plate": "B-TC 1234", "Technician": "A. Mechanic",
                     "Shop": "Example Garage", "Date": "2026-12-16"}
    assert root.find("body/h1").text == "Alignment report: Volkswagen Golf VII 1.4 TSI"
    text = rep.to_text(colour=False)
    assert re.search(r"^VIN: +WVWZZZAUZFW123456$", text, re.M) and re.search(r"^Technician: +A\. Mechanic$", text, re.M)
    back = AlignmentReport.from_json(rep.to_json())
    assert back.job == rep.job and back.to_dict() == rep.to_dict()
    # the date defaults to the report's
    assert json.loads(report(meta={"time": "2025-03-04T10:00:00+00:00"}).to_json())["job"] == {"date": "2025-03-04"}


@pytest.mark.parametrize(("field", "value", "message"), [
    ("vin", "WVWZZZAUZFW12345", "VIN must be 17 characters"),
    ("vin", "WVWZZZAUZFW12345O", "VIN must be 17 characters"),  # O is not used in VINs
    ("date", "2026-13-01", "ISO date"),
    ("shop", "line\nbreak\x07", "printable"),
    ("make", "x" * 101, "at most 100"),
    ("technician", 5, "must be text"),
])
def test_bad_job_fields_are_refused_with_the_field_named(field: str, value: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        report(job={field: value})
    with pytest.raises(ValueError, match="unknown key"):
        report(job={"colour": "red"})


def test_metadata_is_a_table_never_raw_json() -> None:
    rep = report(meta=NODES_META)
    text = rep.to_text(colour=False)
    assert "{" not in text and '"' not in text
    lines = text.splitlines()
    header = next(i for i, ln in enumerate(lines) if ln.strip().startswith("node_id"))
    assert lines[header].split() == ["node_id", "lost_frames", "nmt_state"]
    assert lines[header + 2].split() == ["FR", "2", "3", "OPERATIONAL"]
    assert any(ln.strip() == "timings_s: calibrate 12.31, zero 5.2" for ln in lines)
    assert any(ln.strip() == "calibrated: FL, FR" for ln in lines)
    root = ET.fromstring(rep.to_html())
    meta = root.find(".//*[@id='meta']")
    assert "{" not in "".join(meta.itertext())
    grid = meta.find(".//table[@class='grid']")
    assert [th.text for th in grid.find("thead").iter("th")] == [None, "node_id", "lost_frames", "nmt_state"]
    fr = list(grid.find("tbody"))[1]
    assert fr.find("th").text == "FR" and [td.text for td in fr.iter("td")] == ["2", "3", "OPERATIONAL"]


def test_rear_toe_rows_say_centreline_and_appear_once() -> None:
    rep = report()
    text = rep.to_text(colour=False)
    assert "Toe (thrust line) RL" not in text and "Toe (thrust line) RR" not in text
    assert "Toe (thrust line) FL" in text
    row(text, "Toe (centreline) RL")  # exactly one row (the one the spec judges)
    assert "+0.100° (+0.000° … +0.200°)" in row(text, "Toe (centreline) RL")
    labels = {c["quantity"]: c["label"] for c in json.loads(rep.to_json())["checks"]["after"]}
    assert labels["toe_thrust_deg.RL"] == "Toe (centreline) RL" and labels["toe_thrust_deg.FL"] == \
        "Toe (thrust line) FL"
    root = ET.fromstring(rep.to_html())
    heads = [th.text for th in root.find(".//*[@id='values']/tbody").iter("th")]
    assert heads.count("Toe (centreline) RL") == 1 and "Toe (thrust line) RL" not in heads


def test_sigma_has_the_digits_the_grade_needs() -> None:
    rep = report(after=navigation_result(GOOD))
    text = rep.to_text(colour=False)
    assert "±0.000°" not in text
    line = row(text, "Camber FL")
    assert "±0.00060°" in line and "-0.5000°" in line  # the value gets the decimal its 1σ supports
    assert "±0.00057°" in row(text, "Total toe front")
    # a consumer-grade 1σ keeps three decimals
    assert "±0.020°" in row(report().to_text(colour=False), "Camber FL")
    assert "+0.050°" in row(report().to_text(colour=False), "Toe (thrust line) FL")


def test_json_floats_are_rounded_to_what_the_measurement_carries() -> None:
    truth = truth_result({"FL": 0.05, "FR": 0.07, "RL": 0.12, "RR": 0.08}, CAMBER)  # 0.12 - 0.08 ... = 0.0199999…
    rep = report(after=navigation_result(GOOD), truth=truth)
    text = rep.to_json()
    assert not re.search(r"\d\.\d{8,}", text), re.findall(r"-?\d+\.\d{8,}", text)[:5]
    data = json.loads(text)
    assert data["truth"]["thrust_angle_deg"] == 0.02 and data["truth"]["total_toe_deg"]["front"] == 0.12
    assert data["measured"]["sigma"]["camber_deg"]["FL"] == 0.0006
    assert data["measured"]["sigma"]["total_toe_deg"]["front"] == 0.00057


def test_result_json_rounds_like_the_report() -> None:
    from toecan.report import result_json

    r = navigation_result(GOOD)
    assert result_json(r) == json.loads(report(after=r).to_json())["measured"]
    assert not re.search(r"\d\.\d{8,}", json.dumps(result_json(truth_result({"FL": 0.05, "FR": 0.07, "RL": 0.12,
                                                                               "RR": 0.08}, CAMBER))))
