"""``toecan master``: the alignment procedure against real or simulated sensors on any python-can bus.

Thin over ``toecan.masterrun.run_master`` (the job as an API): it checks the
arguments, calls it, prints. ``--operator terminal`` asks a
person for each action (Enter confirms, q aborts); ``--operator sim`` plays
the technician on simulated sensors (``toecan sim`` in another process) and
runs to the end unattended. Exit status 0 on success, 1 when the bus or the
procedure failed (the message says why), 2 for bad arguments (checked before
the bus is opened, output files included), 130 when interrupted (Ctrl-C, SIGTERM).
On a terminal the current step and its progress show on stderr.

``--web [HOST:]PORT`` serves the live view (``toecan.web``) during the run:
the step, the prompt, progress and errors, live gauges against the spec, the
top view, and at the end the verdict and the report to download; it stays up
after the run until Ctrl-C (or ``--web-linger`` seconds). It binds 127.0.0.1
unless a host is given. ``--operator web`` makes that page the technician
(Start, Done, Cancel) through the same operator interface; control needs the
per-run token in the address printed on stderr. ``--sim-hands`` lets the
simulated technician move simulated sensors once Done is pressed.

``--operator lift-controller`` makes it a service (a standing device on the
lift): it configures the sensors, then stands as node 0x10 serving the
lift controller's commands (0x3000/0x3001) until SIGTERM or SIGINT, which end
it cleanly with exit status 0; it reconnects when the bus goes away, prints
one plain line per event (no colour, no status line when stdout is not a
terminal: the journal), and never reads the terminal. ``--nmt managed``
makes it a managed device (CiA 302-2 0x1F80 bit 0 = 0: the PLC is NMT master);
``--plc-node-id``/``--plc-heartbeat-ms`` consume the PLC's heartbeat.
``--bitrate`` checks the SYNC rate against the bus budget (``toecan.busload``).

``--json`` prints the report as one JSON object (``measured``; with
``--operator sim`` also ``truth``, read from the simulated sensors' 0x5F01
objects) and the bus counters under ``meta.bus``. ``--live`` keeps showing
live readings after the procedure until interrupted (or ``--duration``);
with ``--json`` it prints JSON lines instead: ``{"type": "event", …}``,
``{"type": "reading", …}`` and at the end ``{"type": "report", …}``.

The master is on the bus as its own CANopen device (node 0x10,
``toecan.master.device``) for the whole run: result PDOs 0x190/0x290/0x390
and the SDO objects of ``eds/toe_master.eds``. Before it ends it waits for a
result set flagged "measuring" to go out and reports that set's reading, so
the report and the last result frames agree; ``meta.bus_result_counter`` is
that set's counter (0x2004, ResultCounter in the DBC).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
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
    add_bus_arguments,
    bus_kwargs_from_args,
    load_spec,
    check_interface,
    check_number,
    check_output_file,
    fail,
    interrupted,
    parse_node_ids,
    stop_on_signals,
)
from toecan.cli.webargs import linger

__all__ = ["register", "run"]

EPILOG = """\
examples:
  toecan sim --interface socketcan --channel vcan0 --grade navigation &
  toecan master --interface socketcan --channel vcan0 --operator sim --json
  toecan master --interface socketcan --channel can0                 # a technician at the terminal
  toecan master -i socketcan -c vcan0 --operator sim --sync-hz 25 --live --duration 30
  toecan master -i socketcan -c vcan0 --operator sim --intrinsic     # intrinsic IMU calibration first
  toecan master -i socketcan -c can0 --operator web --web 0.0.0.0:8080  # the technician's tablet drives it
  toecan master -i socketcan -c vcan0 --operator web --sim-hands --web 8080 --quick  # against toecan sim
  toecan master -i socketcan -c can0 --operator lift-controller --bitrate 250000        # the service on a lift
  toecan master -i socketcan -c can0 --operator lift-controller --nmt managed --sync-hz 0 --plc-node-id 1 \\
      --plc-heartbeat-ms 500                                   # the PLC is NMT master and SYNC producer

