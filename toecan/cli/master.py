"""``toecan master``: the alignment procedure against real or simulated sensors on any python-can bus.

Thin over ``toecan.masterrun.run_master`` (the job as an API): it checks the
arguments, calls it, prints. ``--operator terminal`` asks a
person for each action (Enter confirms, q aborts); ``--operator sim`` plays
the technician on simulated sensors (``toecan sim`` in another process) and
runs to the end unattended. Exit status 0 on success, 1 when the bus or the
procedure failed (the message says why), 2 for bad arguments (checked before
the bus is opened, output files included), 130 when interrupted (Ctrl-C, SIGTERM).
On a terminal the current step and its progress show on stderr.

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

__all__ = ["register", "run"]

EPILOG = """\
examples:
  toecan sim --interface socketcan --channel vcan0 --grade navigation &
  toecan master --interface socketcan --channel vcan0 --operator sim --json
  toecan master --interface socketcan --channel can0                 # a technician at the terminal
  toecan master -i socketcan -c vcan0 --operator sim --sync-hz 25 --live --duration 30

Without --interface/--channel python-can's configuration applies (~/.canrc,
CAN_INTERFACE, CAN_CHANNEL).

At the terminal a recoverable slip (a turn too small, a sensor moved, a capture
not still, not at rest in time) asks whether to redo that pose or step: Enter
redoes it and keeps what is done, q + Enter aborts.

""" + EXIT_STATUS_HELP


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "master",
        help="run the alignment procedure against wheel sensors on a CAN bus",
        description="The alignment master: NMT, SYNC, heartbeat, the whole procedure, live readings, the report.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--operator", choices=("terminal", "sim"), default="terminal",
                   help="who carries out the technician's actions (default terminal)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object (JSON lines with --live)")
    p.add_argument("--live", action="store_true", help="after the procedure, show live readings until interrupted")
    p.add_argument("--duration", type=float, help="with --live: stop after this many seconds")
    p.add_argument("--calibrate", choices=("auto", "always", "never"), default="auto",
                   help="z-axis calibration: auto = only sensors without a stored one (default)")
    p.add_argument("--no-runout", action="store_true", help="skip the runout compensation step")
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
    spec = None
    if args.spec:
        spec = load_spec(args.spec)
    return node_ids, spec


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
        config = MasterConfig.quick(**kw) if args.quick else MasterConfig(**kw)
    except MasterError as exc:
        return _fail(str(exc))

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

    try:
        with stop_on_signals():
            run_ = run_master(
                args.interface, args.channel, config=config, bus_kwargs=bus_kwargs,
                operator=args.operator, operator_output=log,
                calibrate={"auto": None, "always": True, "never": False}[args.calibrate],
                runout=not args.no_runout, on_event=on_event,
                live=args.live, live_s=args.duration, on_live_start=on_live_start, on_live=on_live,
                live_stops_on=(KeyboardInterrupt, Interrupted), spec=spec, before=before, job=job)
    except BusOpenError as exc:
        return _fail(str(exc), EXIT_FAILURE)
    except CalibrationMissing as exc:
        return _fail(f"--calibrate never, but {exc}", EXIT_FAILURE)
    except ProcedureAborted as exc:
        return _fail(str(exc), EXIT_FAILURE)
    except MasterError as exc:
        return _fail(f"the procedure failed: {exc}", EXIT_FAILURE)
    except (KeyboardInterrupt, Interrupted):
        return interrupted("master", out)
    except OSError as exc:
        return _fail(str(exc), EXIT_FAILURE)
    finally:
        status_line.clear()
    report = run_.report
    status = EXIT_OK
    if args.html is not None:
        try:
            args.html.write_text(report.to_html(), encoding="utf-8")
        except OSError as exc:  # checked before the run; the report still goes to stdout below
            status = _fail(f"cannot write {args.html}: {exc.strerror or exc}", EXIT_FAILURE)
    if jsonl:
        emit_json({"type": "report", **report.to_dict()})
    elif args.json:
        print(report.to_json(indent=None), flush=True)
    else:
        print(report.to_text(), end="", flush=True)
    return status
