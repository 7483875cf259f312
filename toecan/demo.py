"""The demo as an API: four simulated sensors, the master and the whole procedure on the virtual bus.

``run_demo()`` starts four simulated wheel sensors (``toecan.simnode``) with
a known vehicle on python-can's in-process ``virtual`` bus, an
``AlignmentMaster`` on a second bus object of the same channel, and lets a
``SimOperator`` play the technician through the whole procedure: calibrate
all four sensors, zero them in the fixture, mount, runout, measure, and the
caster sweep of the front wheels (brake lock, head lock, ±10° live-guided
turns: caster, SAI, included angle; ``caster=False`` leaves it out). It
returns the report (``measured`` against ``truth``, the steering results
beside the others) and the errors.

Chosen for speed (about 45 s of wall time, 75 s with the caster sweep): ``MasterConfig.quick()`` with
200-sample calibration captures (2 s: camber from gravity averages the
accelerometer there), a 2 s averaging window, a 1 s settle rule and a 5 s
fixture dwell, and short simulated motions (1 s turns, 1.5 s transfers, 2 s
mount and roll): the recommended procedure's short transfers (issue 10). The
master is given the grade's datasheet figures (ARW, turn-on bias, gyro scale
and cross-axis, accelerometer and Euler noise), so its σ cover what they
claim. The default IMU grade is the best one ("navigation"), where every toe,
total toe and camber comes out within 0.02° of the truth; noisier grades show
what they cost.

Live adjustment (issue 15): the car comes in with one front wheel out of
specification. The demo sets FL's toe ``DEMO_MISADJUST_DEG`` (+0.20°) off
the vehicle's before the job (a tie rod out of place; with the demo
vehicle and spec FL is 0.23° against the thrust line, the band 0.05° ±
0.10°), measures, then runs the master's ``adjust_toe`` step: the
technician is prompted to turn FL's tie rod until the live toe is in the
green band (the spec's band for FL), the simulated technician turns it at
6°/min, the live value moves into the band (a progress line every 0.5 s),
and the final reading is measured after the wheel came to rest. The report
has the job before (``before``) and after the adjustment (``measured``), the
truth after it (read back from the simulator, 0x5F08: the wheel turns about
its steering axis, so with caster its camber moves a little too), and
``demo.adjust`` the adjustment's figures. ``adjust=None`` (``toecan demo --no-adjust``)
runs the job on the vehicle as given, without the adjustment.

The truth is the vehicle's (toe against the geometric centreline, camber);
toecan takes the runway as the centreline, so a vehicle file with a
``vehicle_yaw_deg`` shifts the measured individual toe by that yaw (total
toe, thrust-line toe and camber do not move).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from toecan.alignment import AXLES, WHEELS, AlignmentResult, Quantity, truth_result
from toecan.report import AlignmentReport
from toecan.spec import VehicleSpec
from toecan.steeringresult import FRONT_WHEELS, SteeringResult

__all__ = ["DEMO_GRADE", "DEMO_ADJUST_WHEEL", "DEMO_MISADJUST_DEG", "demo_grade", "adjust_band", "DemoResult", "run_demo",
           "errors_deg", "format_errors", "format_live_row", "LIVE_HEADER", "CASTER_TARGET_DEG", "steering_truth",
           "steering_errors_deg"]

#: The best IMU grade of ``toecan.sim.GRADES``: the demo's default.
DEMO_GRADE = "navigation"
#: The demo's wheel out of specification, adjusted live, and how far (deg of toe, toe-in +) it starts off
#: the vehicle's value.
DEMO_ADJUST_WHEEL = "FL"
DEMO_MISADJUST_DEG = 0.20
#: How fast the demo's simulated technician turns the tie rod (deg of toe per minute).
DEMO_ADJUST_DEG_PER_MIN = 6.0

_channels = itertools.count(1)

#: The issue's caster and SAI targets per IMU grade (|measured − truth|, degrees); grades not listed: none.
CASTER_TARGET_DEG: Mapping[str, float] = {"navigation": 0.05, "industrial": 0.10}


#: The master's bus counters a report carries under ``meta.bus`` (``toecan demo`` and ``toecan master`` alike).
BUS_COUNTERS = ("frames", "sample_sets", "lost_frames", "malformed_frames", "unknown_frames", "unknown_ids",
                "malformed_ids", "foreign_syncs")


def _sig2(x: float) -> float:
    """Two significant digits (a 1σ or a small difference carries no more)."""
    from toecan.alignment import significant_decimals

    return round(x, significant_decimals(x, 2, 0, 12))


def demo_grade(grade: str | None, vehicle: Any = None) -> str:
    """The demo's IMU grade: ``grade``, else ``DEMO_GRADE`` whatever the vehicle (its imu_grade is ``toecan sim``'s)."""
    return grade or DEMO_GRADE


def adjust_band(spec: VehicleSpec | None, wheel: str) -> tuple[float, float] | None:
    """The green band (middle, half-width, deg) the spec gives ``wheel``'s toe (front: against the thrust
    line, rear: the centreline); None when it gives none (no live adjustment then)."""
    if spec is None:
        return None
    limit = spec.limits.get(("toe_thrust_deg", wheel))
    if limit is None:
        return None
    if limit.nominal_deg is not None and limit.tolerance_deg is not None:
        return float(limit.nominal_deg), float(limit.tolerance_deg)
    if limit.min_deg is not None and limit.max_deg is not None and limit.max_deg > limit.min_deg:
        return (limit.min_deg + limit.max_deg) / 2.0, (limit.max_deg - limit.min_deg) / 2.0
    return None


def errors_deg(measured: AlignmentResult, truth: AlignmentResult) -> dict[str, Any]:
    """measured − truth (degrees) for toe, camber (per wheel), total toe (per axle), thrust angle; None if invalid."""

    def diff(a: float, b: float) -> float | None:
        d = a - b
        return None if math.isnan(d) else d

    return {
        "toe_deg": {w: diff(measured.toe_deg[w], truth.toe_deg[w]) for w in WHEELS},
        "camber_deg": {w: diff(measured.camber_deg[w], truth.camber_deg[w]) for w in WHEELS},
        "total_toe_deg": {a: diff(measured.total_toe_deg[a], truth.total_toe_deg[a]) for a in AXLES},
        "thrust_angle_deg": diff(measured.thrust_angle_deg, truth.thrust_angle_deg),
    }


def steering_truth(vehicle: Any, sweep_deg: float = 10.0, toot_deg: float = 20.0) -> SteeringResult:
    """The simulated vehicle's caster, SAI, included angle (SAI + camber) and toe-out on turns, σ 0.

    Caster and SAI as toecan reports them: against the thrust line (``Vehicle.steering_truth``; the
    vehicle file gives them against the body). Toe-out on turns is the outer wheel at ``toot_deg − toe_out_on_turns_deg`` (the sim's Ackermann
    relation is fitted to that pair), given only when the sweep reaches ``toot_deg``.
    """
    def q(x: float) -> Quantity:
        return Quantity(float(x), 0.0, True)

    axes = {w: vehicle.steering_truth(w) for w in FRONT_WHEELS}
    caster = {w: q(axes[w][0]) for w in FRONT_WHEELS}
    sai = {w: q(axes[w][1]) for w in FRONT_WHEELS}
    camber = {w: q(vehicle.camber_deg[w]) for w in FRONT_WHEELS}
    toot: dict[str, Quantity] = {}
    if sweep_deg >= toot_deg:
        gap = float(getattr(vehicle, "toe_out_on_turns_deg", 0.0) or 0.0)
        toot = {"left": q(toot_deg - gap), "right": q(toot_deg - gap)}
    return SteeringResult.from_wheels(caster, sai, camber, toe_out_on_turns=toot,
                                      toot_inner_deg=toot_deg if toot else math.nan, sweep_deg=sweep_deg)


def steering_errors_deg(measured: SteeringResult, truth: SteeringResult) -> dict[str, Any]:
    """measured − truth (degrees) of caster, SAI and included angle per front wheel; None if invalid."""
    out: dict[str, Any] = {}
    for name in ("caster_deg", "sai_deg", "included_angle_deg"):
        out[name] = {}
        for w in FRONT_WHEELS:
            m, t = measured.quantity(name, w), truth.quantity(name, w)
            out[name][w] = m.value_deg - t.value_deg if m.valid and t.valid else None
    return out


def _max_abs(values: Any) -> float:
    if isinstance(values, Mapping):
        vs = [_max_abs(v) for v in values.values()]
        return max(vs) if vs else 0.0
    return math.inf if values is None else abs(float(values))


@dataclass(frozen=True)
class DemoResult:
    """What the demo produced: the report, the errors, and how it went."""

    report: AlignmentReport
    measured: AlignmentResult
    truth: AlignmentResult
    errors: Mapping[str, Any]
    grade: str
    seed: int
    elapsed_s: float
    timings_s: Mapping[str, float]
    stats: Mapping[str, Any]
    calibrations: Mapping[str, Any]
    steering: SteeringResult | None = None
    steering_truth: SteeringResult | None = None
    caster_sweep: Mapping[str, Any] | None = None
    adjust: Mapping[str, Any] | None = None  # the live adjustment's figures (``demo.adjust`` in the JSON)

    @property
    def max_caster_error_deg(self) -> float:
        """Largest |error| of caster and SAI (degrees; inf if any is invalid, NaN without a sweep)."""
        if "caster_deg" not in self.errors:
            return math.nan
        return max(_max_abs(self.errors["caster_deg"]), _max_abs(self.errors["sai_deg"]))

    @property
    def caster_target_deg(self) -> float | None:
        """The issue's target for caster and SAI at this grade (None: no target for it)."""
        return CASTER_TARGET_DEG.get(self.grade)

    @property
    def max_toe_error_deg(self) -> float:
        """Largest |error| of individual and total toe (degrees; inf if any is invalid)."""
        return max(_max_abs(self.errors["toe_deg"]), _max_abs(self.errors["total_toe_deg"]))

    @property
    def max_camber_error_deg(self) -> float:
        return _max_abs(self.errors["camber_deg"])

    def within(self, tolerance_deg: float = 0.02) -> bool:
        """Every toe, total toe and camber within ``tolerance_deg`` of the truth."""
        return self.max_toe_error_deg <= tolerance_deg and self.max_camber_error_deg <= tolerance_deg

    def to_dict(self) -> dict[str, Any]:
        """The report's JSON object (``measured``, ``truth``, …) plus ``errors`` and ``demo``."""
        d = self.report.to_dict()
        d["errors"] = _rounded_errors(self.errors)
        d["demo"] = {
            "grade": self.grade,
            "seed": self.seed,
            "elapsed_s": round(self.elapsed_s, 2),
            "timings_s": {k: round(v, 2) for k, v in self.timings_s.items()},
            "max_toe_error_deg": _json_error(self.max_toe_error_deg),
            "max_camber_error_deg": _json_error(self.max_camber_error_deg),
            "within_0_02_deg": self.within(0.02),
            "bus": dict(self.stats),
            "calibrations": {w: _rounded_calibration(c) for w, c in self.calibrations.items()},
            "adjust": None if self.adjust is None else dict(self.adjust),
        }
        if self.steering is not None:
            target = self.caster_target_deg
            d["demo"]["max_caster_error_deg"] = _json_error(self.max_caster_error_deg)
            d["demo"]["caster_target_deg"] = target
            d["demo"]["caster_within_target"] = None if target is None else self.max_caster_error_deg <= target
            d["demo"]["caster_sweep"] = dict(self.caster_sweep or {})
        return d


