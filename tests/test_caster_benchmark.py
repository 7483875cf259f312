"""The caster benchmark's machine-readable output (issue 15): its shape and value ranges, not its figures."""

from __future__ import annotations

import importlib
import io
import json
import math
import sys
from contextlib import redirect_stdout
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
KEYS = {"quantity", "grade", "method", "frame", "swing_deg", "p50_deg", "p95_deg", "floor_p95_deg", "coverage_95",
        "trials", "rejected", "target_deg", "shipped"}


def test_json_rows_per_quantity_method_and_frame():
    if str(BENCH) not in sys.path:
        sys.path.insert(0, str(BENCH))
    caster = importlib.import_module("caster")  # the benchmarks directory is not a package
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert caster.main(["--json", "--trials", "2", "--grades", "navigation", "--swings", "10"]) == 0
    rows = json.loads(buf.getvalue())["rows"]  # exactly one JSON object
    assert rows and all(set(r) == KEYS for r in rows)
    assert {(r["quantity"], r["method"], r["frame"]) for r in rows} == {
        (q, m, f) for q in ("caster", "sai") for m in ("direct", "camber_change") for f in ("side faces", "paper")}
    for r in rows:
        assert r["grade"] == "navigation" and r["trials"] == 2 and r["swing_deg"] == 10.0 and r["target_deg"] == 0.05
        assert 0.0 <= r["p50_deg"] <= r["p95_deg"] < 1.0 and math.isfinite(r["floor_p95_deg"])
        assert 0.0 <= r["coverage_95"] <= 1.0 and r["rejected"] == 0
    assert sum(r["shipped"] for r in rows) == 2  # caster and SAI of the shipped method and frame
