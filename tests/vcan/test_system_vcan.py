"""The whole system across processes on real SocketCAN (vcan), as a garage would run it (issue 5, item 2).

``toecan sim`` (the four wheel sensors) and ``toecan master --operator sim
--json`` run as separate processes; can-utils' ``candump -L`` records the
bus; ``cantools decode`` and ``toecan dump`` read that record with no toecan
state shared. One full procedure (``procedure_run``, module scope: it takes
most of a minute inside User-Mode Linux) feeds four tests; the injection and
the crash tests start from a copy of its state directory, so their sensors
hold the calibration that procedure stored and the master skips that step.

UML has one CPU, shared by every process of a test (and with the host's
load), and python-can moves only ~1,600 frames/s through it. At 25 Hz SYNC,
a 100 ms heartbeat and 100 Hz simulated IMUs it was saturated: sensors
answered SYNC and SDO late (up to 3.7 s), the master re-anchored wheels and
declared live wheels lost because its receive thread fell behind (see the
report). With one tick thread per ``toecan sim`` and heartbeats judged in
bus time that setting passed four runs here, but on the CI machine a
three-sensor ``toecan sim`` left an SDO unanswered for 4.5 s (four 1 s
attempts) during the mount step. So: 10 Hz SYNC, a 250 ms heartbeat (lost
after 750 ms), 25 Hz simulated IMUs, ``--quick`` windows, and the
"navigation" IMU grade (the 0.02° assertion is about the system, not about
gyro noise).
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import can
import canopen
import pytest

from toecan import testing
from toecan.alignment import WHEELS, truth_result
from toecan.nvm import NodeNvm, NvmStatus
from toecan.protocol import data_path
from toecan.testing import CanUtils
from toecan.testing.bus import BusConfig, FrameWatcher
from toecan.testing.fixtures import SimSensorsHandle
from toecan.testing.processes import CanProcess, ProcessGroup

pytestmark = pytest.mark.vcan

SYNC_HZ = 10
HEARTBEAT_MS = 250  # written by the master to every sensor's 0x1017 (--heartbeat-ms)
HEARTBEAT_S = HEARTBEAT_MS / 1000
MASTER_HEARTBEAT_S = 0.1  # the master device's own 0x1017 (EDS default)
SEED = 11
GRADE = "navigation"
# IMU samples per second of the simulated sensors (the grade's is 100): inside UML four sensors at 100 Hz take
# ~80% of its one CPU and starve the master; at 25 Hz ~30% (measured with /proc/<pid>/stat)
SIM_ARGS = ("--rate-hz", "25")
ACCURACY_DEG = 0.02  # commercial camera aligners: "typically around 0.02°"
RESULT_LSB_DEG = 0.001  # master result PDOs: INTEGER16 in 0.001°
VEHICLE = {
    "name": "system-test",
    "description": "distinct toe and camber on every wheel, clamp runout on every wheel",
    "toe_deg": {"FL": 0.11, "FR": 0.07, "RL": 0.16, "RR": 0.04},
    "camber_deg": {"FL": -0.62, "FR": -0.41, "RL": -1.13, "RR": -0.88},
    "runout_deg": {"FL": 0.12, "FR": 0.09, "RL": 0.18, "RR": 0.14},
    "caster_deg": {"FL": 6.2, "FR": 5.7},
    "sai_deg": {"FL": 12.9, "FR": 12.3},
}
TRUTH = truth_result(VEHICLE["toe_deg"], VEHICLE["camber_deg"])
DBC = str(data_path("dbc/toecan.dbc"))
PROBE_ID = 0x7FF  # candump is recording once it logged this frame


# ----------------------------------------------------------------------------- helpers
wait_until = partial(testing.wait_until, timeout_s=30.0, poll_s=0.05)  # this file's default


def master_argv(channel: str, *extra: str) -> list[str]:
    return [sys.executable, "-m", "toecan", "master", "--interface", "socketcan", "--channel", channel,
            "--operator", "sim", "--json", "--quick", "--sync-hz", str(SYNC_HZ), "--heartbeat-ms", str(HEARTBEAT_MS),
            *extra]


def json_objects(process: CanProcess, after: int = 0) -> list[dict[str, Any]]:
    """The JSON objects the process printed (its log lines start with '[' or a timestamp, never '{')."""
    return [json.loads(line) for line in process.lines[after:] if line.startswith("{")]


def assert_alignment_close(measured: dict[str, Any], tolerance_deg: float, what: str) -> None:
    """Every toe, camber, total toe and the thrust angle valid and within ``tolerance_deg`` of the truth."""
    expected = {("toe_deg", w): TRUTH.toe_deg[w] for w in WHEELS}
    expected |= {("camber_deg", w): TRUTH.camber_deg[w] for w in WHEELS}
    expected |= {("total_toe_deg", a): TRUTH.total_toe_deg[a] for a in ("front", "rear")}
    errors = {}
    for (name, key), truth in expected.items():
        assert measured["valid"][name][key] is True, f"{what}: {name}.{key} not valid"
        errors[f"{name}.{key}"] = measured[name][key] - truth
    assert measured["valid"]["thrust_angle_deg"] is True, f"{what}: thrust angle not valid"
    errors["thrust_angle_deg"] = measured["thrust_angle_deg"] - TRUTH.thrust_angle_deg
    worst = max(errors, key=lambda k: abs(errors[k]))
    assert abs(errors[worst]) <= tolerance_deg, f"{what}: {worst} off by {errors[worst]:+.4f}° ({errors})"


def reading_lines(master: CanProcess, after: int = 0) -> list[dict[str, Any]]:
    return [o for o in json_objects(master, after) if o.get("type") == "reading"]


def event_lines(master: CanProcess, after: int = 0) -> list[dict[str, Any]]:
    return [o for o in json_objects(master, after) if o.get("type") == "event"]


def wait_for_event(master: CanProcess, kind: str, wheel: str | None = None, *, after: int = 0,
                   text: str = "", timeout_s: float = 30.0) -> dict[str, Any]:
    def found() -> dict[str, Any] | None:
        for ev in event_lines(master, after):
            if ev["kind"] == kind and (wheel is None or ev["wheel"] == wheel) and text in ev["message"]:
                return ev
        assert master.running, f"the master ended while waiting for {kind}\n{master.describe()}"
        return None

    return wait_until(found, f"event {kind} {wheel or ''} {text!r}", timeout_s=timeout_s)


def wait_for_reading(master: CanProcess, ok: Callable[[dict[str, Any]], bool], what: str, *, after: int = 0,
                     timeout_s: float = 30.0) -> dict[str, Any]:
    def found() -> dict[str, Any] | None:
        for r in reading_lines(master, after):
            if ok(r):
                return r
        assert master.running, f"the master ended while waiting for {what}\n{master.describe()}"
        return None

    return wait_until(found, what, timeout_s=timeout_s)


def all_valid(reading: dict[str, Any]) -> bool:
    return all(reading["wheels"][w]["valid"] for w in WHEELS)


def end_live_master(master: CanProcess, timeout_s: float = 60.0) -> dict[str, Any]:
    """SIGTERM ends ``--live`` like Ctrl-C: the master prints its report line and exits 0."""
    assert master.running and master.pid is not None, master.describe()
    os.killpg(master.pid, signal.SIGTERM)
    assert master.wait(timeout_s=timeout_s) == 0, master.describe()
    reports = [o for o in json_objects(master) if o.get("type") == "report"]
    assert len(reports) == 1, master.describe()
    return reports[0]


def assert_no_traceback(*processes: CanProcess) -> None:
    for p in processes:
        assert "Traceback" not in p.output, p.describe(tail_lines=200)


@dataclass(frozen=True)
class ResultSet:
    """One set of master result PDOs (0x190, 0x290, 0x390 after one SYNC), physical values from cantools."""

    t_s: float
    toe: dict[str, float | None]
    camber: dict[str, float | None]
    totals: dict[str, Any]


_LINE = re.compile(r"^\((?P<t>[\d.]+)\)\s+\S+\s+(?P<id>[0-9A-F]+)#\S*\s+::\s+(?P<msg>\w+)\((?P<sig>.*)\)$")


def cantools_result_sets(log: Path) -> list[ResultSet]:
    """The master's result sets in a candump -L log, decoded by the cantools CLI with dbc/toecan.dbc.

    The device sends a set as 0x190, 0x290, 0x390 in that order (one latched set); a slow machine can
    let the next SYNC pass between them, so a set is the 0x190 and 0x290 seen since the last 0x390.
    """
    with log.open("rb") as stdin:
        out = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line", DBC], stdin=stdin,
                             capture_output=True, text=True, timeout=120, check=True).stdout
    sets: list[ResultSet] = []
    pending: dict[str, dict[str, Any]] = {}
    for line in out.splitlines():
        m = _LINE.match(line)
        if m is None or m["msg"] not in ("Master_Toe", "Master_Camber", "Master_Totals"):
            continue
        signals: dict[str, Any] = {}
        for part in m["sig"].split(", "):
            name, value = part.split(": ")
            signals[name] = None if value == "not available" else float(value.removesuffix(" deg"))
        pending[m["msg"]] = signals
        if m["msg"] == "Master_Totals":
            assert set(pending) == {"Master_Toe", "Master_Camber", "Master_Totals"}, f"incomplete set at {line}"
            toe, camber = pending["Master_Toe"], pending["Master_Camber"]
            sets.append(ResultSet(float(m["t"]), {w: toe[f"Toe{w}"] for w in WHEELS},
                                  {w: camber[f"Camber{w}"] for w in WHEELS}, signals))
            pending = {}
    return sets


_DB: Any = None


def frames_to_result_sets(messages: list[Any]) -> list[ResultSet]:
    """The result sets in frames received live (python-can messages), decoded with cantools' Python API."""
    global _DB
    if _DB is None:
        import cantools

        _DB = cantools.database.load_file(DBC)
    sets: list[ResultSet] = []
    pending: dict[int, dict[str, Any]] = {}
    for m in messages:
        if m.arbitration_id not in (0x190, 0x290, 0x390):
            continue
        raw = _DB.decode_message(m.arbitration_id, bytes(m.data), decode_choices=False, scaling=False)
        pending[m.arbitration_id] = {k: (None if v == -32768 else v * RESULT_LSB_DEG) if k.startswith(("Toe", "Camber",
                                     "Total", "Thrust")) else v for k, v in raw.items()}
        if m.arbitration_id == 0x390 and {0x190, 0x290} <= set(pending):
            toe, camber = pending[0x190], pending[0x290]
            sets.append(ResultSet(m.timestamp, {w: toe[f"Toe{w}"] for w in WHEELS},
                                  {w: camber[f"Camber{w}"] for w in WHEELS}, pending[0x390]))
            pending = {}
    return sets


