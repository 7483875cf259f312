"""Error budget: each error source switched on alone, per grade, against all of them together.

The same simulated procedure as ``benchmarks/accuracy.py`` (``run_trials``: the recommended 5-pose
z-axis calibration on a tilted platform, zeroing in the fixture, transfer, mount with clamp runout,
two-point runout, the drift fit with the grade's bias prior). A source "alone" is the grade with every
other figure set to zero (``dataclasses.replace`` on ``toecan.sim.grades.ImuGrade``), the Euler and
accelerometer PDOs unquantised, a level platform, no runout and the true housing z-axis, except for
the source named. The master is configured with the grade's datasheet figures in every row.

"z-axis error" alone: the frame comes from a twin sensor of the full grade calibrated as usual, and
an error-free sensor measures; the z-axis column of that row is the full calibration's error.

Share: a source's p95² over the sum of all sources' p95² (their variance share, independent sources
assumed); "all" is the full run, and "RSS" the root sum of squares of the single-source p95s (close
to "all" when the sources are independent and add). Sources the simulator does not model say so.

    python benchmarks/error_budget.py [--trials N] [--transfer S] [--grades a,b] [--camber gyro|accel]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from accuracy import (  # noqa: E402  (the benchmarks directory is not a package)
    CAMBER_METHODS,
    DEFAULT_CAMBER,
    GRADE_SOURCES,
    RECOMMENDED_MODE,
    Scenario,
    all_sources,
    grade_fields,
    pct,
    run_trials,
)

QUANTITIES = (("z-axis", None), ("toe", "toe"), ("total toe", "total"), ("camber", "camber"))


def budget(grade: str, trials: int, seed: int, transfer_s: float, camber: str) -> dict[str, dict[str, float] | None]:
    """p95 per quantity for each source alone and for all of them ("all"); None: not modelled."""
    out: dict[str, dict[str, float] | None] = {}
    for src in all_sources() + ("all",):
        if src in GRADE_SOURCES and not grade_fields(src):
            out[src] = None
            continue
        sc = Scenario.full(grade) if src == "all" else Scenario.alone(grade, src)
        tr = run_trials(sc, trials, seed, [transfer_s], camber_method=camber)
        row: dict[str, float] = {"z-axis": pct(np.array(tr.z_err), 95)}
        for name, what in QUANTITIES[1:]:
            e, _ = tr.arrays(what, transfer_s, RECOMMENDED_MODE)  # type: ignore[arg-type]
            row[name] = pct(e, 95)
        out[src] = row
    return out


def print_budget(grade: str, b: dict[str, dict[str, float] | None]) -> None:
    srcs = [s for s in b if s != "all"]
    total = {q: sum(b[s][q] ** 2 for s in srcs if b[s] is not None and (q != "z-axis" or s != "z-axis error"))
             for q, _ in QUANTITIES}
    print("| source | " + " | ".join(f"{q} p95 ° | share" for q, _ in QUANTITIES) + " |")
    print("|---|" + "---|---|" * len(QUANTITIES))
    for s in srcs:
        r = b[s]
        if r is None:
            print(f"| {s} | " + " | ".join("not modelled | —" for _ in QUANTITIES) + " |")
            continue
        cells = []
        for q, _ in QUANTITIES:
            if q == "z-axis" and s == "z-axis error":
                cells.append(f"({r[q]:.5f}) | —")  # the outcome, not a source of the z-axis error
                continue
            share = r[q] ** 2 / total[q] if total[q] > 0 else math.nan
            cells.append(f"{r[q]:.5f} | {share:.0%}")
        print(f"| {s} | " + " | ".join(cells) + " |")
    a = b["all"]
    assert a is not None
    print("| **all** | " + " | ".join(f"**{a[q]:.5f}** | " for q, _ in QUANTITIES) + " |")
    print("| RSS of the rows | " + " | ".join(f"{math.sqrt(total[q]):.5f} | " for q, _ in QUANTITIES) + " |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=100, help="vehicles (4 wheels each) per row (default 100)")
    ap.add_argument("--seed", type=int, default=20240601)
    ap.add_argument("--transfer", type=float, default=60.0, help="transfer time, s (default 60)")
    ap.add_argument("--grades", default="consumer,industrial,navigation")
    ap.add_argument("--camber", choices=CAMBER_METHODS, default=DEFAULT_CAMBER)
    ap.add_argument("--quick", action="store_true", help="10 trials per row")
    args = ap.parse_args(argv)
    trials = 10 if args.quick else args.trials
    if trials < 1:
        ap.error("trials must be ≥ 1")
    print("# toecan error budget")
    print(f"command: python benchmarks/error_budget.py {' '.join(sys.argv[1:] if argv is None else argv)}")
    print(f"seed {args.seed}; {trials} vehicles per row (z-axis: {4 * trials} calibrations); transfer "
          f"{args.transfer:g} s; drift fit + bias prior; camber from the {args.camber}")
    for g in [x for x in args.grades.split(",") if x]:
        t0 = time.perf_counter()
        print()
        print(f"## {g}")
        print()
        print_budget(g, budget(g, trials, args.seed, args.transfer, args.camber))
        print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
