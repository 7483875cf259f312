"""The job ``toecan master`` runs, as an API: open the bus, the procedure, live readings, the report.

``run_master`` is to ``toecan master`` what ``toecan.demo.run_demo`` is to
``toecan demo``: everything but the argument checks and the printing. It opens
the master on any python-can bus, runs it as its own CANopen device (node
0x10, ``toecan.master.device``: result PDOs and the procedure objects of
``eds/toe_master.eds``) for the whole run, runs the procedure, optionally
hands live readings to a callback, and returns the report. Before it ends it
waits for a result set flagged "measuring" to go out and reports that set's
reading, so the report and the last result frames on the bus agree.

What happens along the way reaches the caller through callbacks
(``on_event``, ``on_live``), so a command line, a GUI or a test can show it
its own way; nothing here prints.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import IO, TYPE_CHECKING, Any

from toecan.alignment import AlignmentResult
from toecan.master.errors import MasterError, NotCalibratedError

if TYPE_CHECKING:
    from toecan.master import (AlignmentMaster, CasterPlan, LiveReading, MasterConfig, MasterEvent, Operator,
                               ProcedureResult)
    from toecan.report import AlignmentReport, Job
    from toecan.spec import VehicleSpec

__all__ = ["run_master", "run_service", "MasterRun", "BusOpenError", "CalibrationMissing", "BUS_COUNTERS"]

#: The bus counters a report's ``meta.bus`` carries (``AlignmentMaster.stats()`` has more).
BUS_COUNTERS = ("frames", "sample_sets", "lost_frames", "malformed_frames", "unknown_frames", "unknown_ids",
                "malformed_ids", "foreign_syncs")


class BusOpenError(MasterError):
    """The CAN bus could not be opened (unknown channel, missing driver, …): nothing was sent."""


class CalibrationMissing(NotCalibratedError):
    """``calibrate=False`` was asked for, but these wheels hold no stored calibration (checked before the procedure)."""

    def __init__(self, wheels: tuple[str, ...]) -> None:
        super().__init__(f"{', '.join(wheels)} hold no calibration")
        self.wheels = wheels


@dataclass(frozen=True)
class MasterRun:
    """What ``run_master`` produced: the report and where its numbers came from."""

    report: AlignmentReport
    #: the procedure's own result (calibrations, zero, runout, the measured result)
    procedure: ProcedureResult
    #: the simulated sensors' truth (0x5F01), when read
    truth: AlignmentResult | None
    #: ``AlignmentMaster.stats().to_dict()`` at the end
    stats: Mapping[str, Any]
    #: the result set counter (0x2004) of the published set the report shows, or None
    bus_result_counter: int | None

    @property
    def result(self) -> AlignmentResult:
        """The measured result the report shows (the last published set's, else the procedure's)."""
        return self.report.after

    def to_dict(self) -> dict[str, Any]:
        return self.report.to_dict()


def sim_truth(master: AlignmentMaster) -> AlignmentResult | None:
    """The truth the simulated sensors were given (0x5F01 sub2 toe, sub3 camber), or None if unreadable."""
    from toecan.alignment import WHEELS, truth_result
    from toecan.protocol import SimObject, WheelTruthSub

    try:
        toe = {w: float(master.sdo_read(w, SimObject.WHEEL_TRUTH, WheelTruthSub.TOE, "f")) for w in WHEELS}
        camber = {w: float(master.sdo_read(w, SimObject.WHEEL_TRUTH, WheelTruthSub.CAMBER, "f")) for w in WHEELS}
        return truth_result(toe, camber)
    except (MasterError, ValueError):
        return None


def sim_steering_truth(master: AlignmentMaster, truth: AlignmentResult, plan: Any) -> Any:
    """The simulated front wheels' caster and SAI (0x5F06 sub1/sub2, against the body) as toecan reports
    them, against the thrust line of ``truth``, as a ``SteeringResult``; None when unreadable."""
    from toecan.alignment import Quantity
    from toecan.protocol import SimObject, SteeringSub
    from toecan.sim.knuckle import against_thrust_line
    from toecan.steeringresult import SteeringResult

    try:
        def q(x: float) -> Quantity:
            return Quantity(float(x), 0.0, True)

        body = {w: (float(master.sdo_read(w, SimObject.STEERING, SteeringSub.CASTER, "f")),
                    float(master.sdo_read(w, SimObject.STEERING, SteeringSub.SAI, "f"))) for w in ("FL", "FR")}
        axes = {w: against_thrust_line(w, *body[w], truth.thrust_angle_deg) for w in ("FL", "FR")}
        caster = {w: q(axes[w][0]) for w in ("FL", "FR")}
        sai = {w: q(axes[w][1]) for w in ("FL", "FR")}
        camber = {w: q(truth.camber_deg[w]) for w in ("FL", "FR")}
        toot: dict[str, Quantity] = {}
        if plan.measures_toe_out_on_turns:  # the sim's linkage: outer at toot_deg − toe-out when the inner is there
            gap = float(master.sdo_read("FL", SimObject.STEERING, SteeringSub.TOE_OUT_ON_TURNS, "f"))
            toot = {"left": q(plan.toot_deg - gap), "right": q(plan.toot_deg - gap)}
        return SteeringResult.from_wheels(caster, sai, camber, toe_out_on_turns=toot, sweep_deg=plan.sweep_deg,
                                          toot_inner_deg=plan.toot_deg if toot else math.nan)
    except (MasterError, ValueError):
        return None


def last_bus_result(device: Any, timeout_s: float, steering: bool = False) -> Any:
    """Wait until a "measuring" result set went out (``steering``: one with the caster sweep's results in
    0x3020-0x3026, TPDO4), stop the device, return the last set it sent (or None)."""
    from toecan.protocol import MasterObject, ValidityFlag

    def measuring(s: Any) -> bool:
        return bool(s.synced and s.reading is not None
                    and s.raw[(MasterObject.VALIDITY, 0)] & ValidityFlag.MEASURING
                    and (not steering or s.raw[(MasterObject.STEERING_VALIDITY, 0)]))

    deadline = time.monotonic() + timeout_s
    while not measuring(device.last_result_set) and time.monotonic() < deadline:
        time.sleep(0.01)
    device.stop()  # no result frame goes out after this one
    last = device.last_result_set
    return last if measuring(last) else None


def run_master(
    interface: str | None = None,
    channel: str | None = None,
    *,
    config: MasterConfig | None = None,
    bus_kwargs: Mapping[str, Any] | None = None,
    operator: str | Callable[[AlignmentMaster], Operator] = "terminal",
    operator_output: IO[str] | None = None,
    calibrate: bool | None = None,
    runout: bool = True,
    on_event: Callable[[MasterEvent], None] | None = None,
    live: bool = False,
    live_s: float | None = None,
    live_interval_s: float = 0.5,
    on_live_start: Callable[[], None] | None = None,
    on_live: Callable[[float, LiveReading], None] | None = None,
    live_stops_on: tuple[type[BaseException], ...] = (KeyboardInterrupt,),
    read_truth: bool | None = None,
    spec: VehicleSpec | None = None,
    before: AlignmentResult | None = None,
    job: Job | None = None,
    intrinsic: bool = False,
    intrinsic_quick: bool = False,
    caster: bool | CasterPlan = False,
    on_master: Callable[[AlignmentMaster], None] | None = None,
    before_procedure: Callable[[AlignmentMaster], None] | None = None,
) -> MasterRun:
    """Run the alignment master on a bus to the end and return its report.

    ``interface``/``channel``/``bus_kwargs``: the python-can bus (what is not
    given comes from python-can's configuration). ``operator``: ``"terminal"``
    (a person, prompts on ``operator_output``), ``"sim"`` (plays the technician
    on simulated sensors) or a factory ``master -> Operator``. ``calibrate``:
    None = only sensors without a stored calibration, True = all, False =
    none (``CalibrationMissing`` when one has none). ``on_event`` receives
    the master's events. With ``live``, after the procedure live readings go
    to ``on_live(seconds since live start, reading)`` at most every
    ``live_interval_s``, for ``live_s`` seconds or until one of
    ``live_stops_on`` is raised (Ctrl-C: the run then ends normally, with the
    report); ``on_live_start()`` is called first. ``read_truth`` (default: with
    the sim operator) reads the simulated sensors' truth into the report.
    ``intrinsic``: first the intrinsic IMU calibration of all four sensors
    (``AlignmentMaster.intrinsic_calibrate``; ``intrinsic_quick``: its
    17-pose plan), which voids their z-axis calibration, so the procedure
    then calibrates all four (``calibrate`` False is then a ``ValueError``).
    ``caster`` (True or a ``CasterPlan``): the caster sweep after the
    measurement; its results join the report.
    ``on_master(master)`` is called once the master exists (before it starts: a web view follows it
    from the first event), ``before_procedure(master)`` once the sensors run, just before the
    procedure (the web page's Start).

    Raises ``BusOpenError`` when the bus cannot be opened, ``ProcedureAborted``
    or another ``MasterError`` when the procedure fails; the bus is closed in
    every case.
    """
    import can

    from toecan.master import AlignmentMaster, MasterConfig, SimOperator, TerminalOperator
    from toecan.master.device import MasterDevice
    from toecan.report import AlignmentReport

    cfg = config if config is not None else MasterConfig()
    try:
        master = AlignmentMaster.open(interface, channel, config=cfg, **dict(bus_kwargs or {}))
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise BusOpenError(f"cannot open the CAN bus ({interface or 'from config'}:{channel or ''}): {exc}") from exc
    device = MasterDevice(master)
    try:
        if on_event is not None:
            master.on_event(on_event)
        if on_master is not None:
            on_master(master)
        if operator == "sim":
            master.operator = SimOperator(master, retries=2)
        elif operator == "terminal":
            master.operator = TerminalOperator(output=operator_output)
        elif callable(operator):
            master.operator = operator(master)
        else:
            raise ValueError(f"operator must be 'terminal', 'sim' or a factory, got {operator!r}")
        master.start()
        device.start()  # node 0x10: result PDOs and procedure objects for a lift controller
        if before_procedure is not None:
            before_procedure(master)
        intrinsic_results = {}
        if intrinsic:
            from toecan.master import IntrinsicPlan

            if calibrate is False:
                raise ValueError("the intrinsic calibration voids the z-axis calibration: calibrate must not be False")
            plan = IntrinsicPlan.quick() if intrinsic_quick else IntrinsicPlan()
            intrinsic_results = master.intrinsic_calibrate(plan=plan)
        if calibrate is False and master.needs_calibration():
            raise CalibrationMissing(tuple(master.needs_calibration()))
        proc = master.run_procedure(calibrate=calibrate, runout=runout, caster=caster)
        result = proc.result
        if live:
            _live(master, live_s, live_interval_s, on_live_start, on_live, live_stops_on)
            latest = master.reading()
            if latest is not None and latest.valid:
                result = latest.result
        # three transmission periods of the default result TPDOs (every 10th SYNC)
        published = last_bus_result(device, 30.0 / cfg.sync_hz if cfg.sync_hz else 3.0,
                                    steering=proc.caster is not None)
        counter = None
        if published is not None and published.reading.valid:
            result = published.reading.result
            counter = published.counter
        truth = sim_truth(master) if (operator == "sim" if read_truth is None else read_truth) else None
        stats = master.stats().to_dict()
        meta: dict[str, Any] = {
            "source": f"toecan master on {master.bus.channel_info}",
            "operator": operator if isinstance(operator, str) else getattr(operator, "__name__", "custom"),
            "sync_hz": cfg.sync_hz,
            "sync_mode": master.sync_mode,
            "calibrated": sorted(proc.calibrations),
            "runout_compensated": bool(proc.runout),
            "timings_s": {k: round(v, 2) for k, v in proc.timings_s.items()},
            "bus": {k: stats[k] for k in BUS_COUNTERS},
            "nodes": stats["nodes"],
            "bus_result_counter": counter,
        }
        if intrinsic_results:
            meta["intrinsic"] = {w: r.brief() for w, r in intrinsic_results.items()}
        if truth is not None:
            meta["truth_source"] = "simulated sensors' 0x5F01 (toe, camber)"
        steering_truth = None
        if proc.caster is not None:
            meta["caster_sweep"] = proc.caster.to_dict()
            if truth is not None:
                steering_truth = sim_steering_truth(master, truth, proc.caster.plan)
        report = AlignmentReport(after=result, spec=spec, before=before, truth=truth, meta=meta, job=job,
                                 steering=proc.caster.steering if proc.caster is not None else None,
                                 steering_truth=steering_truth)
        return MasterRun(report, proc, truth, stats, counter)
    finally:
        device.stop()
        master.close()


def _live(master: AlignmentMaster, live_s: float | None, interval_s: float,
          on_start: Callable[[], None] | None, on_live: Callable[[float, LiveReading], None] | None,
          stops_on: tuple[type[BaseException], ...]) -> None:
    """Live readings to ``on_live`` until ``live_s`` has passed, the stream ends, or one of ``stops_on``."""
    t0 = time.monotonic()
    if on_start is not None:
        on_start()
    last = 0.0
    with master.readings() as it:
        try:
            while live_s is None or time.monotonic() - t0 < live_s:
                try:
                    r = it.get(timeout_s=0.5)
                except TimeoutError:
                    continue
                except StopIteration:
                    break
                if time.monotonic() - last < interval_s:
                    continue
                last = time.monotonic()
                if on_live is not None:
                    on_live(time.monotonic() - t0, r)
        except stops_on:
            pass


def run_service(
    interface: str | None = None,
    channel: str | None = None,
    *,
    config: MasterConfig | None = None,
    bus_kwargs: Mapping[str, Any] | None = None,
    stop: threading.Event,
    on_event: Callable[[MasterEvent], None] | None = None,
    on_line: Callable[[str], None] | None = None,
    on_ready: Callable[[Any], None] | None = None,
) -> None:
    """The master as a standing device on a lift (``toecan master --operator lift-controller``), until ``stop``.

    Opens the bus, stands as node 0x10 (``MasterDevice``; OPERATIONAL by itself only as NMT master,
    ``config.nmt_master``) with the lift-controller operator serving 0x3001, consumes the PLC's
    heartbeat when ``config.plc_heartbeat_ms`` is set, boots and configures the sensors (as they
    come: a sensor that is not there yet is waited for, never a failure), then runs each command the
    lift controller gives for as long as ``stop`` is not set. A bus that goes away is reopened with
    backoff by the master (``AlignmentMaster.reopen``); a sensor that boots again is configured again.

    ``on_line`` gets one line per prompt/answer (the operator's log); ``on_ready(device)`` is called
    once all four sensors are configured the first time. On ``stop``: a running command is ended
    (at its next abort point: nothing half stored), the device leaves the bus, the master closes;
    the sensors stay as they are (configured; no SYNC, so no PDOs) and a restarted service adopts
    them. Raises ``BusOpenError`` when the bus cannot be opened at all at the start.
    """
    import can

    from toecan.master import AlignmentMaster, MasterConfig, NodeNotFoundError
    from toecan.master.device import MasterDevice
    from toecan.master.liftcontroller import LiftControllerHeartbeat, LiftControllerOperator

    cfg = config if config is not None else MasterConfig()
    try:
        master = AlignmentMaster.open(interface, channel, config=cfg, **dict(bus_kwargs or {}))
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise BusOpenError(f"cannot open the CAN bus ({interface or 'from config'}:{channel or ''}): {exc}") from exc
    device = MasterDevice(master, auto_start=cfg.nmt_master)
    watch: LiftControllerHeartbeat | None = None

    class _Lines:
        def write(self, text: str) -> None:
            if on_line is not None and text.strip():
                on_line(text.rstrip("\n"))

    try:
        if on_event is not None:
            master.on_event(on_event)
        master.operator = LiftControllerOperator(device, log=_Lines())  # type: ignore[arg-type]
        master.start(wait=False)
        device.start()
        if cfg.plc_heartbeat_ms:
            watch = LiftControllerHeartbeat(device, cfg.plc_node_id, cfg.plc_heartbeat_ms).start()
        ready = False
        noticed = -1e9
        while not stop.is_set():
            if not ready:
                try:
                    master.wait_for_nodes(timeout_s=min(cfg.boot_timeout_s, 2.0))
                except NodeNotFoundError as exc:
                    if on_line is not None and time.monotonic() - noticed >= 30.0:
                        noticed = time.monotonic()
                        on_line(f"waiting for the sensors ({exc}); node 0x10 serves the lift controller meanwhile")
                    continue
                ready = True
                if on_ready is not None:
                    on_ready(device)
            stop.wait(0.5)
    finally:
        if watch is not None:
            watch.stop()
        device.stop()  # ends a running command at its next abort point, then leaves the bus
        master.close()