def assert_bus_results_close(s: ResultSet, what: str) -> None:
    """A result set as a lift controller reads it: measuring, every value valid and within the accuracy."""
    assert s.totals["Measuring"] == 1, f"{what}: not measuring ({s.totals})"
    for w in WHEELS:
        assert s.totals[f"Valid{w}"] == 1, f"{what}: {w} not valid ({s.totals})"
        assert s.toe[w] == pytest.approx(TRUTH.toe_deg[w], abs=ACCURACY_DEG), f"{what}: toe {w}"
        assert s.camber[w] == pytest.approx(TRUTH.camber_deg[w], abs=ACCURACY_DEG), f"{what}: camber {w}"
    assert s.totals["TotalToeFront"] == pytest.approx(TRUTH.total_toe_deg["front"], abs=ACCURACY_DEG), what
    assert s.totals["ThrustAngle"] == pytest.approx(TRUTH.thrust_angle_deg, abs=ACCURACY_DEG), what


def log_times(log: Path, can_id: str) -> list[float]:
    """Timestamps of the frames with this id (hex, as candump writes it) in a candump -L log."""
    times = []
    for line in log.read_text().splitlines():
        t, _, frame = line.split()
        if frame.split("#")[0] == can_id:
            times.append(float(t.strip("()")))
    return times