def _json_error(x: float) -> float | None:
    """An error in degrees for the JSON: 1e-5° like the report's angles; None for inf (an invalid value)."""
    from toecan.report import VALUE_DECIMALS_JSON

    return None if not math.isfinite(x) else round(x, VALUE_DECIMALS_JSON)


def _rounded_calibration(cal: Any) -> Any:
    """A calibration's JSON as the sensor keeps it: axes as REAL32 carries them (7 decimals of a unit
    vector), 1σ-like angles (σ, residuals, Theorem 1 difference, tilt) to two significant digits, turns to 1e-5°."""
    if not isinstance(cal, Mapping):
        return cal
    out: dict[str, Any] = {}
    for k, v in cal.items():
        if k in ("k", "x_axis", "theorem1_k") and isinstance(v, (list, tuple)):
            out[k] = [round(float(x), 7) for x in v]
        elif k in ("sigma_deg", "residual_deg", "theorem1_vs_estimate_deg", "platform_tilt_deg") and \
                isinstance(v, float):
            out[k] = _sig2(v)
        elif k in ("turn_angles_deg", "pose_residuals_deg") and isinstance(v, (list, tuple)):
            out[k] = [_json_error(float(x)) for x in v]
        else:
            out[k] = v
    return out


def _rounded_errors(errors: Any) -> Any:
    if isinstance(errors, Mapping):
        return {k: _rounded_errors(v) for k, v in errors.items()}
    return errors if errors is None else _json_error(float(errors))


