"""The vcan harness on the host: detection on a faked machine, the UML init script, report replay, processes."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import pytest

from toecan.testing import uml, vcan
from toecan.testing.bus import BusConfig
from toecan.testing.processes import CanProcess, CanProcessError, ProcessGroup
from toecan.testing.uml import (
    CAN_MODULES,
    UmlKernel,
    UmlResult,
    init_script,
    parse_status,
)
from toecan.testing.vcan import Probe, VcanEnvironment, VcanUnavailable, detect

EAFNOSUPPORT = "socket(AF_CAN, CAN_RAW) failed: [EAFNOSUPPORT] Address family not supported by protocol"
UML_VERSION = "6.1.176"
MODULES = f"/usr/lib/uml/modules/{UML_VERSION}/kernel"
ALL_TOOLS = {"linux.uml", "insmod", "ip", "candump", "cansend", "modprobe", "apt-get"}

# -- a fake machine ------------------------------------------------------------

Handler = Callable[["FakeProbe", Sequence[str]], tuple[int, str]]


class FakeProbe(Probe):
    """A machine described by data; every command run is recorded in ``ran``."""

    def __init__(
        self,
        *,
        root: bool = True,
        af_can: str | None = EAFNOSUPPORT,
        interfaces: dict[str, tuple[str, bool]] | None = None,
        tools: set[str] | None = None,
        files: set[str] | None = None,
        environ: Mapping[str, str] | None = None,
        handlers: dict[str, Handler] | None = None,
    ) -> None:
        self.root = root
        self.af_can = af_can
        self.interfaces = dict(interfaces or {})
        self.tools = set(ALL_TOOLS if tools is None else tools)
        self.files = set(files if files is not None else {f"{MODULES}/{m}" for m in CAN_MODULES})
        self._environ = dict(environ or {})
        self.handlers = handlers or {}
        self.ran: list[list[str]] = []

    @property
    def environ(self) -> Mapping[str, str]:
        return self._environ

    def is_root(self) -> bool:
        return self.root

    def af_can_error(self) -> str | None:
        return self.af_can

    def can_interfaces(self) -> dict[str, tuple[str, bool]]:
        return dict(self.interfaces)

    def which(self, name: str) -> str | None:
        return f"/usr/bin/{name}" if name in self.tools else None

    def is_executable(self, path: str) -> bool:
        return path.startswith("/usr/bin/") and path.removeprefix("/usr/bin/") in self.tools

    def exists(self, path: str) -> bool:
        return path in self.files

    def run(self, argv: Sequence[str], timeout_s: float = 60.0) -> tuple[int, str]:
        self.ran.append(list(argv))
        program = os.path.basename(argv[0])
        if program not in self.tools:
            return 127, f"{argv[0]}: not found"
        if program == "linux.uml" and list(argv[1:]) == ["--version"]:
            return 0, UML_VERSION + "\n"
        handler = self.handlers.get(program)
        return handler(self, argv) if handler else (0, "")

    def commands(self, program: str) -> list[list[str]]:
        return [argv for argv in self.ran if os.path.basename(argv[0]) == program]


def fail_with(rc: int, out: str) -> Handler:
    return lambda probe, argv: (rc, out)


def uninstalled() -> FakeProbe:
    """A clean CI machine: kernel without CAN, none of the UML packages, root, apt available."""

    def apt(probe: FakeProbe, argv: Sequence[str]) -> tuple[int, str]:
        if "install" in argv:
            probe.tools |= {"linux.uml", "insmod", "candump", "cansend"}
            probe.files |= {f"{MODULES}/{m}" for m in CAN_MODULES}
        return 0, ""

    return FakeProbe(
        tools={"ip", "apt-get", "modprobe"},
        files=set(),
        handlers={"apt-get": apt, "modprobe": fail_with(1, "modprobe: FATAL: Module vcan not found")},
    )


# -- detection -------------------------------------------------------------------


def test_no_can_no_uml_and_not_root_says_exactly_what_is_missing() -> None:
    probe = FakeProbe(root=False, tools={"ip"}, files=set())
    with pytest.raises(VcanUnavailable) as excinfo:
        detect("auto", probe=probe, log=lambda line: None)
    message = str(excinfo.value)
    assert "EAFNOSUPPORT" in message
    assert "linux.uml" in message and "user-mode-linux" in message
    assert "insmod (Debian package kmod)" in message
    assert "candump (Debian package can-utils)" in message
    assert "needs root, and this is not root" in message
    assert "apt-get install -y user-mode-linux kmod can-utils" in message
    assert probe.ran == []  # not root: no modprobe, no ip link add, no apt-get


def test_an_existing_vcan_interface_is_used_as_is() -> None:
    probe = FakeProbe(af_can=None, interfaces={"can0": ("other", True), "vcan3": ("vcan", True)})
    env = detect("auto", probe=probe, log=lambda line: None)
    assert (env.mode, env.channel, env.created) == ("native", "vcan3", False)
    assert probe.ran == []


def test_a_down_vcan_interface_is_brought_up_as_root() -> None:
    probe = FakeProbe(af_can=None, interfaces={"vcan0": ("vcan", False)})
    env = detect("auto", probe=probe, log=lambda line: None)
    assert (env.mode, env.channel) == ("native", "vcan0")
    assert probe.commands("ip") == [["ip", "link", "set", "up", "vcan0"]]


def test_a_kernel_with_can_gets_a_native_vcan_created_as_root() -> None:
    probe = FakeProbe(af_can=None, interfaces={"vcan0": ("other", True)})  # the name is taken by something else
    env = detect("auto", probe=probe, log=lambda line: None)
    assert (env.mode, env.channel, env.created) == ("native", "vcan1", True)
    assert probe.commands("modprobe") == [["modprobe", "-a", "can", "can_raw", "can_bcm", "vcan"]]
    assert probe.commands("ip") == [
        ["ip", "link", "add", "dev", "vcan1", "type", "vcan"],
        ["ip", "link", "set", "up", "vcan1"],
    ]
    assert probe.commands("linux.uml") == []


def test_a_kernel_without_can_falls_back_to_installed_uml() -> None:
    probe = FakeProbe(handlers={"modprobe": fail_with(1, "modprobe: FATAL: Module vcan not found")})
    env = detect("auto", probe=probe, log=lambda line: None)
    assert env.mode == "uml"
    assert env.kernel == UmlKernel("/usr/bin/linux.uml", UML_VERSION, "/usr/lib/uml/modules")
    assert env.kernel.modules_dir == MODULES
    assert env.channel == "vcan0"
    assert probe.commands("ip") == []  # AF_CAN still missing after modprobe: no ip link add
    assert probe.commands("apt-get") == []


def test_missing_uml_is_installed_with_apt_once_as_root() -> None:
    probe = uninstalled()
    logged: list[str] = []
    env = detect("auto", probe=probe, log=logged.append)
    assert env.mode == "uml" and env.kernel is not None and env.kernel.version == UML_VERSION
    apt = probe.commands("apt-get")
    assert [a[a.index("-o") + 2 :] for a in apt] == [
        ["update"],
        ["install", "-y", "--no-install-recommends", "user-mode-linux", "kmod", "can-utils"],
    ]
    assert any("installing user-mode-linux kmod can-utils with apt-get" in line for line in logged)


def test_iproute2_is_added_to_the_install_when_ip_is_missing() -> None:
    probe = uninstalled()
    probe.tools.discard("ip")
    real_apt = probe.handlers["apt-get"]

    def apt(p: FakeProbe, argv: Sequence[str]) -> tuple[int, str]:
        if "iproute2" in argv:
            p.tools.add("ip")
        return real_apt(p, argv)

    probe.handlers["apt-get"] = apt
    env = detect("auto", probe=probe, log=lambda line: None)
    assert env.mode == "uml"
    assert probe.commands("apt-get")[-1][-4:] == ["user-mode-linux", "kmod", "can-utils", "iproute2"]


def test_a_failed_apt_install_is_reported_with_apt_output() -> None:
    probe = uninstalled()
    probe.handlers["apt-get"] = lambda p, argv: (
        (100, "E: Unable to locate package user-mode-linux") if "install" in argv else (0, "")
    )
    with pytest.raises(VcanUnavailable) as excinfo:
        detect("auto", probe=probe, log=lambda line: None)
    message = str(excinfo.value)
    assert "apt-get install -y user-mode-linux kmod can-utils: exit 100" in message
    assert "E: Unable to locate package user-mode-linux" in message


def test_install_can_be_forbidden() -> None:
    probe = uninstalled()
    probe._environ["TOECAN_NO_INSTALL"] = "1"
    with pytest.raises(VcanUnavailable, match="disabled by TOECAN_NO_INSTALL=1"):
        detect("auto", probe=probe, log=lambda line: None)
    assert probe.commands("apt-get") == []


def test_a_nonexistent_toecan_uml_fails_clearly_and_installs_nothing() -> None:
    probe = uninstalled()
    probe._environ["TOECAN_UML"] = "/nonexistent"
    with pytest.raises(VcanUnavailable) as excinfo:
        detect("auto", probe=probe, log=lambda line: None)
    assert "TOECAN_UML=/nonexistent: not an executable file" in str(excinfo.value)
    assert probe.commands("apt-get") == []


def test_native_mode_never_boots_uml() -> None:
    probe = FakeProbe(handlers={"modprobe": fail_with(1, "no module")})
    with pytest.raises(VcanUnavailable, match="--vcan-mode=native forbids User-Mode Linux"):
        detect("native", probe=probe, log=lambda line: None)
    assert probe.commands("linux.uml") == []


def test_uml_mode_skips_a_working_native_vcan() -> None:
    probe = FakeProbe(af_can=None, interfaces={"vcan0": ("vcan", True)})
    env = detect("uml", probe=probe, log=lambda line: None)
    assert env.mode == "uml"
    assert probe.commands("ip") == [] and probe.commands("modprobe") == []


def test_toecan_vcan_names_the_interface_and_is_checked() -> None:
    ok = FakeProbe(af_can=None, interfaces={"vcan0": ("vcan", True)}, environ={"TOECAN_VCAN": "vcan0"})
    assert detect("auto", probe=ok, log=lambda line: None) == VcanEnvironment("native", "vcan0")
    absent = FakeProbe(af_can=None, interfaces={}, environ={"TOECAN_VCAN": "vcan0", "TOECAN_IN_UML": "1"})
    with pytest.raises(VcanUnavailable) as excinfo:
        detect("auto", probe=absent, log=lambda line: None)
    assert "a SocketCAN interface called vcan0 (have: none)" in str(excinfo.value)
    assert "inside the harness's User-Mode Linux" in str(excinfo.value)


def test_an_unknown_mode_is_refused() -> None:
    with pytest.raises(ValueError, match="auto, native, uml"):
        detect("off", probe=FakeProbe(), log=lambda line: None)


def test_the_real_probe_reports_this_machine_consistently() -> None:
    probe = Probe()
    error = probe.af_can_error()
    interfaces = probe.can_interfaces()
    # Without kernel CAN there can be no SocketCAN interface; with it, the answer is None.
    assert error is None or (error.startswith("socket(AF_CAN") and interfaces == {})


# -- the init script ---------------------------------------------------------------


def _stub_tools(directory: Path, failing: str = "") -> Path:
    """mount, insmod, ip, poweroff that only log their arguments (``failing`` matching insmod argument fails)."""
    directory.mkdir()
    log = directory / "calls.log"
    for name in ("mount", "insmod", "ip", "poweroff"):
        script = directory / name
        fail = f'case "$*" in *{failing}*) exit 1;; esac\n' if failing and name == "insmod" else ""
        script.write_text(f'#!/bin/sh\necho "{name} $*" >> {log}\n{fail}exit 0\n')
        script.chmod(0o755)
    return log


def _run_init(tmp_path: Path, argv: list[str], env: dict[str, str], failing: str = "") -> tuple[Path, Path, Path]:
    calls = _stub_tools(tmp_path / "bin", failing)
    status, output = tmp_path / "status", tmp_path / "output.log"
    script = tmp_path / "init.sh"
    script.write_text(
        init_script(
            argv,
            cwd=str(tmp_path),
            env=env,
            channels=["vcan0", "vcan1"],
            modules_dir=MODULES,
            status_path=str(status),
            output_path=str(output),
            path=f"{tmp_path / 'bin'}:/usr/bin:/bin",
        )
    )
    subprocess.run(
        ["/bin/sh", str(script)], env={"TOECAN_INIT_TEST": "1", "PATH": "/usr/bin:/bin"}, check=True, timeout=60
    )
    return status, output, calls


def test_the_init_script_runs_the_command_with_exactly_its_env_and_reports_status(tmp_path: Path) -> None:
    seen = tmp_path / "seen.json"
    code = f"import json, os, sys; json.dump([sys.argv[1:], dict(os.environ), os.getcwd()], open({str(seen)!r}, 'w')); print('inner out'); sys.exit(3)"
    args = ["a b", "it's", "$HOME", '"quoted"', "--x=1"]
    env = {"LANG": "C.UTF-8", "TOECAN_VCAN": "vcan0", "ODD": "x y'z$"}
    status, output, calls = _run_init(tmp_path, [sys.executable, "-c", code, *args], env)
    got_args, got_env, got_cwd = json.loads(seen.read_text())
    assert got_args == args
    assert {k: v for k, v in got_env.items() if k != "LC_CTYPE"} == env
    assert got_cwd == str(tmp_path)
    assert status.read_text() == "3\n"
    assert parse_status(status.read_text()) == (3, None)
    assert output.read_text() == "inner out\n"
    lines = calls.read_text().splitlines()
    assert [line for line in lines if line.startswith("insmod")] == [f"insmod {MODULES}/{m}" for m in CAN_MODULES]
    assert [line for line in lines if line.startswith("ip link add")] == [
        "ip link add dev vcan0 type vcan",
        "ip link add dev vcan1 type vcan",
    ]
    assert lines[0] == "mount -t proc proc /proc"


def test_a_failed_init_step_is_reported_and_the_command_never_runs(tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    status, output, calls = _run_init(tmp_path, ["/bin/touch", str(marker)], {"LANG": "C.UTF-8"}, failing="vcan.ko")
    assert not marker.exists()
    assert parse_status(status.read_text()) == (None, f"init step failed: insmod {MODULES}/drivers/net/can/vcan.ko")
    assert "ip link add" not in calls.read_text()


def test_the_init_script_refuses_to_run_outside_uml(tmp_path: Path) -> None:
    script = tmp_path / "init.sh"
    script.write_text(
        init_script(
            ["true"],
            cwd="/",
            env={},
            channels=["vcan0"],
            modules_dir=MODULES,
            status_path=str(tmp_path / "s"),
            output_path=str(tmp_path / "o"),
        )
    )
    done = subprocess.run(
        ["/bin/sh", str(script)], env={"PATH": "/usr/bin:/bin"}, capture_output=True, text=True, timeout=30
    )
    assert done.returncode == 1
    assert "not PID 1, refusing" in done.stderr
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("0\n", (0, None)),
        ("1\n", (1, None)),
        ("init-error: cd /x\n", (None, "init step failed: cd /x")),
        ("garbage", (None, "unreadable status file content: 'garbage'")),
        (None, (None, "the init script never wrote its status file (UML did not boot or was killed)")),
    ],
)
def test_parse_status(text: str | None, expected: tuple[int | None, str | None]) -> None:
    assert parse_status(text) == expected


def test_the_uml_command_line_boots_the_host_root_with_our_init(tmp_path: Path) -> None:
    kernel = UmlKernel("/usr/bin/linux.uml", UML_VERSION)
    argv = uml.kernel_command_line(kernel, init_path=tmp_path / "init.sh", log_dir=tmp_path, mem="1G")
    assert argv == [
        "/usr/bin/linux.uml",
        "mem=1G",
        "rootfstype=hostfs",
        "rootflags=/",
        "rw",
        f"init={tmp_path / 'init.sh'}",
        f"uml_dir={tmp_path}",
        "noreboot",
        "con=null",
        "con0=fd:0,fd:1",
    ]


# -- report replay (inner sessions through pytester) ------------------------------

VCAN_TESTS = """
import pytest