# ----------------------------------------------------------------------------- one full procedure
@dataclass(frozen=True)
class ProcedureRun:
    report: dict[str, Any]
    log: Path
    state_dir: Path
    master: CanProcess
    sims: CanProcess
    candump: CanProcess


@pytest.fixture(scope="module")
def procedure_run(vcan_channel: str, can_utils: CanUtils, tmp_path_factory: pytest.TempPathFactory
                  ) -> Iterator[ProcedureRun]:
    """candump -L recording; toecan sim (4 sensors); toecan master --operator sim --json to its end."""
    tmp = tmp_path_factory.mktemp("system")
    vehicle = tmp / "vehicle.json"
    vehicle.write_text(json.dumps(VEHICLE))
    bus_config = BusConfig("socketcan", vcan_channel)
    log = tmp / "candump.log"
    group = ProcessGroup()
    try:
        with bus_config.open() as bus:
            probe = can.Message(arbitration_id=PROBE_ID, data=b"", is_extended_id=False)

            def recording() -> bool:
                bus.send(probe)
                return log.exists() and f"{PROBE_ID:03X}#" in log.read_text()

            candump = group.start(["sh", "-c", 'exec "$0" -L "$1" > "$2"', can_utils.candump, vcan_channel,
                                   str(log)], name="candump", ready=recording, ready_timeout_s=30)
        sims = SimSensorsHandle(bus_config, wheels=WHEELS, node_ids={w: i + 1 for i, w in enumerate(WHEELS)},
                                state_dir=tmp / "state",
                                options={"vehicle": vehicle, "grade": GRADE, "seed": SEED, "extra_args": SIM_ARGS},
                                processes=group).start()
        assert sims.process is not None
        master = group.start(master_argv(vcan_channel, "--caster"), name="toecan-master")  # and the caster sweep
        status = master.wait(timeout_s=300)
        assert status == 0, group.describe()
        reports = json_objects(master)
        assert len(reports) == 1, master.describe()
        sims.stop()  # SIGTERM: the sensors save where they are; the copies below start from there
        candump.stop()
        yield ProcedureRun(reports[0], log, tmp / "state", master, sims.process, candump)
    finally:
        group.stop_all()


