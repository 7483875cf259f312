"""The accuracy benchmark's machine-readable output (issue 10): its shape and value ranges, not its figures."""

from __future__ import annotations

import importlib
import json
import math
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
KEYS = {"quantity", "grade", "transfer_s", "method", "p50_deg", "p95_deg", "floor_p95_deg", "coverage_95", "trials"}


def _load(name: str):
    if str(BENCH) not in sys.path:
        sys.path.insert(0, str(BENCH))
    return importlib.import_module(name)  # the benchmarks directory is not a package


@pytest.fixture(scope="module")
def rows():
    acc = _load("accuracy")
    import io
    from contextlib import redirect_stdout

    buf = io.StringIO()
    with redirect_stdout(buf):
        assert acc.main(["--json", "--toe-trials", "2", "--transfers", "5", "--grades", "navigation"]) == 0
    out = buf.getvalue()
    doc = json.loads(out)  # exactly one JSON object: any other printed line would break this
    assert out.strip().startswith("{") and out.strip().endswith("}")
    return doc["rows"]


def test_json_is_one_object_of_rows_with_the_issue_keys(rows):
    assert rows and all(set(r) == KEYS for r in rows)
    assert {r["quantity"] for r in rows} == {"z_axis", "total_toe", "toe", "camber"}
    assert all(r["grade"] == "navigation" for r in rows)
    for r in rows:
        if r["quantity"] == "z_axis":
            assert r["transfer_s"] is None
        else:
            assert r["transfer_s"] == 5.0
    # the shipped procedure is named "recommended", once per quantity
    rec = [r["quantity"] for r in rows if r["method"] == "recommended"]
    assert sorted(rec) == sorted({"z_axis", "total_toe", "toe", "camber"})


def test_json_values_are_finite_and_in_range(rows):
    for r in rows:
        for k in ("p50_deg", "p95_deg", "floor_p95_deg", "coverage_95"):
            assert isinstance(r[k], float) and math.isfinite(r[k]), (k, r)
        assert 0.0 <= r["p50_deg"] <= r["p95_deg"] < 5.0, r
        assert 0.0 <= r["floor_p95_deg"] < 5.0, r
        assert 0.0 <= r["coverage_95"] <= 1.0, r
        assert isinstance(r["trials"], int) and r["trials"] > 0
    by = {(r["quantity"], r["method"]): r for r in rows}
    # 2 vehicles: 8 calibrations, 4 wheels' toe and camber, 2 axles' total toe per vehicle
    assert by[("z_axis", "recommended")]["trials"] == 8
    assert by[("toe", "recommended")]["trials"] == 8
    assert by[("total_toe", "recommended")]["trials"] == 4


def test_sources_alone_switch_the_grade_figures_off():
    acc = _load("accuracy")
    g = acc.Scenario.alone("industrial", "ARW").sensor_grade()
    assert g.arw_deg_per_rt_h > 0
    assert g.scale_factor_ppm == g.cross_axis_ppm == g.turn_on_bias_deg_per_h == g.accel_bias_g == 0.0
    f = acc.Scenario.floor("industrial").sensor_grade()
    assert f.turn_on_bias_deg_per_h == f.scale_factor_ppm == f.cross_axis_ppm == f.accel_bias_g == 0.0
    assert f.arw_deg_per_rt_h > 0 and f.bias_instability_deg_per_h > 0 and f.accel_noise_g > 0
    assert "PDO quantisation" not in acc.Scenario.floor("industrial").on