@pytest.mark.vcan
def test_good():
    pass

@pytest.mark.vcan
def test_bad():
    assert 0x123 == 0x124

def test_on_host():
    pass
"""

FAKE_KERNEL = UmlKernel("/fake/linux.uml", UML_VERSION)


def _fake_uml(
    monkeypatch: pytest.MonkeyPatch,
    write: Callable[[Path, list[str]], object],
    *,
    status: int | None,
    error: str | None = None,
    console: str = "",
) -> list[list[str]]:
    """Replace detection and the UML boot; ``write(report_path, nodeids)`` plays the inner run."""
    calls: list[list[str]] = []
    monkeypatch.setattr(vcan, "detect", lambda mode, **kw: VcanEnvironment("uml", "vcan0", kernel=FAKE_KERNEL))

    def run_in_uml(argv: Sequence[str], *, log_dir: os.PathLike[str], **kw: object) -> UmlResult:
        argv = list(argv)
        calls.append(argv)
        log = Path(log_dir)
        report_path = Path(argv[argv.index("--toecan-report-to") + 1])
        write(report_path, [a for a in argv if "::" in a])
        (log / "console.log").write_text(console)
        (log / "output.log").write_text("inner pytest output\n")
        return UmlResult(status, error, False, 1.0, log / "output.log", log / "console.log", log, 0)

    monkeypatch.setattr(uml, "run_in_uml", run_in_uml)
    return calls


def _record(nodeid: str, when: str, outcome: str, longrepr: str | None = None) -> str:
    report: dict[str, object] = {
        "$report_type": "TestReport",
        "nodeid": nodeid,
        "location": [nodeid.split("::")[0], 1, nodeid.split("::")[-1]],
        "keywords": {},
        "outcome": outcome,
        "longrepr": longrepr,
        "when": when,
        "user_properties": [],
        "sections": [],
        "duration": 0.01,
        "start": 0.0,
        "stop": 0.01,
    }
    return json.dumps({"event": "report", "nodeid": nodeid, "report": report}) + "\n"


def _relative(nodeid: str, root: Path) -> str:
    path, _, rest = nodeid.partition("::")
    return f"{Path(path).relative_to(root)}::{rest}"


def test_inner_reports_become_the_host_items_outcomes(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytester.makepyfile(test_inner=VCAN_TESTS)
    root = pytester.path

    def inner(path: Path, nodeids: list[str]) -> None:
        with path.open("a") as f:
            for nodeid in map(lambda n: _relative(n, root), nodeids):
                bad = nodeid.endswith("test_bad")
                f.write(_record(nodeid, "setup", "passed"))
                f.write(
                    _record(
                        nodeid,
                        "call",
                        "failed" if bad else "passed",
                        "AssertionError: inner failure text 291 != 292" if bad else None,
                    )
                )
                f.write(_record(nodeid, "teardown", "passed"))

    calls = _fake_uml(monkeypatch, inner, status=1)
    result = pytester.runpytest_inprocess("-v", "-p", "no:cacheprovider")
    result.assert_outcomes(passed=2, failed=1)
    result.stdout.fnmatch_lines(
        ["*test_inner.py::test_good PASSED*", "*test_inner.py::test_bad FAILED*", "*inner failure text 291 != 292*"]
    )
    assert result.ret == pytest.ExitCode.TESTS_FAILED
    assert len(calls) == 1  # one UML boot for the session
    assert [a.split("::")[-1] for a in calls[0] if "::" in a] == ["test_good", "test_bad"]
    assert "--rootdir" in calls[0] and "-p" in calls[0]


OVERLAP_TESTS = """
import pathlib
import pytest

