"""toecan demo / sim / master: bad input ends in one line and the one exit-status rule, before any work starts."""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from toecan.cli import main
from toecan.cli.common import (
    EXIT_FAILURE,
    EXIT_INTERRUPTED,
    EXIT_USAGE,
    Interrupted,
    StatusLine,
    UsageError,
    check_number,
    check_output_file,
    parse_node_ids,
    stop_on_signals,
)

GOOD_WHEELS = {"FL": 0.0, "FR": 0.0, "RL": 0.0, "RR": 0.0}


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def bad_vehicle_files(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """name → (path, what the one-line error says)."""
    rand = tmp_path / "rand.bin"
    rand.write_bytes(bytes(range(128, 256)) * 4)
    utf16 = tmp_path / "car-utf16.json"
    utf16.write_text(json.dumps({"toe_deg": GOOD_WHEELS, "camber_deg": GOOD_WHEELS}), encoding="utf-16")
    folder = tmp_path / "a-folder"
    folder.mkdir()
    grade_list = tmp_path / "grade-list.json"
    grade_list.write_text(json.dumps({"toe_deg": GOOD_WHEELS, "camber_deg": GOOD_WHEELS, "imu_grade": ["x"]}))
    name_obj = tmp_path / "name-obj.json"
    name_obj.write_text(json.dumps({"toe_deg": GOOD_WHEELS, "camber_deg": GOOD_WHEELS, "name": {"a": 1}}))
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000)
    return {
        "deep": (deep, "JSON nested too deeply"),
        "binary": (rand, "not a UTF-8 text file"),
        "utf-16": (utf16, "not a UTF-8 text file"),
        "directory": (folder, "is a directory"),
        "imu_grade list": (grade_list, "imu_grade must be a grade name"),
        "name object": (name_obj, "name must be a string"),
    }


@pytest.mark.parametrize("case", ["binary", "utf-16", "directory", "imu_grade list", "name object", "deep"])
@pytest.mark.parametrize("command", ["demo", "sim"])
def test_a_bad_vehicle_file_is_one_line_and_exit_2(command: str, case: str, tmp_path: Path) -> None:
    path, message = bad_vehicle_files(tmp_path)[case]
    extra = ["-i", "virtual", "-c", "test-cli-errors"] if command == "sim" else []
    rc, out, err = run_cli([command, *extra, "--vehicle", str(path)])
    assert rc == EXIT_USAGE and message in err and "Traceback" not in err
    assert err.count("\n") == 1 and err.startswith(f"toecan {command}: error: ") and out == ""


@pytest.mark.parametrize("case", ["binary", "deep", "directory"])
@pytest.mark.parametrize("command", ["demo", "master"])
def test_a_bad_spec_file_is_one_line_and_exit_2(command: str, case: str, tmp_path: Path) -> None:
    path, _ = bad_vehicle_files(tmp_path)[case]
    extra = ["-i", "virtual", "-c", "test-cli-errors"] if command == "master" else []
    rc, out, err = run_cli([command, *extra, "--spec", str(path)])
    assert rc == EXIT_USAGE and str(path) in err and "Traceback" not in err
    assert err.count("\n") == 1 and err.startswith(f"toecan {command}: error: ") and out == ""


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--units", "mm"], "--units mm needs --rim-diameter-mm"),
        (["--units", "mm", "--rim-diameter-mm", "-5"], "--rim-diameter-mm must be a finite number > 0"),
        (["--rim-diameter-mm", "400"], "--rim-diameter-mm applies only with --units mm"),
        (["--live", "nan"], "--live must be a finite number >= 0"),
        (["--live", "inf"], "--live must be a finite number >= 0"),
        (["--html", "/nonexistent-dir/report.html"], "the directory /nonexistent-dir does not exist"),
    ],
)
def test_demo_refuses_before_the_run(argv: list[str], message: str) -> None:
    rc, out, err = run_cli(["demo", *argv])
    assert rc == EXIT_USAGE and message in err and "Traceback" not in err
    assert out == ""  # nothing ran: not even the demo's first line


