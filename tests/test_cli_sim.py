"""``toecan sim``: readiness line, clean shutdown on SIGTERM/SIGINT, vehicle file and flags, clear errors."""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import threading
import uuid
from pathlib import Path

import canopen
import pytest

from toecan.cli import main
from toecan.protocol import data_path
from toecan.testing.bus import BusConfig, FrameWatcher
from toecan.testing.processes import ProcessGroup

READY = r"^toecan sim: \d+ sensors? up on "


def toecan_sim(*args: str, env: dict[str, str] | None = None, timeout_s: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "toecan", "sim", *args],
        capture_output=True, text=True, timeout=timeout_s, env={**os.environ, **(env or {})},
    )


def channel() -> str:
    return f"toecan-cli-{uuid.uuid4().hex[:8]}"


def test_runs_prints_its_readiness_line_and_stops_by_itself(tmp_path: Path) -> None:
    ch = channel()
    done = toecan_sim("--interface", "virtual", "--channel", ch, "--duration", "0.3", "--state-dir", str(tmp_path))
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == f"toecan sim: 4 sensors up on virtual:{ch} (FL=1 FR=2 RL=3 RR=4)"
    assert lines[-1] == "toecan sim: stopped"
    assert sorted(p.name for p in tmp_path.glob("*.world.json")) == [f"node-{i}.world.json" for i in (1, 2, 3, 4)]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_sigint_shut_down_cleanly_with_exit_0(sig: signal.Signals, can_processes: ProcessGroup) -> None:
    sim = can_processes.start(
        [sys.executable, "-m", "toecan", "sim", "-i", "virtual", "-c", channel(), "--wheels", "FL,RR", "--node-ids", "7,8"],
        name="toecan-sim", ready=READY,
    )
    assert sim.lines[0].endswith("(FL=7 RR=8)")
    assert sim.pid is not None
    os.killpg(sim.pid, sig)
    assert sim.wait(timeout_s=20) == 0
    assert sim.lines[-1] == f"toecan sim: stopped ({sig.name})"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--wheels", "FL,XX"], "unknown wheel(s) XX"),
        (["--grade", "toy"], "unknown IMU grade 'toy'"),
        (["--node-ids", "1,x"], "--node-ids must be comma separated integers"),
        (["--wheels", "FL,FR", "--node-ids", "3,3"], "node ids must be distinct"),
        (["--seed", "-1"], "--seed must be >= 0"),
        (["--vehicle", "/nonexistent/car.json"], "vehicle file /nonexistent/car.json not found"),
    ],
)
def test_bad_arguments_exit_2_with_a_clear_message(args: list[str], message: str,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    # in this process (``python -m toecan`` is ``raise SystemExit(main())``; the next test checks a real
    # process's exit status 2): a child process per case cost 2-3 s of interpreter start-up each
    assert main(["sim", "-i", "virtual", "-c", channel(), *args]) == 2
    out, err = capsys.readouterr()
    assert message in err and "Traceback" not in err
    assert out == ""


def test_bad_vehicle_file_and_missing_bus_configuration(tmp_path: Path) -> None:
    car = tmp_path / "car.json"
    car.write_text(json.dumps({"toe_deg": {"FL": 0, "FR": 0, "RL": 0, "RR": 0}}))
    done = toecan_sim("-i", "virtual", "-c", channel(), "--vehicle", str(car))
    assert done.returncode == 2 and "missing required key 'camber_deg'" in done.stderr
    clean = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    clean["HOME"] = str(tmp_path)  # no ~/.canrc
    done = subprocess.run([sys.executable, "-m", "toecan", "sim", "--duration", "0"], capture_output=True, text=True,
                          timeout=60, env=clean, cwd=tmp_path)
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert "cannot start on the CAN bus" in done.stderr and "CAN_INTERFACE" in done.stderr


def test_vehicle_file_grade_and_the_technician_log(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    car = tmp_path / "car.json"
    car.write_text(json.dumps({
        "toe_deg": {"FL": 0.2, "FR": 0.1, "RL": 0.0, "RR": 0.0},
        "camber_deg": {"FL": -1.0, "FR": -0.5, "RL": 0.0, "RR": 0.0},
        "runout_deg": {"FL": 0.3, "FR": 0.0, "RL": 0.0, "RR": 0.0},
        "imu_grade": "navigation",
    }))
    config = BusConfig("virtual", channel())
    caplog.set_level(logging.INFO, logger="toecan.simnode")
    argv = ["sim", "-i", config.interface, "-c", config.channel, "--wheels", "FL", "--vehicle", str(car),
            "--seed", "9", "--state-dir", str(tmp_path / "state"), "--duration", "3"]
    status: list[int] = []
    with FrameWatcher(config, [0x701]) as watch:
        runner = threading.Thread(target=lambda: status.append(main(argv)))
        runner.start()
        try:
            watch.wait_for(0x701)
            network = canopen.Network()
            network.NOTIFIER_CYCLE = 0.1
            network.connect(**config.bus_kwargs())
            try:
                node = network.add_node(1, str(data_path("eds/toe_sensor_sim.eds")))
                node.sdo.RESPONSE_TIMEOUT = 1.0
                assert [node.sdo[0x5F01][s].raw for s in (1, 2, 3, 4)] == pytest.approx([1, 0.2, -1.0, 0.3], abs=1e-6)
                node.sdo[0x5F00][3].raw = 0.1
                node.sdo[0x5F00][1].raw = 3  # into the fixture
            finally:
                network.disconnect()
        finally:
            runner.join(timeout=30)
    assert status == [0]
    world = json.loads((tmp_path / "state" / "node-1.world.json").read_text())
    assert world["world"]["grade"] == "navigation" and world["world"]["place"]["fixture"] is True
    assert any("technician: place in the reference fixture" in r.getMessage() for r in caplog.records)