def test_master_json_is_within_0_02_deg_of_the_vehicle_truth(procedure_run: ProcedureRun) -> None:
    report = procedure_run.report
    print(procedure_run.master.describe(tail_lines=40))  # shown when the test fails
    assert_alignment_close(report["measured"], ACCURACY_DEG, "toecan master --json")
    # the truth the master read back from the sensors' 0x5F01 is the vehicle file's (REAL32)
    for w in WHEELS:
        assert report["truth"]["toe_deg"][w] == pytest.approx(VEHICLE["toe_deg"][w], abs=1e-6)
        assert report["truth"]["camber_deg"][w] == pytest.approx(VEHICLE["camber_deg"][w], abs=1e-6)
    meta = report["meta"]
    assert meta["calibrated"] == list(WHEELS) and meta["runout_compensated"] is True
    assert meta["sync_mode"] == "observed"  # the SYNC of the kernel's broadcast manager comes back to the master
    assert meta["bus"]["malformed_frames"] == 0 and meta["bus"]["unknown_ids"] == {}  # the probe came before it
    assert all(n["alive"] and n["calibrated"] and n["losses"] == 0 for n in meta["nodes"].values()), meta["nodes"]
    assert_no_traceback(procedure_run.master, procedure_run.sims)


def test_the_caster_sweep_across_processes_reaches_the_json_and_tpdo4(procedure_run: ProcedureRun) -> None:
    """The sweep (issue 15) run by the master's sim operator on the sensors of another process: caster, SAI and
    included angle in the JSON beside the truth the sensors were given, and the same caster and SAI on the bus
    (TPDO4 0x490, decoded by cantools from the candump record)."""
    report = procedure_run.report
    m, t = report["measured"], report["truth"]
    from toecan.sim import Vehicle

    vehicle = Vehicle.from_json(VEHICLE)
    for w in ("FL", "FR"):  # the sensors' truth, against the thrust line as toecan reports it
        assert (t["caster_deg"][w], t["sai_deg"][w]) == pytest.approx(vehicle.steering_truth(w), abs=1e-4)
        for name in ("caster_deg", "sai_deg", "included_angle_deg"):
            assert m["valid"][name][w] is True, (name, w)
            assert m[name][w] == pytest.approx(t[name][w], abs=0.2), (name, w)  # accuracy: tests/test_demo.py
    assert report["meta"]["caster_sweep"]["method"] == "camber_change"
    with procedure_run.log.open("rb") as stdin:
        out = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line", DBC], stdin=stdin,
                             capture_output=True, text=True, timeout=120, check=True).stdout
    steering = [dict(part.split(": ") for part in mm["sig"].split(", "))
                for mm in map(_LINE.match, out.splitlines()) if mm is not None and mm["msg"] == "Master_Steering"]
    assert steering and steering[0]["CasterFL"] == "not available"  # before the sweep
    last = steering[-1]
    for w in ("FL", "FR"):
        assert float(last[f"Caster{w}"].removesuffix(" deg")) == pytest.approx(m["caster_deg"][w], abs=6e-4)
        assert float(last[f"Sai{w}"].removesuffix(" deg")) == pytest.approx(m["sai_deg"][w], abs=6e-4)