LIVE_HEADER = ("  t[s]  " + "  ".join(f"toe {w:2s}" for w in WHEELS) + "  tot F   tot R   thrust  "
               + "  ".join(f"cam {w:2s}" for w in WHEELS) + "  valid")


def format_live_row(t_s: float, result: AlignmentResult, wheels_valid: str) -> str:
    """One line of the live table (degrees, 4 decimals; '  —   ' where invalid)."""

    def f(x: float) -> str:
        return "   —   " if math.isnan(x) else f"{x:+.4f}"

    cells = [f(result.toe_deg[w]) for w in WHEELS]
    cells += [f(result.total_toe_deg["front"]), f(result.total_toe_deg["rear"]), f(result.thrust_angle_deg)]
    cells += [f(result.camber_deg[w]) for w in WHEELS]
    return f"{t_s:6.1f}  " + " ".join(cells) + f"  {wheels_valid}"


def format_errors(errors: Mapping[str, Any]) -> str:
    """measured − truth as a small table."""

    def f(x: float | None) -> str:
        return "invalid" if x is None else f"{x:+.4f}"

    lines = ["measured − truth (degrees):"]
    lines.append("  toe         " + "  ".join(f"{w} {f(errors['toe_deg'][w])}" for w in WHEELS))
    lines.append("  camber      " + "  ".join(f"{w} {f(errors['camber_deg'][w])}" for w in WHEELS))
    lines.append("  total toe   " + "  ".join(f"{a} {f(errors['total_toe_deg'][a])}" for a in AXLES))
    lines.append(f"  thrust      {f(errors['thrust_angle_deg'])}")
    for name, label in (("caster_deg", "caster     "), ("sai_deg", "SAI        "), ("included_angle_deg", "incl. angle")):
        if name in errors:
            lines.append(f"  {label} " + "  ".join(f"{w} {f(errors[name][w])}" for w in FRONT_WHEELS))
    return "\n".join(lines)