@pytest.mark.vcan
def test_in_uml():
    pass

def test_on_host():
    pathlib.Path("host-ran").write_text("yes")
"""


def _all_passed(path: Path, nodeids: list[str], root: Path) -> None:
    """Play an inner run in which every item passed."""
    with path.open("a") as f:
        for nodeid in map(lambda n: _relative(n, root), nodeids):
            for when in ("setup", "call", "teardown"):
                f.write(_record(nodeid, when, "passed"))


def test_the_uml_batch_runs_beside_the_host_tests_and_the_vcan_items_come_last(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytester.makepyfile(test_inner=OVERLAP_TESTS)
    root = pytester.path
    seen: dict[str, object] = {}

    def inner(path: Path, nodeids: list[str]) -> None:
        # Run synchronously, the batch would wait here in vain: the host test runs only after it.
        deadline = time.monotonic() + 60.0
        while not (root / "host-ran").exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        seen["host ran during the batch"] = (root / "host-ran").exists()
        seen["thread"] = threading.current_thread().name
        _all_passed(path, nodeids, root)

    _fake_uml(monkeypatch, inner, status=0)
    result = pytester.runpytest_inprocess("-v", "-p", "no:cacheprovider")
    result.assert_outcomes(passed=2)
    result.stdout.fnmatch_lines(["*test_inner.py::test_on_host PASSED*", "*test_inner.py::test_in_uml PASSED*"])
    assert seen == {"host ran during the batch": True, "thread": "toecan-vcan-batch"}


def test_uml_foreground_runs_the_batch_at_the_first_vcan_test(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytester.makepyfile(test_inner=OVERLAP_TESTS)
    root = pytester.path
    seen: dict[str, object] = {}

    def inner(path: Path, nodeids: list[str]) -> None:
        seen["host ran before the batch"] = (root / "host-ran").exists()
        seen["thread"] = threading.current_thread().name
        _all_passed(path, nodeids, root)

    _fake_uml(monkeypatch, inner, status=0)
    result = pytester.runpytest_inprocess("-v", "-p", "no:cacheprovider", "--uml-foreground")
    result.assert_outcomes(passed=2)
    assert seen == {"host ran before the batch": True, "thread": "MainThread"}


def test_a_cancelled_uml_run_is_killed_at_once_and_says_so(tmp_path: Path) -> None:
    fake = tmp_path / "linux.uml"
    fake.write_text("#!/bin/sh\nexec sleep 120\n")
    fake.chmod(0o755)
    cancel = threading.Event()
    timer = threading.Timer(0.5, cancel.set)
    timer.start()
    started = time.monotonic()
    result = uml.run_in_uml(
        ["true"],
        cwd=tmp_path,
        env={},
        timeout_s=300.0,
        log_dir=tmp_path / "log",
        kernel=UmlKernel(str(fake), UML_VERSION),
        cancel=cancel,
    )
    timer.join()
    assert result.status is None and result.error == "cancelled: the host pytest run ended first"
    assert not result.timed_out
    assert time.monotonic() - started < 100.0  # killed, not waited for (the fake sleeps 120 s)


def test_a_uml_that_never_reports_fails_every_vcan_test_with_the_console(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytester.makepyfile(test_inner=VCAN_TESTS)
    _fake_uml(
        monkeypatch,
        lambda path, ids: None,
        status=None,
        error="init step failed: insmod vcan.ko",
        console="Kernel panic - boom\n",
    )
    result = pytester.runpytest_inprocess("-p", "no:cacheprovider")
    result.assert_outcomes(passed=1, failed=2)
    result.stdout.fnmatch_lines(
        [
            "*no report for test_inner.py::test_good came back from User-Mode Linux*",
            "*init step failed: insmod vcan.ko*",
            "*Kernel panic - boom*",
        ]
    )


def test_a_test_cut_off_mid_call_fails_and_later_ones_name_it(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytester.makepyfile(test_inner=VCAN_TESTS)
    root = pytester.path

    def inner(path: Path, nodeids: list[str]) -> None:
        first = _relative(nodeids[0], root)
        path.write_text(
            json.dumps({"event": "start", "nodeid": first})
            + "\n"
            + _record(first, "setup", "passed")
            + '{"event": "rep'
        )

    _fake_uml(monkeypatch, inner, status=None, error="timed out after 5 s")
    result = pytester.runpytest_inprocess("-p", "no:cacheprovider")
    result.assert_outcomes(passed=1, failed=2)
    result.stdout.fnmatch_lines(
        [
            "*test_inner.py::test_good started inside User-Mode Linux but its reports are incomplete*",
            "*the last test that started inside was test_inner.py::test_good*",
        ]
    )


def test_without_any_vcan_the_tests_fail_and_never_skip(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytester.makepyfile(test_inner=VCAN_TESTS)
    calls: list[str] = []

    def unavailable(mode: str, **kw: object) -> VcanEnvironment:
        calls.append(mode)
        raise VcanUnavailable("No vcan: linux.uml not found (user-mode-linux)")

    monkeypatch.setattr(vcan, "detect", unavailable)
    result = pytester.runpytest_inprocess("-p", "no:cacheprovider", "--vcan-mode=uml")
    result.assert_outcomes(passed=1, failed=2)
    result.stdout.fnmatch_lines(["*No vcan: linux.uml not found (user-mode-linux)*"])
    assert calls == ["uml"]  # decided once per session, with the mode given


def test_a_real_inner_report_survives_the_round_trip(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    # The marker comes from a conftest switch, so the "inner" run is a plain run on this host.
    pytester.makeconftest(
        """
        import os, pytest
        def pytest_collection_modifyitems(items):
            if os.environ.get("MARK_VCAN") == "1":
                for item in items:
                    item.add_marker(pytest.mark.vcan)
        """
    )
    pytester.makepyfile(
        test_roundtrip="""
        def test_prints_then_fails():
            print("captured inside")
            ids = [0x123]
            assert ids == [0x124]
        """
    )
    recorded = tmp_path / "inner.jsonl"
    inner = pytester.runpytest_inprocess("-p", "no:cacheprovider", "--toecan-report-to", str(recorded))
    inner.assert_outcomes(failed=1)
    monkeypatch.setenv("MARK_VCAN", "1")
    _fake_uml(monkeypatch, lambda path, ids: path.write_text(recorded.read_text()), status=1)
    result = pytester.runpytest_inprocess("-p", "no:cacheprovider")
    result.assert_outcomes(failed=1)
    result.stdout.re_match_lines(
        [r"E\s+assert \[291\] == \[292\]", ".*Captured stdout call", "captured inside", ".*vcan harness"]
    )


# -- under pytest-xdist (real worker processes: the fakes live in the inner conftest) -----------------

XDIST_CONFTEST = f"""
import json, os
from pathlib import Path
from toecan.testing import uml, vcan
from toecan.testing.uml import UmlKernel, UmlResult
from toecan.testing.vcan import VcanEnvironment, VcanUnavailable

