"""Files anyone may have replaced: any content of a state, world or vehicle file is data, never a crash.

Issue 14, "Faults the devices must survive": a state file replaced by deeply
nested JSON let ``RecursionError`` escape ``NodeNvm._read`` (the node booted
with defaults although the backup was good, and every later save failed);
SIGKILL during saves left ``.node-N.json.*.tmp`` files that were never
removed. The same bounded reading holds for the simulator's world file and
the vehicle file ``toecan sim`` reads.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import struct
import subprocess
import sys
import time
from functools import partial
from pathlib import Path
from typing import Iterator

import canopen
import numpy as np
import pytest

from test_node import ScriptedSource
from toecan import testing
from toecan.jsonfile import JsonFileError, parse_json
from toecan.node import WheelSensorNode
from toecan.nvm import NodeNvm, NvmStatus, _digest
from toecan.protocol import data_path
from toecan.sim import Vehicle, VehicleFileError
from toecan.simnode import SimulatedSensorNode
from toecan.testing.bus import BusConfig, FrameWatcher

CAL = {(0x2200, 7): 0.125, (0x2200, 8): 1, (0x1017, 0): 250}
NESTED = "[" * 100_000 + "]" * 100_000  # json.loads alone: RecursionError
wait_until = partial(testing.wait_until, timeout_s=10.0, poll_s=0.01)


def signed_state(node_id: int, parameters: dict[str, object], generation: int = 7) -> str:
    """A state file with a correct checksum (anyone can compute one), holding whatever ``parameters`` says."""
    body: dict[str, object] = {"format": "toecan-nvm", "version": 1, "node_id": node_id, "generation": generation,
                               "saved_at": "", "parameters": parameters}
    body["sha256"] = _digest(body)
    return json.dumps(body)


# ------------------------------------------------------------------------ the bounded reader
def test_the_reader_bounds_nesting_and_turns_every_content_problem_into_a_value_error() -> None:
    with pytest.raises(JsonFileError, match="nested deeper than 32"):
        parse_json(NESTED)
    with pytest.raises(JsonFileError, match="not usable JSON"):
        parse_json("1" * 5000)  # Python refuses int() of more than 4300 digits
    with pytest.raises(JsonFileError, match="not valid JSON"):
        parse_json('{"a": ')
    # brackets inside strings are text, not nesting
    assert parse_json(json.dumps({"note": "[" * 1000 + '\\"{'})) == {"note": "[" * 1000 + '\\"{'}
    assert parse_json("[" * 32 + "]" * 32) == [[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]


# ------------------------------------------------------------------------------ NodeNvm
def test_a_deeply_nested_current_file_falls_back_to_the_backup_and_saving_still_works(tmp_path: Path) -> None:
    nvm = NodeNvm(1, tmp_path)
    nvm.store(CAL)
    nvm.store({**CAL, (0x2200, 7): 0.25})  # generation 2; generation 1 is the backup
    assert nvm.path is not None
    nvm.path.write_text(NESTED)
    loaded = nvm.load()
    assert loaded.status is NvmStatus.BACKUP and loaded.generation == 1 and loaded.parameters == CAL
    assert "nested deeper than" in loaded.problems[0]
    assert nvm.store({(0x1017, 0): 500}) == 2  # numbered after the good backup; the nested file is not kept
    assert nvm.load().status is NvmStatus.OK and nvm.load().parameters == {(0x1017, 0): 500}
    assert json.loads(nvm.backup_path.read_text())["generation"] == 1  # type: ignore[union-attr]


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        (NESTED, "nested deeper than"),
        ("[" * 20 + "x" * (2 << 20), "larger than"),
        (b"\xff\xfe\x00garbage", "not a UTF-8 text file"),
        (signed_state(1, {"2200sub1": 10**400}), "not a finite number"),  # math.isfinite: OverflowError
        (signed_state(1, {"2200sub1": 1.0}, generation=True), "lacks its generation"),  # type: ignore[arg-type]
        ("{" * 40 + "}" * 40, "nested deeper than"),
    ],
)
def test_any_content_without_a_backup_is_reported_and_the_next_save_works(
        tmp_path: Path, content: str | bytes, problem: str) -> None:
    nvm = NodeNvm(1, tmp_path)
    assert nvm.path is not None
    if isinstance(content, bytes):
        nvm.path.write_bytes(content)
    else:
        nvm.path.write_text(content)
    loaded = nvm.load()
    assert loaded.status is NvmStatus.LOST and loaded.parameters == {}
    assert problem in loaded.problems[0]
    assert nvm.store(CAL) == 1
    assert nvm.load().parameters == CAL


def test_stale_temporary_files_of_this_node_are_removed_at_start(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    mine = [tmp_path / ".node-1.json.k2j4h5x_.tmp", tmp_path / ".node-1.json.bak.q9w8e7r6.tmp"]  # mkstemp: 8 characters
    others = [tmp_path / ".node-11.json.abcdefgh.tmp", tmp_path / ".node-2.json.abcdefgh.tmp", tmp_path / "notes.tmp"]
    for p in mine + others:
        p.write_text('{"format": "toecan-nvm"')  # half written
    with caplog.at_level(logging.WARNING, logger="toecan.nvm"):
        nvm = NodeNvm(1, tmp_path)
    assert not any(p.exists() for p in mine) and all(p.exists() for p in others)
    assert "removed 1 temporary file(s)" in caplog.text
    assert nvm.load().status is NvmStatus.EMPTY


_SAVER = """
import sys
from toecan.nvm import NodeNvm
nvm = NodeNvm(1, sys.argv[1])
print("ready", flush=True)
g = 0
while True:
    g += 1
    nvm.store({(0x2200, 7): g / 1024, (0x2200, 8): 1})