def test_demo_html_into_a_directory_is_refused_before_the_run(tmp_path: Path) -> None:
    rc, out, err = run_cli(["demo", "--html", str(tmp_path)])
    assert rc == EXIT_USAGE and "is a directory" in err and out == ""


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--misalignment-deg", "-1"], "--misalignment-deg must be a finite number >= 0"),
        (["--misalignment-deg", "nan"], "--misalignment-deg must be a finite number"),
        (["--node-ids", "16,2,3,4"], "node id 16 (0x10) is the alignment master's own"),
        (["--node-ids", "0,2,3,4"], "node ids are 1..127"),
        (["--node-ids", "1,2"], "--node-ids: 2 ids for 4 wheels"),
        (["--rate-hz", "1e9"], "--rate-hz must be at most 1000 Hz, got 1e+09"),
        (["--rate-hz", "inf"], "--rate-hz must be a positive number of Hz, got inf"),
        (["--duration", "nan"], "--duration must be a finite number"),
        (["-i", "no-such-interface"], "unknown python-can interface 'no-such-interface'"),
    ],
)
def test_sim_argument_errors_are_usage_errors_not_bus_errors(argv: list[str], message: str) -> None:
    rc, out, err = run_cli(["sim", "-i", "virtual", "-c", "test-cli-errors", *argv, "--duration", "0"]
                           if "--duration" not in argv else ["sim", "-i", "virtual", "-c", "test-cli-errors", *argv])
    assert rc == EXIT_USAGE and message in err, err
    assert "cannot start on the CAN bus" not in err and "Traceback" not in err and out == ""


def test_sim_state_dir_that_is_a_file_is_a_usage_error(tmp_path: Path) -> None:
    f = tmp_path / "state"
    f.write_text("not a directory")
    rc, out, err = run_cli(["sim", "-i", "virtual", "-c", "test-cli-errors", "--state-dir", str(f), "--duration", "0"])
    assert rc == EXIT_USAGE and "--state-dir" in err and "not a directory" in err
    assert "cannot start on the CAN bus" not in err and out == ""


def test_sim_a_bus_that_fails_to_open_is_a_runtime_failure() -> None:
    rc, _, err = run_cli(["sim", "-i", "socketcan", "-c", "no-such-can9", "--duration", "0"])
    assert rc == EXIT_FAILURE and "cannot start on the CAN bus" in err and "Traceback" not in err


# -- the shared helpers (toecan.cli.common) ------------------------------------------------------------


def test_parse_node_ids_refuses_the_masters_id_and_out_of_range_and_duplicates() -> None:
    assert parse_node_ids("1, 2,0x3,4", count=4) == [1, 2, 3, 4]
    for text, message in (("16", "alignment master's own"), ("0x10", "alignment master's own"),
                          ("128", "1..127"), ("0", "1..127"), ("1,1", "distinct"), ("a", "comma separated")):
        with pytest.raises(UsageError, match=message.replace(".", r"\.")):
            parse_node_ids(text)
    with pytest.raises(UsageError, match="needs 4 ids"):
        parse_node_ids("1,2", count=4)


def test_check_number_refuses_nan_and_inf_and_the_bounds() -> None:
    check_number(None, "--x")
    check_number(0.0, "--x", minimum=0)
    for bad in (float("nan"), float("inf"), -1.0):
        with pytest.raises(UsageError, match="--x must be a finite number"):
            check_number(bad, "--x", minimum=0)
    with pytest.raises(UsageError, match="> 0"):
        check_number(0.0, "--x", minimum=0, strict_minimum=True)
    with pytest.raises(UsageError, match="<= 10"):
        check_number(11.0, "--x", maximum=10)