ROOT = Path(__file__).resolve().parent
WORKER = os.environ.get("PYTEST_XDIST_WORKER", "controller")


def detect(mode, **kw):
    (ROOT / f"detect-{{WORKER}}").write_text(mode)
    if os.environ.get("FAKE_NO_VCAN") == "1":
        raise VcanUnavailable("No vcan: linux.uml not found (user-mode-linux), said worker " + WORKER)
    return VcanEnvironment("uml", "vcan0", kernel=UmlKernel("/fake/linux.uml", {UML_VERSION!r}))


def run_in_uml(argv, *, log_dir, **kw):
    argv = list(argv)
    (ROOT / f"boot-{{WORKER}}").write_text(json.dumps(argv))
    report_path = Path(argv[argv.index("--toecan-report-to") + 1])
    with report_path.open("a") as f:
        for arg in argv:
            if "::" not in arg:
                continue
            path, _, rest = arg.partition("::")
            nodeid = f"{{Path(path).relative_to(ROOT)}}::{{rest}}"
            for when in ("setup", "call", "teardown"):
                report = {{"$report_type": "TestReport", "nodeid": nodeid, "location": [path, 1, rest],
                          "keywords": {{}}, "outcome": "passed", "longrepr": None, "when": when,
                          "user_properties": [], "sections": [], "duration": 0.01, "start": 0.0, "stop": 0.01}}
                f.write(json.dumps({{"event": "report", "nodeid": nodeid, "report": report}}) + "\\n")
    log = Path(log_dir)
    (log / "console.log").write_text("")
    (log / "output.log").write_text("inner pytest output\\n")
    return UmlResult(0, None, False, 1.0, log / "output.log", log / "console.log", log, 0)


