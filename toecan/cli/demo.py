"""``toecan demo``: the whole job on simulated sensors — thin over ``toecan.demo.run_demo``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from toecan.cli.common import (
    EXIT_FAILURE,
    EXIT_OK,
    EXIT_STATUS_HELP,
    EXIT_USAGE,
    Interrupted,
    PipeGuard,
    StatusLine,
    UsageError,
    check_grade,
    load_spec,
    check_number,
    check_output_file,
    fail,
    interrupted,
    stop_on_signals,
)

__all__ = ["register", "run", "text_summary"]

EPILOG = """\
Four simulated wheel sensors with a known vehicle and the alignment master on
python-can's in-process virtual bus: calibrate all four sensors (z-axis,
Theorem 1 beside the estimator), zero them in the fixture, mount, runout,
measure; FL comes in 0.20 deg out of its toe specification and is adjusted live
(the technician turns its tie rod while its live toe moves into the green band,
the master's gyro drift estimate frozen meanwhile; --no-adjust skips it); a few
seconds of live readings, the report (before and after), and measured against truth.

IMU grade: --grade, else "navigation" (the best grade, where the demo measures
within 0.02 deg), with or without --vehicle: a vehicle file's "imu_grade" is the
sensor unit's for `toecan sim` and is not used here.

Reproducible: the same --seed, --grade and vehicle give the same truth, the
same sensor units (misalignment, scale factors, biases) and the same noise
sequence on every run. When the simulated technician acts and which samples a
capture or reading averages follow the wall clock (thread timing), so the
measured values can differ slightly between runs.

Progress: on a terminal the step and its progress are shown on stderr (with
--json nothing but the report goes to stdout).

examples:
  toecan demo
  toecan demo --json > report.json
  toecan demo --grade industrial --seed 3
  toecan demo --vehicle car.json --html report.html
  toecan demo --units mm --rim-diameter-mm 406.4
  toecan demo --web 8080 --live 60            # watch it in a browser at http://127.0.0.1:8080/
  toecan demo --web 8080 --operator web       # click it through: open the address with the token

""" + EXIT_STATUS_HELP


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "demo",
        help="the whole alignment job on simulated sensors (the main command)",
        description="Run the whole procedure on four simulated sensors and print the report against the truth.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the simulation (default 0; see Reproducible below)")
    p.add_argument("--grade", help=f"IMU grade (default {DEMO_GRADE_NAME}; see IMU grade below)")
    p.add_argument("--vehicle", type=Path, help="vehicle file (JSON) with the truth; default the demo vehicle")
    p.add_argument("--spec", default="demo", help="specification name or file for the report (default demo)")
    p.add_argument("--json", action="store_true", help="print only the report as one JSON object")
    p.add_argument("--html", type=Path, help="also write the report as an HTML page to this file (checked first)")
    p.add_argument("--live", type=float, default=3.0, help="seconds of live readings to show (default 3)")
    p.add_argument("--no-caster", action="store_true",
                   help="leave out the caster sweep (caster, SAI, included angle of the front wheels)")
    p.add_argument("--no-adjust", action="store_true",
                   help="the job on the vehicle as given: no front wheel out of spec, no live adjustment")
    p.add_argument("--units", choices=("deg", "dm", "mm"), default="deg",
                   help="units of the text and HTML report (mm needs --rim-diameter-mm)")
    p.add_argument("--rim-diameter-mm", type=float, metavar="D",
                   help="reference (rim) diameter D in mm for --units mm: toe in mm = D·tan(toe)")
    p.add_argument("--operator", choices=("sim", "web"), default="sim",
                   help="who acts as the technician: sim (default, unattended) or web: the page of --web (Start, "
                        "Done, Cancel; the simulated technician then moves the simulated sensors)")
    from toecan.cli.jobargs import add_job_arguments
    from toecan.cli.webargs import add_web_arguments

    add_job_arguments(p)
    add_web_arguments(p)
    p.set_defaults(func=run)


DEMO_GRADE_NAME = "navigation"  # toecan.demo.DEMO_GRADE, without importing the demo for --help
DEMO_ADJUST_WHEEL_NAME = "FL"  # toecan.demo.DEMO_ADJUST_WHEEL, likewise


def _fail(message: str, status: int = EXIT_USAGE) -> int:
    return fail("demo", message, status)


def _check(args: argparse.Namespace) -> tuple[Any, Any]:
    """Every argument and input file, before the run (``UsageError``); returns (spec, vehicle)."""
    from toecan.sim import Vehicle, VehicleFileError

    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    check_grade(args.grade)
    check_number(args.live, "--live", minimum=0, unit=" seconds")
    check_number(args.rim_diameter_mm, "--rim-diameter-mm", minimum=0, strict_minimum=True, unit=" mm")
    if args.units == "mm" and args.rim_diameter_mm is None:
        raise UsageError("--units mm needs --rim-diameter-mm D (the reference diameter; toe in mm = D·tan(toe))")
    if args.rim_diameter_mm is not None and args.units != "mm":
        raise UsageError("--rim-diameter-mm applies only with --units mm")
    check_output_file(args.html, "--html")
    from toecan.cli.webargs import check_web_arguments

    check_web_arguments(args)
    spec = load_spec(args.spec)
    vehicle = None
    if args.vehicle is not None:
        try:
            vehicle = Vehicle.from_json(args.vehicle)
        except VehicleFileError as exc:
            raise UsageError(str(exc)) from None
    return spec, vehicle


def run(args: argparse.Namespace) -> int:
    from toecan.demo import run_demo
    from toecan.master import MasterError

    from toecan.cli.jobargs import job_from_args

    try:
        spec, vehicle = _check(args)
        job = job_from_args(args)
    except (UsageError, ValueError) as exc:
        return _fail(str(exc))

    status = StatusLine()
    out = PipeGuard()  # `toecan demo | head -1`: stop the work, exit quietly

    def say(line: str) -> None:
        status.clear()
        out.print(line)

    def show(text: str, fraction: float | None) -> None:
        status.show(text, fraction)

    quiet = args.json
    from toecan.cli.webargs import linger, web_session_from_args

    try:
        web = web_session_from_args(args, spec, "demo", "toecan demo: live alignment")
    except Exception as exc:  # toecan.web.WebError (port in use), a missing web extra
        return _fail(f"--web: {exc}", EXIT_FAILURE)
    try:
        try:
            with stop_on_signals():
                result = run_demo(seed=args.seed, grade=args.grade, vehicle=vehicle, spec=spec,
                                  progress=None if quiet else say,
                                  live_s=(0.0 if quiet and web is None else args.live),
                                  status=show if status.enabled else None, job=job, caster=not args.no_caster,
                                  adjust=None if args.no_adjust else DEMO_ADJUST_WHEEL_NAME,
                                  operator=None if web is None else web.operator,
                                  before_procedure=None if web is None else (lambda m: web.wait_start()))
        except (KeyboardInterrupt, Interrupted):
            status.clear()
            return interrupted("demo", out)
        except MasterError as exc:
            status.clear()
            code = _fail(f"the procedure failed: {exc}", EXIT_FAILURE)
            if web is not None:
                web.fail(f"the procedure failed: {exc}")
                linger(web, args, "demo")
            return code
        status.clear()
        code = _print(args, result, out)
        if web is not None:
            web.finish(result.report)
            linger(web, args, "demo")
        return code
    finally:
        if web is not None:
            web.close()


def _print(args: argparse.Namespace, result: Any, out: PipeGuard) -> int:
    """The demo's output (and --html) once it ran; the exit status."""
    if out.closed:
        return EXIT_OK
    report_kw: dict[str, Any] = {"units": args.units}
    if args.units == "mm":
        report_kw["rim_diameter_mm"] = args.rim_diameter_mm
    if args.html is not None:
        try:
            args.html.write_text(result.report.to_html(**report_kw), encoding="utf-8")
        except OSError as exc:
            return _fail(f"cannot write {args.html}: {exc.strerror or exc}", EXIT_FAILURE)
    if args.json:
        print(json.dumps(result.to_dict(), ensure_ascii=False, allow_nan=False))
        return EXIT_OK
    print()
    print(text_summary(result, **report_kw), end="")
    return EXIT_OK


def text_summary(result: Any, units: str = "deg", colour: bool | None = None,
                 rim_diameter_mm: float | None = None) -> str:
    """The report, then measured − truth with the verdict against ±0.02° (what ``toecan demo`` prints)."""
    from toecan.demo import format_errors

    verdict = "yes" if result.within(0.02) else "NO"
    return "".join([
        result.report.to_text(units=units, rim_diameter_mm=rim_diameter_mm, colour=colour),
        "\n",
        format_errors(result.errors) + "\n",
        f"  largest |error|: toe {result.max_toe_error_deg:.4f}°, camber {result.max_camber_error_deg:.4f}° "
        f"— all within ±0.02°: {verdict}\n",
        _caster_line(result),
        f"  procedure {result.elapsed_s:.1f} s on the virtual bus; frames {result.stats['frames']}, "
        f"lost {result.stats['lost_frames']}, malformed {result.stats['malformed_frames']}, "
        f"unknown {result.stats['unknown_frames']}\n",
    ])


def _caster_line(result: Any) -> str:
    """Caster and SAI against the truth and the grade's target (empty without a sweep)."""
    if getattr(result, "steering", None) is None:
        return ""
    target = result.caster_target_deg
    judged = "" if target is None else \
        f" — within ±{target:g}°: {'yes' if result.max_caster_error_deg <= target else 'NO'}"
    return f"  caster sweep: largest |error| of caster and SAI {result.max_caster_error_deg:.4f}°{judged}\n"
