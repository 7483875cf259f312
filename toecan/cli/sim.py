"""``toecan sim``: one to four simulated wheel sensors on a python-can bus until SIGINT/SIGTERM.

Thin over ``toecan.simnode.SimulatedSensors``. Prints one readiness line
(``toecan sim: 4 sensors up on virtual:toecan (FL=1 FR=2 RL=3 RR=4)``) once
every node has sent its boot-up message, logs the technician's actions, and
exits 0 after a clean shutdown (heartbeats stopped, worlds saved, bus closed);
SIGINT and SIGTERM end it so (exit 0: stopping is its normal end).
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

from toecan.cli.common import (
    EXIT_FAILURE,
    EXIT_OK,
    EXIT_STATUS_HELP,
    EXIT_USAGE,
    UsageError,
    check_grade,
    add_bus_arguments,
    bus_kwargs_from_args,
    check_interface,
    check_number,
    fail,
    parse_node_ids,
    stop_on_signals,
)

__all__ = ["register", "run"]

EPILOG = """\
examples:
  toecan sim --interface socketcan --channel vcan0 --state-dir state
  toecan sim --interface udp_multicast --channel 239.74.163.2 --wheels FL,FR --seed 7
  CAN_INTERFACE=socketcan CAN_CHANNEL=vcan0 toecan sim --vehicle car.json --grade industrial

The vehicle file is JSON: {"toe_deg": {"FL": .., "FR": .., "RL": .., "RR": ..},
"camber_deg": {...}, optional "runout_deg": {...}, "vehicle_yaw_deg", "imu_grade"}
(degrees, toe-in and top-outward camber positive). Without --interface/--channel
python-can's configuration applies (~/.canrc, CAN_INTERFACE, CAN_CHANNEL).

IMU grade: --grade, else the vehicle file's "imu_grade", else consumer; the
demo vehicle (the default, toecan/vehicles/demo.json) names industrial.

Reproducible: the same --seed, grade, vehicle and node ids give the same sensor
units (misalignment, scale factors), turn-on biases and noise sequence on every
run. When the technician's actions happen is up to the master and the bus, so
measured values still differ slightly between runs.

""" + EXIT_STATUS_HELP + """\
  (toecan sim runs until SIGINT/SIGTERM or --duration: that is its normal end,
  so it exits 0 after the clean shutdown that follows either)