def run_demo(
    seed: int = 0,
    grade: str | None = None,
    vehicle: Any = None,
    *,
    config: Any = None,
    spec: VehicleSpec | str | None = "demo",
    progress: Callable[[str], None] | None = None,
    live_s: float = 3.0,
    live: Callable[[float, Any], None] | None = None,
    channel: str | None = None,
    state_dir: str | os.PathLike[str] | None = None,
    motion_s: Mapping[str, float] | None = None,
    job: Any = None,
    status: Callable[[str, float | None], None] | None = None,
    caster: bool = True,
    adjust: str | None = DEMO_ADJUST_WHEEL,
    operator: Callable[[Any, Any], Any] | None = None,
    before_procedure: Callable[[Any], None] | None = None,
) -> DemoResult:
    """Run the whole demo and return its result (see the module docstring).

    ``grade``: IMU grade (default ``DEMO_GRADE``, with any vehicle: a vehicle
    file's ``imu_grade`` is for ``toecan sim``). ``vehicle``: a
    ``toecan.sim.Vehicle``, a vehicle file path or dict (default: the demo
    vehicle). ``config``: a ``MasterConfig`` (default ``MasterConfig.quick()`` with the
    grade's datasheet figures, as an integrator would configure, and 2 s captures and window).
    ``progress(line)`` receives progress lines; ``live(t_s, reading)`` every
    live reading during the ``live_s`` seconds of live display after the
    measurement. ``motion_s``: durations of the simulated technician's
    motions (keys turn, transfer, mount, roll). ``job``: the report's vehicle
    and job (``toecan.report.Job`` or its dict). ``status(text, fraction)``
    receives the current step and its progress (``fraction`` 0..1 where the
    length is known, else None) for a progress display. ``caster``: run the
    caster sweep after the measurement (the master's ``CasterPlan``).
    ``adjust``: the wheel that comes in ``DEMO_MISADJUST_DEG`` out and is
    adjusted live into the spec's band (module docstring); None: no adjustment.
    ``operator(master, sim_technician)``: the technician to use instead of the simulated one
    (``toecan.web``'s page, which hands each instruction to the simulated technician once Done
    is pressed); ``before_procedure(master)`` is called once the sensors run (the page's Start).

    Reproducible: the simulated truth, the sensor units and their noise are
    a function of ``seed``, ``grade`` and the vehicle alone (``toecan.sim``);
    thread timing may only move the sample a capture or reading starts at.
    """
    import can

    from toecan.master import (AlignmentMaster, CalibrationPlan, CasterPlan, EventKind, MasterConfig, MasterEvent,
                               SimOperator)
    from toecan.sim import GRADES, Vehicle
    from toecan.simnode import SimulatedSensors

    t_start = time.monotonic()
    say = progress or (lambda line: None)
    # the demo's grade is its own (the best one, which meets the 0.02° bar) unless asked for: a vehicle file's
    # imu_grade describes the sensor units `toecan sim` simulates, so `toecan demo` and `toecan demo --vehicle
    # toecan/vehicles/demo.json` (imu_grade industrial) run the same
    veh = Vehicle.demo() if vehicle is None else (vehicle if isinstance(vehicle, Vehicle) else Vehicle.from_json(vehicle))
    chosen = demo_grade(grade, veh)
    if chosen not in GRADES:
        raise ValueError(f"unknown IMU grade {chosen!r}; known grades: {', '.join(sorted(GRADES))}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if config is not None:
        cfg = config
    else:  # the integrator knows its sensors' datasheet: ARW, turn-on bias, gyro scale/cross-axis, noise
        g = GRADES[chosen]
        cfg = MasterConfig.quick(arw_deg_per_rt_h=g.arw_deg_per_rt_h, bias_prior_deg_per_h=g.turn_on_bias_deg_per_h,
                                 gyro_scale_ppm=g.scale_factor_ppm, gyro_cross_axis_ppm=g.cross_axis_ppm,
                                 accel_noise_g=g.accel_noise_g, euler_noise_deg=g.euler_noise_deg,
                                 accel_scale_ppm=g.accel_scale_ppm, accel_cross_axis_ppm=g.accel_cross_axis_ppm,
                                 # 2 s per pose and a 2 s window: camber from gravity averages the accelerometer
                                 calibration=CalibrationPlan(samples_per_capture=200), window_s=2.0,
                                 # the simulated sensors share this process: when a loaded machine stalls it,
                                 # their heartbeats stall with it (up to ~1 s on a loaded 2-core machine) while
                                 # other frames move bus time on; 10 periods, so only a stopped sensor is lost;
                                 # and their SDO answers come late then, not never: 5 s per attempt
                                 lost_after_periods=10.0, sdo_timeout_s=5.0,
                                 # the housing x-axis about k as the z-axis calibration leaves it: the gyro's
                                 # yaw misalignment (the grade's 1σ), which caster's σ must own
                                 caster=CasterPlan(frame_yaw_sigma_deg=g.misalignment_deg,
                                                   accel_scale_ppm=g.accel_scale_ppm,
                                                   accel_cross_axis_ppm=g.accel_cross_axis_ppm))
    vspec = VehicleSpec.load(spec) if isinstance(spec, str) else spec
    if adjust is not None and adjust not in WHEELS:
        raise ValueError(f"adjust must be one of {', '.join(WHEELS)} or None, got {adjust!r}")
    band = adjust_band(vspec, adjust) if adjust is not None else None
    mounted = veh  # the vehicle as it comes in: the adjusted wheel's tie rod out of place
    if band is not None and adjust is not None:
        toe = dict(veh.toe_deg)
        toe[adjust] += DEMO_MISADJUST_DEG
        mounted = dataclasses.replace(veh, toe_deg=toe)
    ch = channel or f"toecan-demo-{os.getpid()}-{next(_channels)}"
    motions = {"turn": 1.0, "transfer": 1.5, "mount": 2.0, "roll": 2.0, **(motion_s or {})}

    def clock() -> str:
        return f"[{time.monotonic() - t_start:5.1f} s]"

    show = status or (lambda text, fraction: None)

    def on_event(ev: MasterEvent) -> None:
        if ev.kind is EventKind.STEP_STARTED:
            show(f"step: {ev.message}", None)
        elif ev.kind is EventKind.PROMPT:
            show(f"technician: {ev.message}", None)
        elif ev.kind is EventKind.PROGRESS:
            fraction = ev.data.get("fraction")
            show(ev.message, None if fraction is None else float(fraction))
        first_progress = ev.kind is EventKind.PROGRESS and ev.data.get("fraction") is None  # not the bar's updates
        if first_progress or ev.kind in (
                EventKind.STEP_STARTED, EventKind.STEP_DONE, EventKind.STEP_FAILED, EventKind.PROMPT,
                EventKind.CALIBRATION_STORED, EventKind.NODE_CONFIGURED, EventKind.NODE_LOST,
                EventKind.NODE_RETURNED, EventKind.WARNING, EventKind.EMCY):
            who = f"{ev.wheel} " if ev.wheel else ""
            prefix = {EventKind.PROMPT: "technician: ", EventKind.STEP_STARTED: "step: "}.get(ev.kind, "")
            say(f"{clock()} {prefix}{who}{ev.message}")

    tmp = None
    sensor_bus = None
    if state_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="toecan-demo-")
        state = Path(tmp.name)
    else:
        state = Path(state_dir)
    try:  # from here on the temporary directory is removed whatever happens (SIGTERM raises in the CLI)
        say(f"toecan demo: 4 simulated wheel sensors (IMU grade {chosen}, seed {seed}, vehicle {veh.name!r}) "
            f"and the master on python-can's virtual bus {ch!r}")
        sensor_bus = can.Bus(interface="virtual", channel=ch)
        with SimulatedSensors(sensor_bus, vehicle=mounted, grade=chosen, seed=seed, state_dir=state):
            master = AlignmentMaster.open("virtual", ch, config=cfg)
            try:
                sim = SimOperator(master, turn_s=motions["turn"], transfer_s=motions["transfer"],
                                  mount_s=motions["mount"], roll_s=motions["roll"], retries=2,
                                  adjust_deg_per_min=DEMO_ADJUST_DEG_PER_MIN)
                master.operator = sim if operator is None else operator(master, sim)
                master.on_event(on_event)
                master.start()
                if before_procedure is not None:
                    before_procedure(master)
                proc = master.run_procedure(calibrate=True, caster=caster)
                adjusted = None
                adjust_s = 0.0
                if band is not None and adjust is not None:
                    t_adjust = time.monotonic()
                    adjusted = _adjust_live(master, adjust, band, say, clock)
                    adjust_s = time.monotonic() - t_adjust
                if live_s > 0:
                    say(f"{clock()} live readings for {live_s:g} s (degrees):")
                    say(LIVE_HEADER)
                    end = time.monotonic() + live_s
                    last = 0.0
                    with master.readings() as it:
                        while time.monotonic() < end:
                            try:
                                r = it.get(timeout_s=max(end - time.monotonic(), 0.01))
                            except (TimeoutError, StopIteration):
                                break
                            if live is not None:
                                live(time.monotonic() - t_start, r)
                            show("live readings", 1.0 - max(end - time.monotonic(), 0.0) / live_s)
                            if time.monotonic() - last >= 0.5:
                                last = time.monotonic()
                                flags = "".join(w[0] + w[1].lower() if lw.valid else "--"
                                                for w, lw in r.wheels.items())
                                say(format_live_row(time.monotonic() - t_start, r.result, flags))
                stats = master.stats().to_dict()
            finally:
                master.close()
    finally:
        try:
            if sensor_bus is not None:
                sensor_bus.shutdown()
        finally:
            if tmp is not None:
                tmp.cleanup()
    toe_truth = dict(mounted.toe_deg)
    camber_truth = dict(mounted.camber_deg)
    adjust_info: dict[str, Any] | None = None
    before: AlignmentResult | None = None
    after = proc.result
    if adjusted is not None and adjust is not None:
        res, (truth_after, camber_after), live_toe = adjusted
        toe_truth[adjust] = truth_after
        camber_truth[adjust] = camber_after
        before, after = res.before, res.after
        adjust_info = {
            "wheel": adjust,
            "band_deg": {"target": band[0], "tolerance": band[1]} if band is not None else None,
            "asked_deg": _json_error(res.asked_deg),
            "toe_before_deg": _json_error(res.toe_before_deg),
            "toe_after_deg": _json_error(res.toe_after_deg),
            "truth_toe_before_deg": _json_error(mounted.toe_deg[adjust]),
            "truth_toe_after_deg": _json_error(truth_after),
            "truth_camber_before_deg": _json_error(mounted.camber_deg[adjust]),
            "truth_camber_after_deg": _json_error(camber_after),
            "in_band": res.in_band,
            "live_toe_deg": [_json_error(x) for x in live_toe],  # the live value every 0.5 s while adjusting
            "rate_deg_per_min": DEMO_ADJUST_DEG_PER_MIN,
        }
    truth = truth_result(toe_truth, camber_truth)
    cals = {w: c.to_dict() for w, c in proc.calibrations.items()}
    meta = {
        "source": "toecan demo (simulated sensors on the virtual bus)",
        "vehicle": veh.name,
        "imu_grade": chosen,
        "seed": seed,
        "runout_compensated": bool(proc.runout),
        "z_axis_sigma_deg": {w: _sig2(c.sigma_deg) for w, c in proc.calibrations.items()},
        "theorem1_vs_estimate_deg": {w: (None if c.theorem1_vs_estimate_deg is None
                                         else _sig2(c.theorem1_vs_estimate_deg))
                                     for w, c in proc.calibrations.items()},
        # the bus counters where toecan master puts them (meta.bus, meta.sync_mode)
        "sync_mode": stats["sync_mode"],
        "bus": {k: stats[k] for k in BUS_COUNTERS},
    }
    sweep = proc.caster
    s_truth = steering_truth(veh, sweep.plan.sweep_deg, sweep.plan.toot_deg) if sweep is not None else None
    report = AlignmentReport(after=after, before=before, spec=vspec, truth=truth, meta=meta, job=job,
                             steering=sweep.steering if sweep is not None else None, steering_truth=s_truth)
    errs = errors_deg(after, truth)
    if sweep is not None and s_truth is not None:
        errs.update(steering_errors_deg(sweep.steering, s_truth))
    keep = {k: stats[k] for k in ("frames", "sample_sets", "lost_frames", "malformed_frames", "unknown_frames",
                                  "sync_mode")}
    timings = dict(proc.timings_s)
    if adjusted is not None:
        timings["adjust"] = adjust_s
    return DemoResult(report, after, truth, errs, chosen, seed, time.monotonic() - t_start,
                      timings, keep, cals, steering=sweep.steering if sweep is not None else None,
                      steering_truth=s_truth, caster_sweep=sweep.to_dict() if sweep is not None else None,
                      adjust=adjust_info)


