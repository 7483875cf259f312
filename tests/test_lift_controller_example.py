"""examples/lift_controller.py across processes: toecan sim, toecan master --operator lift-controller, the PLC script.

The only thing driving the alignment is the example (canopen and
eds/toe_master.eds); the results it reads by SDO and takes from the result
TPDOs must equal the simulated truth (examples/car.json) within 0.02°. The
service then stops on SIGTERM with exit status 0, its log plain lines.
"""

from __future__ import annotations

import json
import os
import random
import re
import signal
import sys
from pathlib import Path

import pytest

from toecan.alignment import WHEELS, truth_result
from toecan.sim import Vehicle
from toecan.testing.processes import CanProcess

REPO = Path(__file__).resolve().parents[1]
CAR = REPO / "examples" / "car.json"
EXAMPLE = REPO / "examples" / "lift_controller.py"
# udp_multicast: every process handles every frame in Python; on the shared 2-core machine the slower bus the
# README gives for loaded machines (see test_udp_multicast)
LOAD_TOLERANT = ("--sync-hz", "25", "--heartbeat-ms", "500")
ANSI = re.compile(r"\x1b\[")


def _group_and_port() -> tuple[str, int]:
    r = random.Random(os.getpid() ^ int.from_bytes(os.urandom(4), "little"))
    return f"239.74.{r.randrange(1, 255)}.{r.randrange(1, 255)}", r.randrange(40000, 49000)


def _check_results(d: dict, vehicle: Vehicle) -> None:
    truth = truth_result(vehicle.toe_deg, vehicle.camber_deg)
    assert d["state"] == "done", d
    sdo, pdo = d["sdo"], d["pdo"]
    assert sdo["validity"] == 0xFF and pdo["0x390"]["0x2003sub0"] == 0xFF
    for i, w in enumerate(WHEELS, start=1):
        assert sdo[f"Toe {w}"] == pytest.approx(vehicle.toe_deg[w], abs=0.02), (w, sdo)
        assert sdo[f"Camber {w}"] == pytest.approx(vehicle.camber_deg[w], abs=0.02), (w, sdo)
        assert pdo["0x190"][f"0x2000sub{i}"] * 0.001 == pytest.approx(vehicle.toe_deg[w], abs=0.02), (w, pdo)
        assert pdo["0x290"][f"0x2001sub{i}"] * 0.001 == pytest.approx(vehicle.camber_deg[w], abs=0.02), (w, pdo)
    for sub, key, value in ((1, "Total toe front", truth.total_toe_deg["front"]),
                            (2, "Total toe rear", truth.total_toe_deg["rear"]),
                            (3, "Thrust angle", truth.thrust_angle_deg)):
        assert sdo[key] == pytest.approx(value, abs=0.02)
        assert pdo["0x390"][f"0x2002sub{sub}"] * 0.001 == pytest.approx(value, abs=0.02)


def run_three(bus_args: list[str], env: dict[str, str], tmp_path: Path, extra_master: tuple[str, ...] = (),
              extra_sim: tuple[str, ...] = (), extra_plc: tuple[str, ...] = ()) -> float:
    """sim, the service and the example on one bus; checks the results, the clean stop; the example's time (s)."""
    vehicle = Vehicle.from_json(CAR)
    sim = CanProcess([sys.executable, "-m", "toecan", "sim", *bus_args, "--vehicle", str(CAR), "--seed", "7",
                      "--state-dir", str(tmp_path / "state"), *extra_sim],
                     name="toecan sim", env=env, ready=r"toecan sim: 4 sensors up", ready_timeout_s=60.0)
    master = CanProcess([sys.executable, "-m", "toecan", "master", *bus_args, "--operator", "lift-controller",
                         "--quick", *extra_master],
                        name="toecan master", env=env, ready=r"toecan master: ready", ready_timeout_s=120.0,
                        stop_timeout_s=30.0)
    plc = CanProcess([sys.executable, str(EXAMPLE), *bus_args, "--simulate", "--timeout", "400",
                      *extra_plc],
                     name="lift_controller.py", env=env)
    with sim:
        with master:
            with plc:
                rc = plc.wait(timeout_s=450.0)
                out = plc.output
            assert rc == 0, out + "\n" + master.describe() + "\n" + sim.describe()
            master_rc = master.stop()  # SIGTERM: a clean stop
            log = master.output
    d = json.loads(next(line for line in out.splitlines() if line.startswith("{")))
    _check_results(d, vehicle)
    assert master_rc == 0 and not master.killed, log
    assert "toecan master: stopped (SIGTERM)" in log
    assert not ANSI.search(log), "colour codes in a log that is not a terminal"
    assert "[prompt]" in log and "[step-done] measure" in log
    print(f"a whole alignment through examples/lift_controller.py: {d['elapsed_s']} s")
    return float(d["elapsed_s"])


@pytest.mark.slow
def test_the_example_plc_runs_a_whole_alignment_across_processes_over_udp_multicast(tmp_path: Path) -> None:
    group, port = _group_and_port()
    env = {"CAN_CONFIG": json.dumps({"port": port})}
    run_three(["-i", "udp_multicast", "-c", group], env, tmp_path, LOAD_TOLERANT)


@pytest.mark.slow
def test_the_example_plc_as_nmt_master_of_a_managed_toecan_with_its_heartbeat_consumed(tmp_path: Path) -> None:
    """The other set-up: the PLC (the example, --nmt-master) starts the nodes and grants 0x3007's requests;
    toecan (--nmt managed) sends no NMT and consumes the PLC's heartbeat."""
    group, port = _group_and_port()
    env = {"CAN_CONFIG": json.dumps({"port": port})}
    run_three(["-i", "udp_multicast", "-c", group], env, tmp_path,
              (*LOAD_TOLERANT, "--nmt", "managed", "--plc-node-id", "32", "--plc-heartbeat-ms", "2000"),
              extra_plc=("--nmt-master", "--heartbeat-node-id", "32"))


def test_sigterm_while_waiting_for_sensors_exits_0_and_says_so(tmp_path: Path) -> None:
    """No sensors at all: the service keeps serving node 0x10 and waiting; SIGTERM still ends it cleanly."""
    group, port = _group_and_port()
    env = {"CAN_CONFIG": json.dumps({"port": port})}
    master = CanProcess([sys.executable, "-m", "toecan", "master", "-i", "udp_multicast", "-c", group,
                         "--operator", "lift-controller", "--boot-timeout", "1", *LOAD_TOLERANT],
                        name="toecan master", env=env, ready=r"waiting for the sensors", ready_timeout_s=60.0,
                        stop_timeout_s=30.0)
    with master:
        pass
    assert master.returncode == 0 and not master.killed, master.output
    assert "stopped (SIGTERM)" in master.output
    assert master.returncode != -signal.SIGTERM
