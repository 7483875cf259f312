"""``toecan demo``: the whole job on simulated sensors — thin over ``toecan.demo.run_demo``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

__all__ = ["register", "run", "text_summary"]

EPILOG = """\
Four simulated wheel sensors with a known vehicle and the alignment master on
python-can's in-process virtual bus: calibrate all four sensors (z-axis,
Theorem 1 beside the estimator), zero them in the fixture, mount, runout,
measure, a few seconds of live readings, the report, and measured against truth.

examples:
  toecan demo
  toecan demo --json > report.json
  toecan demo --grade industrial --seed 3
  toecan demo --vehicle car.json --html report.html
"""


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "demo",
        help="the whole alignment job on simulated sensors (the main command)",
        description="Run the whole procedure on four simulated sensors and print the report against the truth.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the simulation (default 0)")
    p.add_argument("--grade", help="IMU grade (default: the vehicle file's imu_grade, else navigation, the best)")
    p.add_argument("--vehicle", type=Path, help="vehicle file (JSON) with the truth; default the demo vehicle")
    p.add_argument("--spec", default="demo", help="specification name or file for the report (default demo)")
    p.add_argument("--json", action="store_true", help="print only the report as one JSON object")
    p.add_argument("--html", type=Path, help="also write the report as an HTML page to this file")
    p.add_argument("--live", type=float, default=3.0, help="seconds of live readings to show (default 3)")
    p.add_argument("--units", choices=("deg", "dm", "mm"), default="deg", help="units of the text report")
    from toecan.cli.jobargs import add_job_arguments

    add_job_arguments(p)
    p.set_defaults(func=run)


def _fail(message: str, status: int = 2) -> int:
    print(f"toecan demo: error: {message}", file=sys.stderr, flush=True)
    return status


def run(args: argparse.Namespace) -> int:
    from toecan.demo import run_demo
    from toecan.master import MasterError
    from toecan.sim import GRADES, VehicleFileError
    from toecan.spec import SpecError, VehicleSpec

    if args.seed < 0:
        return _fail(f"--seed must be >= 0, got {args.seed}")
    if args.grade is not None and args.grade not in GRADES:
        return _fail(f"unknown IMU grade {args.grade!r}; known grades: {', '.join(sorted(GRADES))}")
    if args.live < 0:
        return _fail(f"--live must be >= 0 seconds, got {args.live}")
    from toecan.cli.jobargs import job_from_args

    try:
        job = job_from_args(args)
    except ValueError as exc:
        return _fail(str(exc))
    try:
        spec = VehicleSpec.load(args.spec)
    except (SpecError, OSError) as exc:
        return _fail(str(exc))
    vehicle: Any = None
    if args.vehicle is not None:
        from toecan.sim import Vehicle

        try:
            vehicle = Vehicle.from_json(args.vehicle)
        except VehicleFileError as exc:
            return _fail(str(exc))

    def say(line: str) -> None:
        print(line, flush=True)

    quiet = args.json
    try:
        result = run_demo(seed=args.seed, grade=args.grade, vehicle=vehicle, spec=spec,
                          progress=None if quiet else say, live_s=0.0 if quiet else args.live, job=job)
    except MasterError as exc:
        return _fail(f"the procedure failed: {exc}", 1)
    if args.html is not None:
        try:
            args.html.write_text(result.report.to_html(units=args.units), encoding="utf-8")
        except OSError as exc:
            return _fail(f"cannot write {args.html}: {exc}")
    if args.json:
        print(json.dumps(result.to_dict(), ensure_ascii=False, allow_nan=False))
        return 0
    print()
    print(text_summary(result, units=args.units), end="")
    return 0


def text_summary(result: Any, units: str = "deg", colour: bool | None = None) -> str:
    """The report, then measured − truth with the verdict against ±0.02° (what ``toecan demo`` prints)."""
    from toecan.demo import format_errors

    verdict = "yes" if result.within(0.02) else "NO"
    return "".join([
        result.report.to_text(units=units, colour=colour),
        "\n",
        format_errors(result.errors) + "\n",
        f"  largest |error|: toe {result.max_toe_error_deg:.4f}°, camber {result.max_camber_error_deg:.4f}° "
        f"— all within ±0.02°: {verdict}\n",
        f"  procedure {result.elapsed_s:.1f} s on the virtual bus; frames {result.stats['frames']}, "
        f"lost {result.stats['lost_frames']}, malformed {result.stats['malformed_frames']}, "
        f"unknown {result.stats['unknown_frames']}\n",
    ])