def test_candump_log_decoded_by_cantools_carries_the_json_result(procedure_run: ProcedureRun) -> None:
    sets = cantools_result_sets(procedure_run.log)
    assert len(sets) > 10, "the master published no result PDOs on the bus"
    counter = procedure_run.report["meta"].get("bus_result_counter")
    assert counter is not None, "the master's JSON does not say which result set on the bus it reports"
    final = sets[-1]
    # the master's last result set on the bus is the one its JSON reports, flagged "measuring"
    assert final.totals["ResultCounter"] == counter
    assert final.totals["Measuring"] == 1
    assert all(final.totals[f"Valid{w}"] == 1 for w in WHEELS)
    measured = procedure_run.report["measured"]
    # the JSON rounds to 1e-5°, a grid the half-LSB bounds lie on: still within half an LSB of the bus value
    half_lsb = RESULT_LSB_DEG / 2 + 1e-9
    for w in WHEELS:
        assert final.toe[w] == pytest.approx(measured["toe_deg"][w], abs=half_lsb), f"toe {w}"
        assert final.camber[w] == pytest.approx(measured["camber_deg"][w], abs=half_lsb), f"camber {w}"
    assert final.totals["TotalToeFront"] == pytest.approx(measured["total_toe_deg"]["front"], abs=half_lsb)
    assert final.totals["TotalToeRear"] == pytest.approx(measured["total_toe_deg"]["rear"], abs=half_lsb)
    assert final.totals["ThrustAngle"] == pytest.approx(measured["thrust_angle_deg"], abs=half_lsb)
    # before the measurement the results were honest: no value without its validity bit
    for s in sets:
        for w in WHEELS:
            assert (s.toe[w] is None) == (s.totals[f"Valid{w}"] == 0) == (s.camber[w] is None)
    assert any(s.totals["Measuring"] == 0 for s in sets)  # calibration, zeroing, mounting: not measuring
    counters = [int(s.totals["ResultCounter"]) for s in sets]
    assert all((b - a) % 256 == 1 for a, b in zip(counters, counters[1:])), "result sets lost or repeated"