vcan.detect = detect
uml.run_in_uml = run_in_uml
"""

XDIST_TESTS = """
import os, pathlib, pytest

@pytest.mark.vcan
def test_vcan_one():
    pass

def test_host_a():
    pathlib.Path(f"host-a-{os.environ['PYTEST_XDIST_WORKER']}").write_text("")

@pytest.mark.vcan
def test_vcan_two():
    pass

def test_host_b():
    pass

def test_host_c():
    pass
"""


def _not_in_a_worker(monkeypatch: pytest.MonkeyPatch) -> None:
    """This test may itself run in an xdist worker: its inner runs must not take its worker's name."""
    for name in ("PYTEST_XDIST_WORKER", "PYTEST_XDIST_WORKER_COUNT", "PYTEST_XDIST_TESTRUNUID"):
        monkeypatch.delenv(name, raising=False)


def _xdist_run(pytester: pytest.Pytester, *args: str, conftest: str = XDIST_CONFTEST) -> pytest.RunResult:
    pytester.makeconftest(conftest)
    pytester.makepyfile(test_inner=XDIST_TESTS)
    return pytester.runpytest_subprocess("-p", "no:cacheprovider", "-n", "3", "--dist", "loadgroup", "-rA", *args)


def test_under_xdist_one_worker_boots_uml_once_for_all_vcan_tests(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    _not_in_a_worker(monkeypatch)
    result = _xdist_run(pytester)
    result.assert_outcomes(passed=5)
    root = pytester.path
    boots = sorted(p.name for p in root.glob("boot-*"))
    assert len(boots) == 1 and boots[0].startswith("boot-gw"), boots  # one boot, in a worker
    assert sorted(p.name for p in root.glob("detect-*")) == [boots[0].replace("boot", "detect")]  # only there
    argv = json.loads((root / boots[0]).read_text())
    assert [a.split("::")[-1] for a in argv if "::" in a] == ["test_vcan_one", "test_vcan_two"]
    assert argv[argv.index("no:xdist") - 1] == "-p"  # the inner run inside UML is one process
    worker = boots[0].removeprefix("boot-")
    # the worker's summary line reaches the controller's terminal
    summary = "toecan: 2 vcan tests ran in User-Mode Linux (1.0 s, 2 passed, 0 not); UML logs: removed (all passed)"
    assert f"{summary} [{worker}]" in result.stdout.lines
    result.stdout.fnmatch_lines(["*PASSED test_inner.py::test_vcan_one*", "*PASSED test_inner.py::test_vcan_two*"])


def test_under_xdist_no_vcan_fails_the_vcan_tests_with_the_story(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    _not_in_a_worker(monkeypatch)
    monkeypatch.setenv("FAKE_NO_VCAN", "1")
    result = _xdist_run(pytester, "--vcan-mode=uml")
    result.assert_outcomes(passed=3, failed=2)
    result.stdout.fnmatch_lines(["*No vcan: linux.uml not found (user-mode-linux), said worker gw*"])
    assert len(list(pytester.path.glob("detect-*"))) == 1 and not list(pytester.path.glob("boot-*"))


def test_the_suites_own_xdist_defaults_keep_the_vcan_group_on_one_worker(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    """-n N without --dist: tests/conftest.py makes it loadgroup and passes that on to the workers (which parse
    the command line again without it): one boot in one worker."""
    _not_in_a_worker(monkeypatch)
    suite = Path(__file__).resolve().parent / "conftest.py"
    conftest = XDIST_CONFTEST + f"""
import importlib.util, sys
_spec = importlib.util.spec_from_file_location("toecan_suite_conftest", {str(suite)!r})
_suite = sys.modules["toecan_suite_conftest"] = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_suite)
pytest_cmdline_main = _suite.pytest_cmdline_main
pytest_configure_node = _suite.pytest_configure_node
"""
    pytester.makeconftest(conftest)
    pytester.makepyfile(test_inner=XDIST_TESTS)
    for args, workers in ((("-n", "3"), 3), (("-n", "2"), 2)):  # -n N alone: still loadgroup
        for old in [*pytester.path.glob("boot-*"), *pytester.path.glob("detect-*")]:
            old.unlink()
        result = pytester.runpytest_subprocess("-p", "no:cacheprovider", *args)
        result.assert_outcomes(passed=5)
        result.stdout.fnmatch_lines([f"*{workers} workers *5 items*"])
        assert len(list(pytester.path.glob("boot-gw*"))) == 1, args
        assert len(list(pytester.path.glob("detect-*"))) == 1, args


def test_vcan_items_get_the_xdist_group_only_in_a_worker(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Without xdist (-p no:xdist) the run is the single-process one: no group marker, vcan items last;
    in every worker the vcan items come first, in their group."""
    _not_in_a_worker(monkeypatch)
    conftest = XDIST_CONFTEST + """
import pytest

@pytest.hookimpl(wrapper=True)
def pytest_collection_finish(session):  # the final order (in a worker: the one it sends the controller)
    yield
    (ROOT / f"order-{WORKER}").write_text(" ".join(
        i.name + ("@" + i.get_closest_marker("xdist_group").args[0] if i.get_closest_marker("xdist_group") else "")
        for i in session.items))
"""
    pytester.makeconftest(conftest)
    pytester.makepyfile(test_inner=XDIST_TESTS.replace("os.environ['PYTEST_XDIST_WORKER']", "'main'"))
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "-p", "no:xdist")
    result.assert_outcomes(passed=5)
    assert (pytester.path / "order-controller").read_text().split() == [
        "test_host_a", "test_host_b", "test_host_c", "test_vcan_one", "test_vcan_two"]
    result = _xdist_run(pytester, conftest=conftest)
    result.assert_outcomes(passed=5)
    orders = {p.name: p.read_text().split() for p in pytester.path.glob("order-gw*")}
    assert sorted(orders) == ["order-gw0", "order-gw1", "order-gw2"]  # every worker collects the whole session
    for order in orders.values():
        assert order == ["test_vcan_one@vcan", "test_vcan_two@vcan", "test_host_a", "test_host_b", "test_host_c"]


def test_using_vcan_channel_marks_a_test_vcan(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(
        test_fixture="""
        def test_uses_the_channel(vcan_channel):
            pass

        def test_plain():
            pass
        """
    )
    result = pytester.runpytest_inprocess("-p", "no:cacheprovider", "-m", "not vcan")
    result.assert_outcomes(passed=1, deselected=1)


def test_a_failing_test_shows_its_processes_output(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(
        test_procs="""
        import sys
        def test_peer_fails(can_processes):
            can_processes.start([sys.executable, "-c", "print('peer says hello'); print('ready'); import time; time.sleep(30)"], name="peer", ready="^ready$")
            assert False, "the test itself failed"
        """
    )
    result = pytester.runpytest_inprocess("-p", "no:cacheprovider")
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["*process peer*", "*peer says hello*"])


# -- processes --------------------------------------------------------------------


def _py(code: str) -> list[str]:
    return [sys.executable, "-c", textwrap.dedent(code)]


def test_a_process_is_ready_on_its_line_and_stops_on_sigterm() -> None:
    process = CanProcess(
        _py("import time; print('booting'); time.sleep(0.2); print('ready on vcan0'); time.sleep(30)"),
        name="peer",
        ready=r"^ready on (\w+)$",
    )
    with process:
        assert process.running
        assert process.lines[:2] == ["booting", "ready on vcan0"]
        assert process.wait_for_line(r"on (\w+)").group(1) == "vcan0"
    assert process.returncode == -signal.SIGTERM
    assert not process.killed


def test_a_process_that_dies_before_ready_raises_with_its_output() -> None:
    process = CanProcess(_py("import sys; print('fatal: no bus'); sys.exit(3)"), name="sensor", ready="^ready$")
    with pytest.raises(CanProcessError) as excinfo:
        process.start()
    message = str(excinfo.value)
    assert "sensor exited with status 3 before it was ready" in message
    assert "fatal: no bus" in message


def test_a_process_not_ready_in_time_is_stopped() -> None:
    process = CanProcess(
        _py("import time; print('still booting'); time.sleep(30)"), ready="^ready$", ready_timeout_s=0.5
    )
    with pytest.raises(
        CanProcessError, match=r"was not ready within 0.5 s \(waiting for a line matching '\^ready\$'\)"
    ):
        process.start()
    assert process.returncode == -signal.SIGTERM


def test_a_process_ignoring_sigterm_is_killed() -> None:
    code = "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); print('ready'); time.sleep(30)"
    process = CanProcess(_py(code), ready="^ready$", stop_timeout_s=0.5).start()
    assert process.stop() == -signal.SIGKILL
    assert process.killed
    assert "(killed)" in process.describe()


def test_stopping_a_process_ends_its_children_too() -> None:
    code = (
        "import subprocess, time; child = subprocess.Popen(['sleep', '60']); print('child', child.pid); time.sleep(60)"
    )
    process = CanProcess(_py(code), ready=r"^child \d+$").start()
    child = int(process.wait_for_line(r"^child (\d+)$").group(1))
    process.stop()
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and _alive(child):
        time.sleep(0.05)
    assert not _alive(child)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_readiness_by_predicate(tmp_path: Path) -> None:
    flag = tmp_path / "flag"
    process = CanProcess(
        _py(f"import time, pathlib; time.sleep(0.2); pathlib.Path({str(flag)!r}).touch(); time.sleep(30)"),
        ready=flag.exists,
    )
    with process:
        assert flag.exists()


def test_a_group_stops_every_process_and_describes_them() -> None:
    with ProcessGroup() as group:
        first = group.spawn(_py("import time; print('one'); time.sleep(30)"), name="one", ready="^one$")
        second = group.spawn(_py("import time; print('two'); time.sleep(30)"), name="two", ready="^two$")
        group.wait_ready()
        assert first.running and second.running
    assert first.returncode == second.returncode == -signal.SIGTERM
    text = group.describe()
    assert re.search(r"--- one: .* \[exit status -15\] ---\none", text)
    assert re.search(r"--- two: .* \[exit status -15\] ---\ntwo", text)


def test_wait_for_line_names_the_pattern_on_timeout() -> None:
    with CanProcess(_py("import time; print('ready'); time.sleep(30)"), name="quiet", ready="^ready$") as process:
        with pytest.raises(
            CanProcessError, match=r"quiet \(still running\) printed no line matching 'never' within 0.2 s"
        ):
            process.wait_for_line("never", timeout_s=0.2)


def test_an_empty_command_is_refused() -> None:
    with pytest.raises(ValueError, match="argv is empty"):
        CanProcess([])


# -- the bus fixture outside vcan ---------------------------------------------------


def test_can_bus_config_is_a_private_virtual_bus_outside_vcan(can_bus_config: BusConfig) -> None:
    import can

    assert can_bus_config.interface == "virtual" and not can_bus_config.crosses_processes
    assert can_bus_config.env() == {"CAN_INTERFACE": "virtual", "CAN_CHANNEL": can_bus_config.channel}
    with (
        can_bus_config.open() as a,
        can_bus_config.open() as b,
        can.Bus(interface="virtual", channel="someone-else") as other,
    ):
        a.send(can.Message(arbitration_id=0x181, data=b"\x01", is_extended_id=False))
        got = b.recv(timeout=1)
        assert other.recv(timeout=0.1) is None
    assert got is not None and (got.arbitration_id, bytes(got.data)) == (0x181, b"\x01")


def test_a_host_test_after_replayed_vcan_tests_in_another_package_is_set_up_cleanly(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Replayed vcan items skip pytest's run protocol; the package of the host test before them must still be
    # torn down, or the next host test elsewhere errors with "previous item was not torn down properly".
    pkg = pytester.mkpydir("aaa")
    (pkg / "test_a_host.py").write_text("def test_host():\n    assert True\n")
    (pkg / "test_b_vcan.py").write_text("import pytest\npytestmark = pytest.mark.vcan\n\ndef test_v():\n    assert True\n")
    pytester.makepyfile(test_c_after="def test_after():\n    assert True\n")

    def unavailable(mode: str, **kw: object) -> VcanEnvironment:
        raise VcanUnavailable("No vcan: linux.uml not found (user-mode-linux)")

    monkeypatch.setattr(vcan, "detect", unavailable)
    result = pytester.runpytest_inprocess("-p", "no:cacheprovider", "--vcan-mode=uml")
    result.assert_outcomes(passed=2, failed=1, errors=0)