def _adjust_live(master: Any, wheel: str, band: tuple[float, float], say: Callable[[str], None],
                 clock: Callable[[], str]) -> tuple[Any, tuple[float, float], list[float]]:
    """The master's live adjustment of ``wheel`` into ``band``, its live toe shown every 0.5 s; returns the
    ``AdjustResult``, the true toe and camber after it (the simulator's 0x5F08: a front wheel's camber
    moves with its toe by caster) and the live toe values shown."""
    from toecan.protocol import LiveAdjustSub, SimObject

    target, tol = band
    shown: list[float] = []
    last = [-math.inf]

    def on_reading(r: Any) -> None:
        lw = r.wheels[wheel]
        now = time.monotonic()
        if lw.adjusting and lw.valid and now - last[0] >= 0.5:
            last[0] = now
            toe = float(r.result.toe_thrust_deg[wheel])
            shown.append(toe)
            where = "in the green band" if abs(toe - target) <= tol else "out of the band"
            say(f"{clock()}   live toe {wheel} {toe:+.4f}° (band {target - tol:+.2f}° … {target + tol:+.2f}°): {where}")

    remove = master.on_reading(on_reading)
    try:
        res = master.adjust_toe(wheel, target, tol)
    finally:
        remove()
    truth = (float(master.sdo_read(wheel, SimObject.LIVE_ADJUST, LiveAdjustSub.TRUE_TOE, "f")),
             float(master.sdo_read(wheel, SimObject.LIVE_ADJUST, LiveAdjustSub.TRUE_CAMBER, "f")))
    say(f"{clock()} {wheel} adjusted: toe {res.toe_before_deg:+.4f}° → {res.toe_after_deg:+.4f}° "
        f"({'in' if res.in_band else 'NOT in'} {target:+.2f}° ± {tol:.2f}°)")
    return res, truth, shown