"""

#: Highest IMU output rate accepted: ten times the grades' 100 Hz (the node reads every sample into memory).
MAX_RATE_HZ = 1000.0
#: Largest 1-sigma misalignment accepted (degrees): a housing misaligned by more is not a sensor.
MAX_MISALIGNMENT_DEG = 10.0


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "sim",
        help="run simulated wheel sensors on a CAN bus",
        description="Run one to four simulated CANopen wheel sensors (eds/toe_sensor_sim.eds) on any python-can bus.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--vehicle", type=Path, help="vehicle file (JSON) with the truth; default the demo vehicle")
    p.add_argument("--wheels", default="FL,FR,RL,RR", help="wheels to simulate, comma separated (default FL,FR,RL,RR)")
    p.add_argument("--node-ids", help="node ids of those wheels, comma separated, 1..127 but not 16 (the master's); "
                                      "default FL=1 FR=2 RL=3 RR=4")
    p.add_argument("--grade", help="IMU grade (default: the vehicle file's imu_grade, else consumer; "
                                   "the demo vehicle's is industrial)")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulation (default 0; see Reproducible below)")
    p.add_argument("--misalignment-deg", type=float,
                   help=f"1-sigma housing/gyro misalignment per axis in deg, 0..{MAX_MISALIGNMENT_DEG:g} "
                        "(default: the grade's)")
    p.add_argument("--rate-hz", type=float,
                   help=f"IMU output rate in Hz, up to {MAX_RATE_HZ:g} (default: the grade's, 100); applies to "
                        "sensors restored from --state-dir too (an electronics setting, not part of the saved world)")
    p.add_argument("--state-dir", type=Path, help="directory for non-volatile memory and the simulated world (default: none, memory only)")
    p.add_argument("--duration", type=float, help="stop by itself after this many seconds")
    add_bus_arguments(p)
    p.set_defaults(func=run)


def _fail(message: str, status: int = EXIT_USAGE) -> int:
    return fail("sim", message, status)


def _check(args: argparse.Namespace) -> dict[str, Any]:
    """Every argument and input file before the bus is opened (``UsageError``); the SimulatedSensors kwargs."""
    from toecan.sim import Vehicle, VehicleFileError
    from toecan.simnode import parse_wheels

    try:
        wheels = parse_wheels(args.wheels)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    node_ids = parse_node_ids(args.node_ids) if args.node_ids else None
    if node_ids is not None and len(node_ids) != len(wheels):
        raise UsageError(f"--node-ids: {len(node_ids)} ids for {len(wheels)} wheels ({', '.join(wheels)})")
    check_grade(args.grade)
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    check_number(args.duration, "--duration", minimum=0, unit=" seconds")
    if args.rate_hz is not None:
        if not (math.isfinite(args.rate_hz) and args.rate_hz > 0):
            raise UsageError(f"--rate-hz must be a positive number of Hz, got {args.rate_hz}")
        if args.rate_hz > MAX_RATE_HZ:
            raise UsageError(f"--rate-hz must be at most {MAX_RATE_HZ:g} Hz, got {args.rate_hz:g}")
    check_number(args.misalignment_deg, "--misalignment-deg", minimum=0, maximum=MAX_MISALIGNMENT_DEG, unit="°")
    check_interface(args.interface)
    if args.state_dir is not None:
        if args.state_dir.exists() and not args.state_dir.is_dir():
            raise UsageError(f"--state-dir {args.state_dir}: not a directory")
        try:
            args.state_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"--state-dir {args.state_dir}: cannot create it ({exc.strerror or exc})") from None
        if not os.access(args.state_dir, os.W_OK | os.X_OK):
            raise UsageError(f"--state-dir {args.state_dir}: not writable")
    try:
        vehicle = Vehicle.from_json(args.vehicle) if args.vehicle else Vehicle.demo()
    except VehicleFileError as exc:
        raise UsageError(str(exc)) from None
    return {"vehicle": vehicle, "wheels": wheels, "node_ids": node_ids, "grade": args.grade, "seed": args.seed,
            "misalignment_deg": args.misalignment_deg, "state_dir": args.state_dir, "rate_hz": args.rate_hz}


def run(args: argparse.Namespace) -> int:
    from toecan.simnode import SimulatedSensors

    try:
        kwargs = _check(args)
        bus_kwargs = bus_kwargs_from_args(args)
    except UsageError as exc:
        return _fail(str(exc))
    try:
        sims = SimulatedSensors(interface=args.interface, channel=args.channel, bus_kwargs=bus_kwargs, **kwargs)
    except (ValueError, OSError) as exc:
        return _fail(str(exc))

    # The technician's actions are what a user of `toecan sim` wants to see.
    action_log = logging.getLogger("toecan.simnode")
    if action_log.getEffectiveLevel() > logging.INFO:
        action_log.setLevel(logging.INFO)

    stop = threading.Event()
    received: list[str] = []

    def on_signal(name: str) -> None:
        received.append(name)
        stop.set()

    with stop_on_signals((signal.SIGINT, signal.SIGTERM), on_signal):
        try:
            sims.start()
        except Exception as exc:  # the bus could not be opened or configured
            if args.interface is None and args.channel is None:
                hint = " (no --interface/--channel given: python-can looked in ~/.canrc, CAN_INTERFACE, CAN_CHANNEL)"
            else:
                hint = ""
            return _fail(f"cannot start on the CAN bus: {type(exc).__name__}: {exc}{hint}", EXIT_FAILURE)
        print(f"toecan sim: {sims.describe()}", flush=True)
        try:
            deadline = None if args.duration is None else time.monotonic() + args.duration
            while not stop.is_set():
                left = 0.5 if deadline is None else min(0.5, deadline - time.monotonic())
                if left <= 0:
                    break
                stop.wait(left)
        finally:
            sims.stop()
    why = f" ({received[0]})" if received else ""
    print(f"toecan sim: stopped{why}", flush=True)
    return EXIT_OK