"""


def test_sigkill_during_saves_leaves_no_temporary_file_behind_the_next_start(tmp_path: Path) -> None:
    """Kill a saving process repeatedly: each start finds the previous or the new generation, never a mixture,
    and removes what the killed writes left. (A temporary file is planted too, so the test does not depend on
    a kill landing mid-write.)"""
    rng = np.random.default_rng(3)
    for _ in range(6):
        child = subprocess.Popen([sys.executable, "-c", _SAVER, str(tmp_path)], stdout=subprocess.PIPE, text=True)
        try:
            assert child.stdout is not None and child.stdout.readline().strip() == "ready"
            time.sleep(float(rng.uniform(0.05, 0.3)))
        finally:
            child.send_signal(signal.SIGKILL)
            child.wait(timeout=30)
        (tmp_path / ".node-1.json.planted1.tmp").write_text("{")
        nvm = NodeNvm(1, tmp_path)
        assert not list(tmp_path.glob(".node-1.json*.tmp"))
        loaded = nvm.load()
        assert loaded.status in (NvmStatus.OK, NvmStatus.EMPTY), loaded.problems
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


# ----------------------------------------------------------------------- the sensor node
@pytest.fixture
def client(can_bus_config: BusConfig) -> Iterator[tuple[canopen.Network, canopen.Network, FrameWatcher]]:
    watch = FrameWatcher(can_bus_config)
    server, net = canopen.Network(can_bus_config.open()), canopen.Network(can_bus_config.open())
    for n in (server, net):
        n.NOTIFIER_CYCLE = 0.1
        n.connect()
    try:
        yield server, net, watch
    finally:
        net.disconnect()
        server.disconnect()
        watch.close()


def test_a_node_whose_state_file_is_deeply_nested_boots_from_the_backup_with_emcy_ff01_and_saves_again(
        tmp_path: Path, client: tuple[canopen.Network, canopen.Network, FrameWatcher]) -> None:
    server, net, watch = client
    nvm = NodeNvm(1, tmp_path)
    nvm.store({(0x2200, 7): 0.125})
    nvm.store({(0x2200, 7): 0.25})
    assert nvm.path is not None
    nvm.path.write_text(NESTED)
    node = WheelSensorNode(1, ScriptedSource(accel=(0.0, 0.0, 1.0)), state_dir=tmp_path)
    node.start(server)
    try:
        remote = net.add_node(1, str(data_path("eds/toe_sensor.eds")))
        remote.sdo.RESPONSE_TIMEOUT = 3.0
        assert remote.sdo[0x2200][7].raw == 0.125  # the previous generation, not the defaults
        wait_until(lambda: watch.frames(0x81), "the EMCY")
        code, register, info = struct.unpack("<HB5s", bytes(watch.frames(0x81)[0].data))
        assert (code, register, info[0]) == (0xFF01, 0x81, 1)  # calibration lost: previous generation used
        remote.sdo[0x1010][1].raw = 0x65766173  # "save": works, and clears the condition
        wait_until(lambda: len(watch.frames(0x81)) >= 2, "the EMCY reset")
        assert struct.unpack_from("<H", bytes(watch.frames(0x81)[1].data))[0] == 0
        assert NodeNvm(1, tmp_path).load().status is NvmStatus.OK
    finally:
        node.stop()


# ------------------------------------------------------------------- world and vehicle files
@pytest.mark.parametrize("content", [NESTED, '{"format": "toecan-sim-world", "node_id": 2, "boots": Infinity}',
                                     '{"format": "toecan-sim-world", "node_id": 2, "world": [1, 2]}', "\x00\x01"])
def test_a_broken_world_file_starts_a_fresh_sensor(tmp_path: Path, content: str, caplog: pytest.LogCaptureFixture) -> None:
    world = tmp_path / "node-2.world.json"
    world.write_text(content)
    stale = tmp_path / ".node-2.world.json.abc12345.tmp"
    stale.write_text("{")
    with caplog.at_level(logging.ERROR, logger="toecan.simnode"):
        node = SimulatedSensorNode(2, "FR", state_dir=tmp_path, sample_thread=False)
    assert node.boots == 0 and "cannot restore the simulated world" in caplog.text
    assert not stale.exists()
    assert json.loads(world.read_text())["format"] == "toecan-sim-world"  # written afresh


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (NESTED, "nested deeper than"),
        ('{"toe_deg": {"FL": 1e999, "FR": 0, "RL": 0, "RR": 0}, "camber_deg": {"FL": 0, "FR": 0, "RL": 0, "RR": 0}}',
         "finite number"),
        ('{"toe_deg": {"FL": ' + "9" * 400 + ', "FR": 0, "RL": 0, "RR": 0}, '
         '"camber_deg": {"FL": 0, "FR": 0, "RL": 0, "RR": 0}}', "finite number"),
        ('{"toe_deg": {"FL": 0, "FR": 0, "RL": 0, "RR": 0}, "camber_deg": {"FL": 0, "FR": 0, "RL": 0, "RR": 0}, '
         '"imu_grade": ["consumer"]}', "imu_grade must be a grade name"),
    ],
)
def test_a_hostile_vehicle_file_is_a_clear_error(tmp_path: Path, content: str, message: str) -> None:
    path = tmp_path / "car.json"
    path.write_text(content)
    with pytest.raises(VehicleFileError, match=message):
        Vehicle.from_json(path)


def test_toecan_sim_refuses_a_nested_vehicle_file_with_exit_2(tmp_path: Path) -> None:
    path = tmp_path / "car.json"
    path.write_text(NESTED)
    proc = subprocess.run([sys.executable, "-m", "toecan", "sim", "-i", "virtual", "-c", f"x{os.getpid()}",
                           "--vehicle", str(path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "nested deeper than" in proc.stderr and "Traceback" not in proc.stderr