def test_toecan_dump_reads_the_candump_log(procedure_run: ProcedureRun) -> None:
    log = procedure_run.log
    lines = log.read_text().splitlines()
    out = subprocess.run([sys.executable, "-m", "toecan", "dump", "--json", str(log)], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0 and out.stderr == "", out.stderr
    objects = [json.loads(line) for line in out.stdout.splitlines()]
    frames, summary = objects[:-1], objects[-1]["summary"]
    assert len(frames) == len(lines) and summary["bus"]["frames"] == len(lines)
    assert [f["data"] for f in frames[-50:]] == [ln.split("#")[1] for ln in lines[-50:]]
    # its decode of the last result set is cantools' (the same DBC, another decoder)
    final = cantools_result_sets(log)[-1]
    last = {f["id_hex"]: f["signals"] for f in frames if f["id_hex"] in ("190", "290", "390")}
    assert {w: last["190"][f"Toe{w}"] for w in WHEELS} == pytest.approx(final.toe, abs=1e-9)
    assert {w: last["290"][f"Camber{w}"] for w in WHEELS} == pytest.approx(final.camber, abs=1e-9)
    assert last["390"]["ResultCounter"] == final.totals["ResultCounter"]
    # its summary: the four sensors and the master, every sensor PDO counter without a gap
    nodes = summary["nodes"]
    for node_id in ("1", "2", "3", "4"):
        node = nodes[node_id]
        assert node["name"] == WHEELS[int(node_id) - 1] and node["bootups"] == 1
        for cob in (f"18{node_id}", f"28{node_id}"):
            assert node["pdos"][cob]["lost"] == 0 and node["pdos"][cob]["frames"] > 100, node["pdos"]
    assert nodes["16"]["pdos"]["390"]["gaps"] == 0
    assert summary["sync_frames"] == len(log_times(log, "080"))


def test_sync_and_heartbeats_come_from_the_kernel_broadcast_manager(procedure_run: ProcedureRun) -> None:
    """The master's SYNC and every node's heartbeat are python-can send_periodic tasks: on SocketCAN the
    kernel's broadcast manager (CAN_BCM) sends them, so their timing holds however busy Python is."""
    log = procedure_run.log
    for can_id, period_s in [("080", 1 / SYNC_HZ), *[(f"70{n}", HEARTBEAT_S) for n in (1, 2, 3, 4)],
                             ("710", MASTER_HEARTBEAT_S)]:
        times = log_times(log, can_id)
        gaps = [b - a for a, b in zip(times, times[1:])]
        assert len(gaps) > 50, f"{can_id}: only {len(times)} frames"
        median = statistics.median(gaps)
        print(f"0x{can_id}: {len(times)} frames, median period {median * 1e3:.2f} ms, max {max(gaps) * 1e3:.1f} ms")
        assert median == pytest.approx(period_s, rel=0.02), can_id


# ----------------------------------------------------------------------------- measuring from a stored calibration
def copy_state(run: ProcedureRun, tmp_path: Path) -> Path:
    """The sensors' non-volatile memory (their calibration) and worlds as the full procedure left them."""
    state = tmp_path / "state"
    shutil.copytree(run.state_dir, state)
    return state


def start_live_master(can_processes: ProcessGroup, channel: str) -> tuple[CanProcess, dict[str, Any]]:
    """``toecan master --live`` from stored calibrations; returns it and its first reading with four valid wheels."""
    master = can_processes.start(master_argv(channel, "--live"), name="toecan-master")
    first = wait_for_reading(master, all_valid, "a live reading with all four wheels valid", timeout_s=240)
    configured = [e for e in event_lines(master) if e["kind"] == "node-configured"]
    assert sorted(e["wheel"] for e in configured) == sorted(WHEELS), master.describe()
    assert all("stored calibration restored" in e["message"] for e in configured), configured
    assert not [e for e in event_lines(master) if e["kind"] == "calibration-stored"]  # calibration skipped
    return master, first


# (cansend frame, what the master should make of it)
INJECTED = [
    ("181#0102", "malformed"),  # FL TPDO1 (Euler angles), 2 bytes instead of 8
    ("282#01020304050607", "malformed"),  # FR TPDO2 (acceleration), 7 bytes
    ("183#", "malformed"),  # RL TPDO1, empty
    ("123#1122", "unknown"),  # not part of the contract
    ("18A#0000000000000000", "unknown"),  # TPDO1 of a node id that is no wheel
    ("1ABCDEF0#DEADBEEF", "unknown"),  # an extended id
    ("701#00", "bogus boot-up"),  # a boot-up of FL while FL stays OPERATIONAL
    ("610#4000600000000000", "SDO upload of 0x6000 from the master's device: no such object"),
    ("601#4000300000000000", "SDO upload of 0x3000 from sensor FL: no such object (not the master's business)"),
]


def test_injected_frames_are_counted_and_reported_and_the_results_stand(
    procedure_run: ProcedureRun, vcan_channel: str, sim_sensors, can_processes: ProcessGroup, can_utils: CanUtils,
    can_bus_config: BusConfig, tmp_path: Path,
) -> None:
    vehicle = tmp_path / "vehicle.json"
    vehicle.write_text(json.dumps(VEHICLE))
    sims = sim_sensors("FL,FR,RL,RR", vehicle=vehicle, grade=GRADE, seed=SEED, extra_args=SIM_ARGS,
                       state_dir=copy_state(procedure_run, tmp_path))
    master, before = start_live_master(can_processes, vcan_channel)
    mark = master.line_count()
    # what a lift controller sees: the master's result PDOs (kernel-filtered), and the SDO answers
    with FrameWatcher(can_bus_config, [0x190, 0x290, 0x390]) as results, \
            FrameWatcher(can_bus_config, [0x590, 0x581]) as answers:
        for frame, _ in INJECTED:
            subprocess.run([can_utils.cansend, vcan_channel, frame], check=True, timeout=30)
        # the SDO servers answer with abort 0x06020000 "object does not exist"
        assert bytes(answers.wait_for(0x590, timeout_s=10).data) == bytes.fromhex("8000600000000206")
        assert bytes(answers.wait_for(0x581, timeout_s=10).data) == bytes.fromhex("8000300000000206")
        bogus = wait_for_event(master, "node-boot", "FL", after=mark, text="bogus")
        after = wait_for_reading(master, lambda r: all_valid(r) and r["t_s"] > bogus["t_s"],
                                 "a valid reading after the injected frames", after=mark)
        wait_until(lambda: [s for s in frames_to_result_sets(results.frames())
                            if s.t_s > after["t_s"] and s.totals["ValidFL"] == 1], "a result set after it")
        assert sims.process is not None and sims.process.running and master.running  # nothing crashed
        assert {m.arbitration_id for m in results.frames()} == {0x190, 0x290, 0x390}  # the kernel filter
        # after the master's valid reading that followed the garbage (not after this process's clock: inside
        # UML the SDO answers above can reach it later than the master's next result set)
        on_bus = [s for s in frames_to_result_sets(results.frames()) if s.t_s > after["t_s"]]
    report = end_live_master(master)
    assert_bus_results_close(on_bus[-1], "the last result PDOs after the injected frames")

    bus = report["meta"]["bus"]
    assert bus["malformed_ids"] == {"0x181": 1, "0x282": 1, "0x183": 1}
    assert bus["malformed_frames"] == 3
    assert bus["unknown_ids"] == {"0x123": 1, "0x18A": 1, "0x1ABCDEF0": 1}
    assert bus["unknown_frames"] == 3
    nodes = report["meta"]["nodes"]
    assert nodes["FL"]["bogus_boots"] == 1 and nodes["FL"]["boots"] == 0  # not taken for a reboot
    assert all(n["alive"] and n["calibrated"] and n["losses"] == 0 for n in nodes.values()), nodes
    # the results stand: valid, within the accuracy, and what they were before the garbage
    assert_alignment_close(report["measured"], ACCURACY_DEG, "report after the injected frames")
    assert_alignment_close(after["result"], ACCURACY_DEG, "live reading after the injected frames")
    for w in WHEELS:  # within 3σ of the difference, from the σ both readings state (~0.015° here)
        a, b = after["result"], before["result"]
        sigma = math.hypot(a["sigma"]["toe_deg"][w], b["sigma"]["toe_deg"][w])
        assert abs(a["toe_deg"][w] - b["toe_deg"][w]) <= 3 * sigma, (w, a["toe_deg"][w], b["toe_deg"][w], sigma)
    assert_no_traceback(master, sims.process)


def test_sensor_killed_mid_measurement_is_lost_then_restored_from_its_nvm(
    procedure_run: ProcedureRun, vcan_channel: str, sim_sensors, can_processes: ProcessGroup,
    can_bus_config: BusConfig, tmp_path: Path,
) -> None:
    vehicle = tmp_path / "vehicle.json"
    vehicle.write_text(json.dumps(VEHICLE))
    state = copy_state(procedure_run, tmp_path)
    common = {"vehicle": vehicle, "grade": GRADE, "seed": SEED, "state_dir": state, "extra_args": SIM_ARGS}
    fl = sim_sensors("FL", node_ids=[1], **common)  # its own process: the one that crashes
    others = sim_sensors("FR,RL,RR", **common)
    stored = NodeNvm(1, state).load()
    assert stored.status is NvmStatus.OK and stored.parameters[(0x2200, 8)] == 1, stored  # the procedure's calibration
    master, _ = start_live_master(can_processes, vcan_channel)

    # what a lift controller sees: the master device's EMCY and result PDOs (kernel-filtered)
    with FrameWatcher(can_bus_config, [0x090, 0x190, 0x290, 0x390]) as bus:
        # SIGKILL mid-measurement: no clean shutdown; the kernel drops its broadcast-manager heartbeat task
        with FrameWatcher(can_bus_config, [0x701]) as heartbeats:  # only FL's heartbeat
            wait_until(lambda: len(heartbeats.frames()) >= 3, "FL's heartbeats")
            mark = master.line_count()
            t_kill = time.time()
            fl.kill()
            lost = wait_for_event(master, "node-lost", "FL", after=mark, timeout_s=10)
            # the last one it sent (a heartbeat can slip out between t_kill and the kill itself)
            last_hb = max(m.timestamp for m in heartbeats.frames())
            assert {m.arbitration_id for m in heartbeats.frames()} == {0x701}
        silent_s = lost["t_s"] - last_hb
        print(f"FL lost {silent_s:.3f} s after its last heartbeat ({lost['t_s'] - t_kill:.3f} s after the kill)")
        # declared after 3 silent periods, never before; one period of slack for the scheduling inside UML
        assert 3 * HEARTBEAT_S - 0.02 <= silent_s <= 4 * HEARTBEAT_S, lost
        invalid = wait_for_reading(master, lambda r: r["t_s"] > lost["t_s"], "a reading after the loss", after=mark)
        assert invalid["wheels"]["FL"]["valid"] is False and "lost" in invalid["wheels"]["FL"]["reasons"]
        assert invalid["result"]["valid"]["toe_deg"]["FL"] is False and invalid["result"]["toe_deg"]["FL"] is None
        assert not any("lost" in invalid["wheels"][w]["reasons"] for w in ("FR", "RL", "RR")), invalid["wheels"]

        # restarted with the same state directory: boot-up, re-configured, calibration from its NVM, valid again
        mark = master.line_count()
        fl.restart()
        configured = wait_for_event(master, "node-configured", "FL", after=mark, timeout_s=60)
        assert "stored calibration restored" in configured["message"]
        wait_for_event(master, "node-returned", "FL", after=mark)
        back = wait_for_reading(master, lambda r: all_valid(r) and r["t_s"] > configured["t_s"],
                                "FL valid again", after=mark, timeout_s=60)
        assert_alignment_close(back["result"], ACCURACY_DEG, "live reading after FL's restart")
        wait_until(lambda: [s for s in frames_to_result_sets(bus.frames()) if s.t_s > back["t_s"]
                            and s.totals["ValidFL"] == 1], "FL valid again in the result PDOs")
    report = end_live_master(master)
    fl_node = report["meta"]["nodes"]["FL"]
    assert (fl_node["losses"], fl_node["boots"], fl_node["calibrated"]) == (1, 1, True), fl_node
    assert_alignment_close(report["measured"], ACCURACY_DEG, "report after FL's restart")

    # on the bus: EMCY 0x8130 (heartbeat; node 1 in byte 3) at the loss, EMCY 0x0000 once FL is back; in
    # between FL's validity bit is cleared and its values are "not available", never stale
    emcy = [(m.timestamp, bytes(m.data)) for m in bus.frames(0x090)]
    losses = [(t, d[3]) for t, d in emcy if d[:2] == b"\x30\x81"]
    assert [node for _, node in losses] == [1] and losses[0][0] >= t_kill, emcy
    assert any(d[:2] == b"\x00\x00" and t > losses[0][0] for t, d in emcy), emcy
    sets = frames_to_result_sets(bus.frames())
    gone = [s for s in sets if lost["t_s"] + 0.5 < s.t_s < configured["t_s"]]  # 0.5 s: a set latched just before
    assert gone and all(s.totals["ValidFL"] == 0 and s.toe["FL"] is None and s.camber["FL"] is None for s in gone)
    assert_bus_results_close(sets[-1], "the last result PDOs after FL's restart")

    # the restarted sensor serves the calibration its non-volatile memory held before the crash (a client
    # of our own only now: a Notifier in this process during the run would load the one CPU of UML)
    network = canopen.Network()
    network.connect(**can_bus_config.bus_kwargs())
    try:
        node = network.add_node(1, str(data_path("eds/toe_sensor.eds")))
        node.sdo.RESPONSE_TIMEOUT = 3.0
        for sub in range(1, 9):
            assert node.sdo[0x2200][sub].raw == stored.parameters[(0x2200, sub)], sub
        assert node.sdo[0x1001].raw == 0  # no EMCY 0xFF01: the state file was intact
    finally:
        network.disconnect()
    assert_no_traceback(master, others.process)