Without --interface/--channel python-can's configuration applies (~/.canrc,
CAN_INTERFACE, CAN_CHANNEL).

At the terminal a recoverable slip (a turn too small, a sensor moved, a capture
not still, not at rest in time) asks whether to redo that pose or step: Enter
redoes it and keeps what is done, q + Enter aborts.

--operator lift-controller runs until SIGTERM or SIGINT and then exits 0 (a
clean stop of a service, not an interruption); 1 if the bus cannot be opened.
--bitrate (also passed to the interface) refuses a --sync-hz whose worst-case
load exceeds --bus-share (default 0.5) of it, naming the rate that fits.

""" + EXIT_STATUS_HELP


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "master",
        help="run the alignment procedure against wheel sensors on a CAN bus",
        description="The alignment master: NMT, SYNC, heartbeat, the whole procedure, live readings, the report.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--operator", choices=("terminal", "sim", "web", "lift-controller"), default="terminal",
                   help="who carries out the technician's actions (default terminal); web: the page of --web "
                        "(Start, Done and Cancel buttons); lift-controller: run as a "
                        "service serving the PLC's commands on node 0x10 until SIGTERM")
    p.add_argument("--sim-hands", action="store_true",
                   help="with --operator web on simulated sensors (toecan sim): once Done is pressed, the simulated "
                        "technician carries the instruction out")
    p.add_argument("--units", choices=("deg", "dm", "mm"), default="deg",
                   help="units of the report and the web view (mm needs --rim-diameter-mm)")
    p.add_argument("--rim-diameter-mm", type=float, metavar="D",
                   help="reference (rim) diameter D in mm for --units mm: toe in mm = D·tan(toe)")
    p.add_argument("--nmt", choices=("master", "managed"), default="master",
                   help="NMT role (CiA 302-2 0x1F80 bit 0): master = toecan starts the sensors (default); "
                        "managed = the PLC is NMT master, toecan sends no NMT command")
    p.add_argument("--plc-node-id", type=int, default=0,
                   help="with --operator lift-controller: the PLC's node id, for --plc-heartbeat-ms")
    p.add_argument("--plc-heartbeat-ms", type=int, default=0,
                   help="consume the PLC's heartbeat (0x1016 sub5) with this timeout; lost during a command: "
                        "the command ends (error 0x0204). 0 = not supervised (default)")
    p.add_argument("--bus-share", type=float, default=None,
                   help="with --bitrate: the share of the bit rate toecan's periodic frames may take "
                        "(default 0.5); a SYNC rate whose worst-case load exceeds it is refused, with the rate "
                        "that fits")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object (JSON lines with --live)")
    p.add_argument("--live", action="store_true", help="after the procedure, show live readings until interrupted")
    p.add_argument("--duration", type=float, help="with --live: stop after this many seconds")
    p.add_argument("--calibrate", choices=("auto", "always", "never"), default="auto",
                   help="z-axis calibration: auto = only sensors without a stored one (default)")
    p.add_argument("--no-runout", action="store_true", help="skip the runout compensation step")
    p.add_argument("--intrinsic", action="store_true",
                   help="first the intrinsic IMU calibration (the sensors on their faces on the platform, fitted "
                        "and stored in each sensor; rare: factory, yearly); the z-axis calibration follows for all "
                        "four. With --quick: 17 poses instead of 29")
    p.add_argument("--caster", nargs="?", type=float, const=10.0, default=None, metavar="DEG",
                   help="after the measurement, the caster sweep of the front wheels, DEG each way (default 10; "
                        "20 also measures toe-out on turns): caster, SAI, included angle in the report")
    p.add_argument("--node-ids", help="node ids of FL,FR,RL,RR, comma separated, 1..127 but not 16 "
                                      "(the master's own; default 1,2,3,4)")
    p.add_argument("--sync-hz", type=float, default=100.0, help="SYNC rate in Hz, 0 = SYNC comes from another device "
                   "(default 100; 25-50 inside User-Mode Linux)")
    p.add_argument("--heartbeat-ms", type=int, default=100, help="heartbeat period written to the sensors (default 100)")
    p.add_argument("--quick", action="store_true", help="short captures, windows and dwells (demo and tests)")
    p.add_argument("--boot-timeout", type=float, default=10.0, help="seconds to wait for the four sensors (default 10)")
    p.add_argument("--spec", help="specification name or file for the report")
    p.add_argument("--html", type=Path, help="also write the report as an HTML page (checked before the run)")
    add_bus_arguments(p)
    from toecan.cli.jobargs import add_before_argument, add_job_arguments
    from toecan.cli.webargs import add_web_arguments

    add_web_arguments(p)

    add_before_argument(p)
    add_job_arguments(p)
    p.set_defaults(func=run)


def _fail(message: str, status: int = EXIT_USAGE) -> int:
    return fail("master", message, status)


def _check(args: argparse.Namespace) -> tuple[dict[str, int] | None, Any]:
    """Every argument before the bus is opened (``UsageError``); returns (node ids by wheel, spec)."""
    from toecan.alignment import WHEELS

    node_ids = None
    if args.node_ids:
        node_ids = dict(zip(WHEELS, parse_node_ids(args.node_ids, count=len(WHEELS))))
    check_number(args.duration, "--duration", minimum=0, strict_minimum=True, unit=" seconds")
    if args.duration is not None and not args.live:
        raise UsageError("--duration applies only with --live (the procedure itself runs until it is done)")
    check_number(args.sync_hz, "--sync-hz", minimum=0, unit=" Hz")
    check_number(args.boot_timeout, "--boot-timeout", minimum=0, strict_minimum=True, unit=" seconds")
    check_interface(args.interface)
    check_output_file(args.html, "--html")
    if args.intrinsic and args.calibrate == "never":
        raise UsageError("--intrinsic voids the sensors' z-axis calibration: it cannot go with --calibrate never")
    if args.intrinsic and args.operator == "lift-controller":
        raise UsageError("--intrinsic does not apply to --operator lift-controller (the lift controller sends "
                         "command 0x08 to node 0x10)")
    if args.caster is not None:
        check_number(args.caster, "--caster", minimum=5, unit="°")
        if not 5 <= args.caster <= 25:
            raise UsageError(f"--caster must be 5..25° each way, got {args.caster:g}")
    _check_service(args)
    _check_web(args)
    spec = None
    if args.spec:
        spec = load_spec(args.spec)
    return node_ids, spec


def _check_web(args: argparse.Namespace) -> None:
    """--web, --operator web, --sim-hands, --units (``UsageError``)."""
    from toecan.cli.webargs import check_web_arguments

    check_web_arguments(args)
    if args.operator == "lift-controller" and args.web is not None:
        raise UsageError("--web does not apply to --operator lift-controller (yet): the service has no page")
    if args.sim_hands and args.operator != "web":
        raise UsageError("--sim-hands applies only with --operator web")
    check_number(args.rim_diameter_mm, "--rim-diameter-mm", minimum=0, strict_minimum=True, unit=" mm")
    if args.units == "mm" and args.rim_diameter_mm is None:
        raise UsageError("--units mm needs --rim-diameter-mm D (the reference diameter; toe in mm = D·tan(toe))")
    if args.rim_diameter_mm is not None and args.units != "mm":
        raise UsageError("--rim-diameter-mm applies only with --units mm")


def _check_service(args: argparse.Namespace) -> None:
    """The lift-controller options and the bus budget (``UsageError``)."""
    from toecan.busload import DEFAULT_SHARE, bus_load, max_sync_hz

    service = args.operator == "lift-controller"
    if service:
        for flag, given in (("--json", args.json), ("--live", args.live), ("--html", args.html is not None),
                            ("--before", getattr(args, "before", None) is not None),
                            ("--caster", getattr(args, "caster", None) is not None)):
            if given:
                raise UsageError(f"{flag} does not apply to --operator lift-controller (the lift controller "
                                 "reads the results from node 0x10)")
    elif args.nmt != "master" or args.plc_node_id or args.plc_heartbeat_ms:
        raise UsageError("--nmt managed, --plc-node-id and --plc-heartbeat-ms apply to --operator lift-controller")
    if not 0 <= args.plc_node_id <= 127:
        raise UsageError(f"--plc-node-id must be 1..127, got {args.plc_node_id}")
    if not 0 <= args.plc_heartbeat_ms <= 0xFFFF:
        raise UsageError(f"--plc-heartbeat-ms must be 0..65535, got {args.plc_heartbeat_ms}")
    if args.plc_heartbeat_ms and not args.plc_node_id:
        raise UsageError("--plc-heartbeat-ms needs --plc-node-id (whose heartbeat to consume)")
    share = DEFAULT_SHARE if args.bus_share is None else args.bus_share
    if args.bus_share is not None and args.bitrate is None:
        raise UsageError("--bus-share applies only with --bitrate")
    if not 0.05 <= share <= 1.0:
        raise UsageError(f"--bus-share must be 0.05..1, got {share:g}")
    if args.bitrate is not None:
        if not 10_000 <= args.bitrate <= 1_000_000:
            raise UsageError(f"--bitrate must be 10000..1000000 bit/s (classical CAN), got {args.bitrate}")
        if args.sync_hz:
            load = bus_load(args.sync_hz, args.bitrate, heartbeat_ms=args.heartbeat_ms)
            if load.share > share:
                fits = max_sync_hz(args.bitrate, share, heartbeat_ms=args.heartbeat_ms)
                raise UsageError(
                    f"--sync-hz {args.sync_hz:g} takes {load.share:.0%} of {args.bitrate / 1000:g} kbit/s "
                    f"(worst case, {load.bits_per_s / 1000:.1f} kbit/s), more than the {share:.0%} allowed: "
                    + (f"--sync-hz {fits:g} fits" if fits >= 1 else "no SYNC rate fits; use a faster bus"))


def run(args: argparse.Namespace) -> int:
    from toecan.demo import LIVE_HEADER, format_live_row
    from toecan.master import EventKind, MasterConfig, MasterError, MasterEvent, ProcedureAborted
    from toecan.masterrun import BusOpenError, CalibrationMissing, run_master

    from toecan.cli.jobargs import before_from_args, job_from_args

    try:
        node_ids, spec = _check(args)
        job, before = job_from_args(args), before_from_args(args)
        bus_kwargs = bus_kwargs_from_args(args)
    except (UsageError, ValueError) as exc:
        return _fail(str(exc))
    try:
        kw: dict[str, Any] = {"sync_hz": args.sync_hz, "heartbeat_ms": args.heartbeat_ms,
                              "boot_timeout_s": args.boot_timeout}
        if node_ids is not None:
            kw["node_ids"] = node_ids
        if args.operator == "lift-controller":
            kw.update(nmt_startup=1 if args.nmt == "master" else 0, plc_node_id=args.plc_node_id,
                      plc_heartbeat_ms=args.plc_heartbeat_ms)
        config = MasterConfig.quick(**kw) if args.quick else MasterConfig(**kw)
    except MasterError as exc:
        return _fail(str(exc))

    if args.operator == "lift-controller":
        return _serve(args, config, bus_kwargs)
    out = PipeGuard()  # `toecan master … | head`: stop the work, exit quietly
    jsonl = args.json and args.live
    log = sys.stderr if args.json else sys.stdout
    status_line = StatusLine()

    def emit_json(obj: dict[str, Any]) -> None:
        out.print(json.dumps(obj, ensure_ascii=False, allow_nan=False))

    def on_event(ev: MasterEvent) -> None:
        if ev.kind is EventKind.STEP_STARTED:
            status_line.show(f"step: {ev.message}")
        elif ev.kind is EventKind.PROMPT:
            status_line.show(f"technician: {ev.message}")
        elif ev.kind is EventKind.PROGRESS:
            fraction = ev.data.get("fraction")
            status_line.show(ev.message, None if fraction is None else float(fraction))
        if ev.kind is EventKind.PROGRESS and ev.data.get("fraction") is not None:
            return  # the updates of a known-length wait: only the status line shows them
        if jsonl:
            emit_json({"type": "event", "kind": ev.kind.value, "wheel": ev.wheel, "message": ev.message,
                       "t_s": ev.t_s})
        elif ev.kind is EventKind.NODE_STATE or (ev.kind is EventKind.PROGRESS and args.operator == "terminal"):
            pass  # the terminal operator prints the progress text itself
        else:
            who = f"{ev.wheel} " if ev.wheel else ""
            status_line.clear()
            out.print(f"[{ev.kind.value}] {who}{ev.message}", log)

    def on_live_start() -> None:
        if not jsonl:
            out.print(LIVE_HEADER)

    def on_live(t_s: float, r: Any) -> None:
        if jsonl:
            emit_json({"type": "reading", "t_s": r.t_s, "epoch": r.epoch, "result": r.result.to_dict(),
                       "wheels": {w: {"valid": lw.valid, "reasons": list(lw.reasons), "reanchored": lw.reanchored}
                                  for w, lw in r.wheels.items()}})
        else:
            flags = "".join(w[0] + w[1].lower() if lw.valid else "--" for w, lw in r.wheels.items())
            out.print(format_live_row(t_s, r.result, flags))

    from toecan.cli.webargs import web_session_from_args

    try:
        web = web_session_from_args(args, spec, "master", "toecan master: live alignment")
    except Exception as exc:  # toecan.web.WebError (port in use), a missing web extra
        return _fail(f"--web: {exc}", EXIT_FAILURE)
    operator: Any = args.operator
    if web is not None:
        from toecan.master import SimOperator

        def operator(master: Any) -> Any:
            hands: Any = None
            if args.operator == "sim" or args.sim_hands:
                hands = SimOperator(master, retries=2)
            elif args.operator == "terminal":
                from toecan.master import TerminalOperator

                hands = TerminalOperator(output=log)
            return web.operator(master, hands)

        operator.__name__ = args.operator  # the report's meta.operator: who answered (web, sim, terminal)
    try:
        try:
            with stop_on_signals():
                run_ = run_master(
                    args.interface, args.channel, config=config, bus_kwargs=bus_kwargs,
                    operator=operator, operator_output=log,
                    calibrate={"auto": None, "always": True, "never": False}[args.calibrate],
                    runout=not args.no_runout, on_event=on_event,
                    live=args.live, live_s=args.duration, on_live_start=on_live_start, on_live=on_live,
                    live_stops_on=(KeyboardInterrupt, Interrupted), spec=spec, before=before, job=job,
                    read_truth=args.operator == "sim" or args.sim_hands,
                    before_procedure=None if web is None else (lambda m: web.wait_start()),
                    intrinsic=args.intrinsic, intrinsic_quick=args.quick,
                    caster=False if args.caster is None else dataclasses.replace(config.caster, sweep_deg=args.caster))
        except BusOpenError as exc:
            return _fail_web(web, args, str(exc))
        except CalibrationMissing as exc:
            return _fail_web(web, args, f"--calibrate never, but {exc}")
        except ProcedureAborted as exc:
            return _fail_web(web, args, str(exc))
        except MasterError as exc:
            return _fail_web(web, args, f"the procedure failed: {exc}")
        except (KeyboardInterrupt, Interrupted):
            return interrupted("master", out)
        except OSError as exc:
            return _fail_web(web, args, str(exc))
        finally:
            status_line.clear()
        status = _report(args, run_, out, jsonl, emit_json)
        if web is not None:
            web.finish(run_.report)
            linger(web, args, "master")
        return status
    finally:
        if web is not None:
            web.close()


def _fail_web(web: Any, args: argparse.Namespace, message: str) -> int:
    """The run failed: the message on the terminal (and on the page, kept up as after a run)."""
    status = _fail(message, EXIT_FAILURE)
    if web is not None:
        web.fail(message)
        linger(web, args, "master")
    return status


def _report(args: argparse.Namespace, run_: Any, out: Any, jsonl: bool, emit_json: Any) -> int:
    """Print (and write) the report of a finished run; the exit status."""
    report = run_.report
    status = EXIT_OK
    units: dict[str, Any] = {"units": args.units}
    if args.units == "mm":
        units["rim_diameter_mm"] = args.rim_diameter_mm
    if args.html is not None:
        try:
            args.html.write_text(report.to_html(**units), encoding="utf-8")
        except OSError as exc:  # checked before the run; the report still goes to stdout below
            status = _fail(f"cannot write {args.html}: {exc.strerror or exc}", EXIT_FAILURE)
    if jsonl:
        emit_json({"type": "report", **report.to_dict()})
    elif args.json:
        print(report.to_json(indent=None), flush=True)
    else:
        print(report.to_text(**units), end="", flush=True)
    return status


def _one_line(text: str) -> str:
    """A journal line: no newlines, no control characters (colour codes included)."""
    return "".join(ch if ch.isprintable() else " " for ch in text.replace("\n", " | "))


def _serve(args: argparse.Namespace, config: Any, bus_kwargs: dict[str, Any]) -> int:
    """``--operator lift-controller``: the service until SIGTERM/SIGINT (exit 0), one plain line per event."""
    import signal
    import threading

    from toecan.master import EventKind, MasterError, MasterEvent
    from toecan.masterrun import BusOpenError, run_service

    out = PipeGuard()
    stop = threading.Event()
    signalled: list[str] = []

    def say(text: str) -> None:
        out.print(f"toecan master: {_one_line(text)}")

    def on_event(ev: MasterEvent) -> None:
        if ev.kind is EventKind.PROGRESS and ev.data.get("fraction") is not None:
            return  # the updates of a known-length wait: 0x3000 sub5 carries them
        who = f"{ev.wheel} " if ev.wheel else ""
        say(f"[{ev.kind.value}] {who}{ev.message}")

    def on_ready(device: Any) -> None:
        cfg = device.master.config
        role = "NMT master" if cfg.nmt_master else "managed device (0x1F80 bit 0 = 0)"
        say(f"ready: node 0x{device.node_id:02X} serves the lift controller on {args.interface or 'the configured bus'}:{args.channel or ''}, "
            f"sensors {', '.join(f'{w}={n}' for w, n in cfg.node_ids.items())}, {role}, "
            f"SYNC {'%g Hz' % cfg.sync_hz if cfg.sync_hz else 'external'}")

    def on_signal(name: str) -> None:
        signalled.append(name)
        stop.set()

    say(f"starting on {args.interface or 'python-can config'}:{args.channel or ''}")
    try:
        with stop_on_signals((signal.SIGTERM, signal.SIGINT), on_signal=on_signal):
            run_service(args.interface, args.channel, config=config, bus_kwargs=bus_kwargs, stop=stop,
                        on_event=on_event, on_line=say, on_ready=on_ready)
    except BusOpenError as exc:
        return _fail(str(exc), EXIT_FAILURE)
    except MasterError as exc:
        return _fail(str(exc), EXIT_FAILURE)
    except OSError as exc:
        return _fail(str(exc), EXIT_FAILURE)
    say(f"stopped ({signalled[0] if signalled else 'done'}): node 0x10 left the bus")
    return EXIT_OK