def test_check_output_file(tmp_path: Path) -> None:
    check_output_file(tmp_path / "new.html", "--html")
    with pytest.raises(UsageError, match="is a directory"):
        check_output_file(tmp_path, "--html")
    with pytest.raises(UsageError, match="does not exist"):
        check_output_file(tmp_path / "missing" / "r.html", "--html")


def test_stop_on_signals_raises_then_restores_the_previous_handler() -> None:
    assert threading.current_thread() is threading.main_thread()
    calls: list[int] = []
    previous = signal.signal(signal.SIGUSR1, lambda s, f: calls.append(s))
    try:
        with pytest.raises(Interrupted) as info:
            with stop_on_signals((signal.SIGUSR1,)):
                signal.raise_signal(signal.SIGUSR1)
        assert info.value.signame == "SIGUSR1" and calls == []
        signal.raise_signal(signal.SIGUSR1)  # the handler that was there is back
        assert calls == [signal.SIGUSR1]
        names: list[str] = []
        with stop_on_signals((signal.SIGUSR1,), names.append):
            signal.raise_signal(signal.SIGUSR1)
        assert names == ["SIGUSR1"]
    finally:
        signal.signal(signal.SIGUSR1, previous)


def test_status_line_draws_a_bar_on_a_terminal_and_nothing_elsewhere() -> None:
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty = Tty()
    s = StatusLine(tty)
    s.show("holding still 5 s", 0.5)
    assert "holding still 5 s" in tty.getvalue() and "[##########..........]  50%" in tty.getvalue()
    s.clear()
    assert tty.getvalue().endswith("\r\x1b[K")
    pipe = io.StringIO()
    StatusLine(pipe).show("x", 0.5)
    assert pipe.getvalue() == ""


# -- whole processes: a closed pipe, SIGTERM ------------------------------------------------------------


def toecan(*args: str, env: dict[str, str] | None = None, **kw: object) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "toecan", *args], text=True, env={**os.environ, **(env or {})},
                            start_new_session=True, **kw)  # type: ignore[call-overload]


@pytest.mark.slow
def test_demo_into_a_closed_pipe_stops_quietly(tmp_path: Path) -> None:
    """`toecan demo --live 0 | head -1`: no BrokenPipe tracebacks, exit 0, the procedure does not run on."""
    proc = toecan("-v", "demo", "--live", "0", stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                  env={"TMPDIR": str(tmp_path)})
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        proc.stdout.close()  # what head -1 does
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert first.startswith("toecan demo: 4 simulated wheel sensors")
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "BrokenPipe" not in err
    assert "measure done" not in err  # -v logs each step: it stopped long before the last one
    assert list(tmp_path.glob("toecan-demo-*")) == []


@pytest.mark.slow
def test_sigterm_to_the_demo_removes_its_temporary_directory(tmp_path: Path) -> None:
    proc = toecan("demo", "--live", "0", stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                  env={"TMPDIR": str(tmp_path)})
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            if "step: calibrate" in line:
                break
        assert [p.name.startswith("toecan-demo-") for p in tmp_path.iterdir()] == [True]
        assert list(next(tmp_path.iterdir()).glob("node-*.json"))  # the node files the issue saw left behind
        os.killpg(proc.pid, signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == EXIT_INTERRUPTED, err
    assert "toecan demo: error: interrupted" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


# -- library noise, grades in --help ----------------------------------------------------------------------

NOISE = """
import logging, sys
import toecan.demo
from toecan.cli import main
from toecan.master import NodeNotFoundError

def noisy_run_demo(**kw):  # what canopen and python-can log before toecan's one-line error
    logging.getLogger("canopen.sdo.client").error("Transfer aborted by client with code 0x05040000")
    logging.getLogger("can.bus").warning("UdpMulticastBus was not properly shut down")
    raise NodeNotFoundError("no answer from FL (node 1)")

toecan.demo.run_demo = noisy_run_demo
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("verbose", [False, True])
def test_library_log_lines_only_with_v(verbose: bool) -> None:
    argv = [*(["-v"] if verbose else []), "demo", "--live", "0"]
    done = subprocess.run([sys.executable, "-c", NOISE, *argv], capture_output=True, text=True, timeout=60)
    assert done.returncode == EXIT_FAILURE
    assert "toecan demo: error: the procedure failed: no answer from FL (node 1)" in done.stderr
    for line in ("Transfer aborted by client", "was not properly shut down"):
        assert (line in done.stderr) is verbose, done.stderr


def test_main_puts_the_library_log_levels_back() -> None:
    import logging

    before = {n: logging.getLogger(n).level for n in ("can", "canopen")}
    run_cli(["demo", "--seed", "-1"])
    assert {n: logging.getLogger(n).level for n in ("can", "canopen")} == before


def test_sim_help_states_the_grade_default_that_applies(capsys: pytest.CaptureFixture[str]) -> None:
    from toecan.sim import Vehicle

    with pytest.raises(SystemExit):
        main(["sim", "--help"])
    out = capsys.readouterr().out
    assert Vehicle.demo().imu_grade == "industrial"
    assert "else consumer" in out and "demo vehicle's is industrial" in " ".join(out.split())
    assert "default consumer)" not in out


def test_the_demo_grade_is_the_same_with_and_without_the_demo_vehicle_file(capsys: pytest.CaptureFixture[str]) -> None:
    import toecan
    from toecan.demo import DEMO_GRADE, demo_grade
    from toecan.sim import Vehicle

    file_vehicle = Vehicle.from_json(Path(toecan.__file__).parent / "vehicles" / "demo.json")
    assert file_vehicle.imu_grade == "industrial"  # `toecan demo --vehicle toecan/vehicles/demo.json`
    assert demo_grade(None) == demo_grade(None, file_vehicle) == DEMO_GRADE == "navigation"
    assert demo_grade("industrial", file_vehicle) == "industrial"
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert 'IMU grade: --grade, else "navigation"' in out and "Reproducible:" in out


@pytest.mark.slow
def test_demo_json_shows_step_and_progress_on_a_terminals_stderr_and_only_json_on_stdout(tmp_path: Path) -> None:
    import pty
    import select

    master_fd, slave_fd = pty.openpty()
    proc = toecan("demo", "--json", "--no-caster", stdout=subprocess.PIPE, stderr=slave_fd,
                  env={"TMPDIR": str(tmp_path)})
    os.close(slave_fd)
    seen = b""
    try:
        while True:  # read the terminal until the process closes it
            ready, _, _ = select.select([master_fd], [], [], 180)
            if not ready:
                break
            try:
                chunk = os.read(master_fd, 65536)
            except OSError:  # EIO: the other end closed
                break
            if not chunk:
                break
            seen += chunk
        out, _ = proc.communicate(timeout=180)
    finally:
        os.close(master_fd)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, seen.decode(errors="replace")
    report = json.loads(out)  # stdout: the report alone
    assert report["demo"]["grade"] == "navigation"
    terminal = seen.decode(errors="replace")
    assert "step: calibrate" in terminal and "step: measure" in terminal
    assert "holding still" in terminal and "100%" in terminal  # the fixture dwell's bar ran to the end
    assert terminal.rstrip(" \r\n").endswith("\x1b[K")  # the status line is erased at the end


GUARD = """
import sys, threading, time
from toecan.cli.common import PipeGuard
out = PipeGuard()
def chatter():
    for i in range(10000):
        out.print(f"line {i}")  # from another thread, as the procedure's event callbacks print
        time.sleep(0.001)
try:
    threading.Thread(target=chatter, daemon=True).start()
    time.sleep(60)
    print("not stopped", file=sys.stderr)
except KeyboardInterrupt:
    print("stopped" if out.closed else "interrupted otherwise", file=sys.stderr)
"""


def test_pipe_guard_stops_the_main_thread_once_when_stdout_closes() -> None:
    proc = subprocess.Popen([sys.executable, "-c", GUARD], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    assert proc.stdout.readline().startswith("line ")
    proc.stdout.close()
    _, err = proc.communicate(timeout=60)
    assert err.strip() == "stopped" and proc.returncode == 0, err


@pytest.mark.parametrize(("option", "message"), [("--vehicle", "larger than 1024 KiB"), ("--spec", "not a regular file")])
def test_an_endless_device_as_input_is_refused_not_read_forever(option: str, message: str) -> None:
    rc, out, err = run_cli(["demo", option, "/dev/zero"])
    assert rc == EXIT_USAGE and message in err and out == ""


def test_a_huge_spec_file_is_refused(tmp_path: Path) -> None:
    big = tmp_path / "big.json"
    big.write_bytes(b" " * (2 << 20))
    rc, _, err = run_cli(["demo", "--spec", str(big)])
    assert rc == EXIT_USAGE and "larger than 1024 KiB" in err


def test_interrupted_passes_through_except_exception() -> None:
    """The SIGTERM handler may fire inside an event callback; the publisher's `except Exception` must not eat it."""
    with pytest.raises(Interrupted):
        try:
            raise Interrupted("SIGTERM")
        except Exception:  # what a callback dispatcher does
            pytest.fail("swallowed")


# -- a subcommand whose module fails to import ------------------------------------------------------------


def test_a_subcommand_that_fails_to_import_is_listed_and_says_why_when_used(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "toecan.cli.dump", None)  # importing it now raises ImportError
    with pytest.raises(SystemExit):
        main(["--help"])
    listing = " ".join(capsys.readouterr().out.split())
    assert "dump (unavailable: its module failed to import: ModuleNotFoundError" in listing
    for argv in (["dump"], ["dump", "-L", "--json", "x.log"], ["dump", "--help"]):
        assert main(argv) == EXIT_FAILURE
        lines = capsys.readouterr().err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("toecan dump: error: this subcommand is unavailable: "
                                                       "importing toecan.cli.dump failed: ModuleNotFoundError"), lines
    assert main(["demo", "--seed", "-1"]) == EXIT_USAGE  # the others still work
    assert "--seed must be >= 0" in capsys.readouterr().err


def test_a_broken_subcommand_module_is_reported_in_a_subprocess_too() -> None:
    """Any import error (here a dependency that raises on import), not only a missing module."""
    code = ("import sys, types, importlib.abc\n"
            "class Broken(importlib.abc.MetaPathFinder):\n"
            "    def find_spec(self, name, path, target=None):\n"
            "        if name == 'toecan.cli.sim':\n"
            "            raise RuntimeError('a broken install')\n"
            "sys.meta_path.insert(0, Broken())\n"
            "from toecan.cli import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
    done = subprocess.run([sys.executable, "-c", code, "sim", "-i", "virtual"], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == EXIT_FAILURE
    assert done.stderr.strip() == ("toecan sim: error: this subcommand is unavailable: importing toecan.cli.sim "
                                   "failed: RuntimeError: a broken install"), done.stderr
    helped = subprocess.run([sys.executable, "-c", code, "--help"], capture_output=True, text=True, timeout=60)
    listing = " ".join(helped.stdout.split())
    assert helped.returncode == 0 and "sim (unavailable: its module failed to import: RuntimeError: a broken install)" \
        in listing, helped.stdout


@pytest.mark.parametrize("command", ["sim", "master"])
def test_the_shared_bus_options_are_checked_before_the_bus_opens(command: str) -> None:
    """sim and master take dump's bus options (one spelling, toecan.cli.common.add_bus_arguments)."""
    rc, _, err = run_cli([command, "-i", "virtual", "-c", "test-cli-errors", "--bus-kwargs", "not a keyword"])
    assert rc == EXIT_USAGE and f"toecan {command}: error: --bus-kwargs: expected KEY=VALUE" in err
    with pytest.raises(SystemExit) as info:
        main([command, "-i", "virtual", "-b", "0"])
    assert info.value.code == EXIT_USAGE
