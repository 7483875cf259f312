"""pytest plugin (entry point ``toecan``): the ``vcan`` marker, its harness, and bus fixtures.

Tests marked ``vcan`` (or using the ``vcan_channel`` fixture, which marks them)
need a real SocketCAN vcan interface. Where one exists or can be created they
run in this process. Where the kernel has no CAN, User-Mode Linux boots once
and runs all the session's vcan tests inside it, in a background thread that
starts when collection ends, so the boot and the vcan tests overlap the host
tests (the vcan items run last); each test's reports come back to the host and
are replayed as that test's own, so the summary shows them passed or failed,
never skipped. When neither works,
each vcan test fails with the message of :class:`toecan.testing.vcan.VcanUnavailable`.

The plugin is loaded in every pytest run where toecan is installed, so it
does nothing (and imports nothing heavy) unless vcan tests are collected.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import threading
import traceback
import uuid
from collections.abc import Callable, Generator, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, cast

import pytest

if TYPE_CHECKING:
    from toecan.testing.bus import BusConfig
    from toecan.testing.processes import ProcessGroup
    from toecan.testing.reports import InnerRun
    from toecan.testing.uml import UmlResult
    from toecan.testing.vcan import VcanEnvironment

HARNESS = "toecan-vcan-harness"
MARKER = "vcan"
DEFAULT_UML_TIMEOUT_S = 600.0
#: pytest-xdist group of every vcan item (``--dist loadgroup``: one worker, one UML boot).
XDIST_GROUP = "vcan"
WORKEROUTPUT_KEY = "toecan_vcan_lines"

#: Host variables passed into UML besides the ones the harness sets (the inside is bare by design).
PASSED_ENV = (
    "CI",
    "PYTHONPATH",
    "PYTHONHASHSEED",
    "PYTHONDONTWRITEBYTECODE",
    "PYTHONWARNINGS",
    "PYTHONUTF8",
    "VIRTUAL_ENV",
    "PYTEST_DISABLE_PLUGIN_AUTOLOAD",  # with it, the plugin comes from the -p options passed through
)

_GROUPS = pytest.StashKey[list["ProcessGroup"]]()


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("toecan", "toecan vcan harness")
    group.addoption(
        "--vcan-mode",
        choices=("auto", "native", "uml"),
        default=None,
        help="where tests marked vcan run: auto (native vcan if possible, else User-Mode Linux), "
        "native, or uml (default: $TOECAN_VCAN_MODE or auto). Deselect them with -m 'not vcan'.",
    )
    group.addoption(
        "--uml-timeout",
        type=float,
        default=None,
        metavar="SECONDS",
        help=f"limit for the whole User-Mode Linux run of the vcan tests (default {DEFAULT_UML_TIMEOUT_S:.0f})",
    )
    group.addoption(
        "--uml-foreground",
        action="store_true",
        default=False,
        help="run the User-Mode Linux batch when the first vcan test comes up, not beside the host tests",
    )
    # Internal: the inner run inside UML writes its reports here.
    group.addoption("--toecan-report-to", default=None, help=argparse.SUPPRESS)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "vcan: needs a real SocketCAN vcan interface (run natively or inside User-Mode Linux, never skipped)",
    )
    report_to = config.getoption("toecan_report_to")
    if report_to:
        from toecan.testing.reports import ReportWriter

        config.pluginmanager.register(ReportWriter(config, report_to), "toecan-report-writer")
    config.pluginmanager.register(VcanHarness(config), HARNESS)


def _in_xdist_worker(config: pytest.Config) -> bool:
    """A pytest-xdist worker (each collects the whole session; the controller hands it some items)."""
    return hasattr(config, "workerinput")


def _is_vcan(item: pytest.Item) -> bool:
    return item.get_closest_marker(MARKER) is not None


class VcanHarness:
    """Session state: the environment decision (made once, lazily) and the UML batch result."""

    def __init__(self, config: pytest.Config) -> None:
        self.config = config
        self._decided = False
        self._env: VcanEnvironment | None = None
        self._error: str | None = None
        self._batch: UmlBatch | None = None
        self._error_shown_in: str | None = None
        self._background: threading.Thread | None = None
        self._cancel = threading.Event()
        self._pending_lines: list[str] = []
        self._lines_lock = threading.Lock()
        self._worker_lines: list[str] = []
        self._from_workers: list[str] = []

    # -- decision ---------------------------------------------------------
    def mode(self) -> str:
        return str(self.config.getoption("vcan_mode") or os.environ.get("TOECAN_VCAN_MODE") or "auto")

    def environment(self) -> VcanEnvironment | None:
        """The decision, or ``None`` with :attr:`error` set; decided at the first vcan test."""
        if not self._decided:
            self._decided = True
            from toecan.testing import vcan

            try:
                self._env = vcan.detect(self.mode(), log=self.write_line)
            except vcan.VcanUnavailable as exc:
                self._error = str(exc)
            except ValueError as exc:  # a bad mode from --vcan-mode or TOECAN_VCAN_MODE
                self._error = f"{exc} (from --vcan-mode or TOECAN_VCAN_MODE)"
            except Exception:
                self._error = "toecan vcan harness failed while looking for vcan:\n" + traceback.format_exc()
            if self._env is not None and self._env.mode == "native" and os.environ.get("TOECAN_IN_UML") != "1":
                self.write_line(f"toecan: vcan tests run on {self._env.describe()}")
        return self._env

    @property
    def error(self) -> str:
        return self._error or "no vcan environment"

    def error_for(self, item: pytest.Item) -> str:
        """The full story for the first failing vcan test, its headline plus a pointer for the rest."""
        return _once(self, item, self.error)

    def write_line(self, line: str) -> None:
        if threading.current_thread() is not threading.main_thread():
            with self._lines_lock:  # the terminal belongs to the main thread: it prints these at its next hook
                self._pending_lines.append(line)
            return
        self._flush_lines()
        if _in_xdist_worker(self.config):  # a worker's terminal goes nowhere: the controller prints these
            self._worker_lines.append(line)
            return
        reporter = self.config.pluginmanager.get_plugin("terminalreporter")
        if reporter is not None:
            # In -q mode the progress dots leave the line open and ensure_newline() does not see it.
            writer = getattr(reporter, "_tw", None)
            if getattr(writer, "width_of_current_line", 0):
                reporter.write("\n")
            reporter.write_line(line)
        else:
            print(line, file=sys.stderr, flush=True)

    def _flush_lines(self) -> None:
        with self._lines_lock:
            lines, self._pending_lines = self._pending_lines, []
        for line in lines:
            self.write_line(line)

    # -- background batch ---------------------------------------------------
    def _prepare(self, items: list[pytest.Item]) -> None:
        """Decide the environment and, without kernel CAN, run the UML batch (in the background thread, or
        at the first vcan test with ``--uml-foreground``)."""
        env = self.environment()
        if env is not None and env.mode != "native" and not self._cancel.is_set():
            self._batch = UmlBatch(self.config, env, items, self.write_line, cancel=self._cancel)
            self._batch.run()

    def _join_background(self) -> None:
        if self._background is not None:
            self._background.join()
            self._background = None
        self._flush_lines()

    # -- hooks --------------------------------------------------------------
    @pytest.hookimpl(trylast=True)
    def pytest_collection_finish(self, session: pytest.Session) -> None:
        """Move the vcan items last and start their environment (and UML batch) beside the host tests.

        In a pytest-xdist worker the vcan items are already first (see :meth:`_vcan_first`) and the batch
        runs in the foreground of the one worker that gets them, when the first of them comes up."""
        vcan_items = [i for i in session.items if _is_vcan(i)]
        if not vcan_items or session.config.option.collectonly or os.environ.get("TOECAN_IN_UML") == "1":
            return
        if _in_xdist_worker(self.config):
            return
        session.items[:] = [i for i in session.items if not _is_vcan(i)] + vcan_items
        if self.config.getoption("uml_foreground"):
            return
        self._background = threading.Thread(
            target=self._prepare, args=(vcan_items,), name="toecan-vcan-batch", daemon=True
        )
        self._background.start()

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        if self._pending_lines:
            self._flush_lines()

    @pytest.hookimpl(wrapper=True)  # marks before -m deselects by marker; orders after it
    def pytest_collection_modifyitems(self, items: list[pytest.Item]) -> Generator[None, None, None]:
        in_worker = _in_xdist_worker(self.config)
        for item in items:
            if "vcan_channel" in getattr(item, "fixturenames", ()) and not _is_vcan(item):
                item.add_marker(MARKER)
            if in_worker and _is_vcan(item):
                # --dist loadgroup hands one group to one worker: one UML boot for all vcan tests
                item.add_marker(pytest.mark.xdist_group(XDIST_GROUP))
        yield
        if in_worker and os.environ.get("TOECAN_IN_UML") != "1":
            # Under pytest-xdist the vcan items come first: the worker that gets them boots UML at once while
            # the other workers run the host tests. The controller schedules in the order the workers
            # collected, which xdist sends before pytest_collection_finish's trylast hooks would reorder.
            items[:] = [i for i in items if _is_vcan(i)] + [i for i in items if not _is_vcan(i)]

    @pytest.hookimpl(tryfirst=True)
    def pytest_runtest_protocol(self, item: pytest.Item, nextitem: pytest.Item | None) -> bool | None:
        if not _is_vcan(item):
            return None
        from toecan.testing import reports

        self._join_background()
        env = self.environment()
        if env is None:
            reports.replay(item, reports.failed_item_reports(item, self.error_for(item)))
            _teardown_towards(item, nextitem)
            return True
        if env.mode == "native":
            return None
        if self._batch is None:  # --uml-foreground: the batch was not started beside the host tests
            self._prepare([i for i in item.session.items if _is_vcan(i)])
        assert self._batch is not None
        reports.replay(item, self._batch.reports_for(item))
        _teardown_towards(item, nextitem)
        return True

    @pytest.hookimpl(wrapper=True)
    def pytest_runtest_makereport(
        self, item: pytest.Item, call: pytest.CallInfo[None]
    ) -> Generator[None, pytest.TestReport, pytest.TestReport]:
        report = yield
        groups = item.stash.get(_GROUPS, [])
        if report.failed and groups:
            for group in groups:
                for process in group:
                    report.sections.append((f"process {process.name}", process.describe()))
        return report

    def pytest_terminal_summary(self, terminalreporter: pytest.TerminalReporter) -> None:
        self._flush_lines()
        if self._batch is not None:
            terminalreporter.write_line(self._batch.summary())
        for line in self._from_workers:
            terminalreporter.write_line(line)

    # -- pytest-xdist: a worker's lines reach the controller's terminal through workeroutput --
    @pytest.hookimpl(tryfirst=True)  # before xdist's worker sends workeroutput in its own sessionfinish
    def pytest_sessionfinish(self, session: pytest.Session) -> None:
        output = getattr(self.config, "workeroutput", None)
        if output is None:
            return
        self._flush_lines()
        lines = list(self._worker_lines)
        if self._batch is not None:
            lines.append(self._batch.summary())
        if lines:
            output[WORKEROUTPUT_KEY] = lines

    @pytest.hookimpl(optionalhook=True)
    def pytest_testnodedown(self, node: object, error: object) -> None:
        output = getattr(node, "workeroutput", None) or {}
        worker = getattr(node, "gateway", None)
        name = getattr(worker, "id", "worker")
        self._from_workers += [f"{line} [{name}]" for line in output.get(WORKEROUTPUT_KEY, [])]

    def pytest_unconfigure(self) -> None:
        if self._background is not None:  # the run ended (-x, ^C) before any vcan test came up
            self._cancel.set()
            self._background.join(timeout=30)
        if self._batch is not None:
            self._batch.cleanup()


def _teardown_towards(item: pytest.Item, nextitem: pytest.Item | None) -> None:
    """What pytest's own teardown phase does after an item: tear down the collectors ``nextitem`` does not need.

    A replayed item skips pytest's run protocol, so without this the package and
    module of the host test before it stay set up, and the next host test in
    another package fails with "previous item was not torn down properly".
    """
    item.session._setupstate.teardown_exact(nextitem)  # what _pytest.runner.pytest_runtest_teardown does


class UmlBatch:
    """All vcan items of the session, run by one inner pytest in one UML boot."""

    def __init__(
        self,
        config: pytest.Config,
        env: VcanEnvironment,
        items: list[pytest.Item],
        log: Callable[[str], None],
        cancel: threading.Event | None = None,
    ) -> None:
        self.config = config
        self.cancel = cancel
        self.env = env
        self.items = items
        self.log = log
        self.result: UmlResult | None = None
        self.inner: InnerRun | None = None
        self.error: str | None = None
        self.run_dir: Path | None = None
        self._error_shown_in: str | None = None

    def run(self) -> None:
        from toecan.testing import reports, uml

        assert self.env.kernel is not None
        self.run_dir = self._make_run_dir()
        report_path = self.run_dir / "reports.jsonl"
        argv = self.inner_argv(report_path)
        timeout = self.config.getoption("uml_timeout") or DEFAULT_UML_TIMEOUT_S
        self.log(
            f"toecan: the kernel has no usable CAN; running {len(self.items)} vcan tests in one "
            f"User-Mode Linux boot ({self.env.kernel.version}; logs in {self.run_dir})"
        )
        try:
            self.result = uml.run_in_uml(
                argv,
                cwd=self.config.invocation_params.dir,
                env=self.inner_env(),
                timeout_s=timeout,
                log_dir=self.run_dir,
                kernel=self.env.kernel,
                channels=(self.env.channel,),
                cancel=self.cancel,
            )
        except Exception:
            self.error = "toecan vcan harness could not run User-Mode Linux:\n" + traceback.format_exc()
        self.inner = reports.read_inner_run(report_path)
        if self.result is not None:
            self.log(
                f"toecan: User-Mode Linux run took {self.result.duration_s:.1f} s "
                f"(inner pytest exit status {self.result.status if self.result.status is not None else 'unknown'})"
            )

    def inner_argv(self, report_path: Path) -> list[str]:
        """The inner pytest command: exactly these items, the host's reporting options, no cache."""
        config = self.config
        option = config.option
        argv = [sys.executable, "-m", "pytest", "--toecan-report-to", str(report_path)]
        # one process inside (-p no:xdist: a project may turn pytest-xdist on from a conftest, not only addopts)
        argv += ["-p", "no:cacheprovider", "-p", "no:xdist", "--color=no", "-o", "addopts=", "-rfE"]
        argv += ["--rootdir", str(config.rootpath)]
        if config.inipath is not None:
            argv += ["-c", str(config.inipath)]
        assert self.run_dir is not None
        argv += ["--basetemp", str(self.run_dir / "basetemp")]
        argv += [f"--tb={option.tbstyle}", f"--capture={option.capture}"]
        if option.verbose > 0:
            argv.append("-" + "v" * option.verbose)
        if getattr(option, "showlocals", False):
            argv.append("-l")
        for warning in getattr(option, "pythonwarnings", None) or []:
            argv += ["-W", warning]
        argv += _plugin_args(config.invocation_params.args)
        argv += [_absolute_nodeid(item) for item in self.items]
        return argv

    def inner_env(self) -> dict[str, str]:
        """The bare environment inside UML: enough to run the venv's Python and find vcan."""
        from toecan.testing.uml import SYSTEM_PATH

        env = {
            "PATH": f"{os.path.dirname(sys.executable)}:{SYSTEM_PATH}",
            "HOME": os.environ.get("HOME", "/root"),
            "LANG": "C.UTF-8",
            "LC_ALL": "C.UTF-8",
            "TERM": "dumb",
            "PYTHONUNBUFFERED": "1",
        }
        for name in PASSED_ENV:
            if name in os.environ:
                env[name] = os.environ[name]
        for name, value in os.environ.items():
            if name.startswith("TOECAN_"):
                env[name] = value
        env["TOECAN_IN_UML"] = "1"
        env["TOECAN_VCAN"] = self.env.channel
        return env

    def _make_run_dir(self) -> Path:
        base = self.config.rootpath / ".uml"
        try:
            base.mkdir(exist_ok=True)
            return Path(tempfile.mkdtemp(prefix="run-", dir=base))
        except OSError:
            return Path(tempfile.mkdtemp(prefix="toecan-uml-run-"))

    def reports_for(self, item: pytest.Item) -> list[pytest.TestReport]:
        from toecan.testing import reports

        inner = self.inner or reports.InnerRun()
        serialized = inner.reports.get(item.nodeid, [])
        note = f"ran inside User-Mode Linux on {self.env.channel}; logs in {self.run_dir}"
        return reports.reports_for_item(
            item, serialized, missing_reason=lambda: self._missing_reason(item, inner), note=note
        )

    def _missing_reason(self, item: pytest.Item, inner: InnerRun) -> str:
        if self.error:
            return _once(self, item, self.error)
        if item.nodeid in inner.started:
            what = f"{item.nodeid} started inside User-Mode Linux but its reports are incomplete"
        else:
            what = f"no report for {item.nodeid} came back from User-Mode Linux"
        parts = [what]
        if inner.last_started and inner.last_started != item.nodeid:
            parts.append(f"(the last test that started inside was {inner.last_started})")
        problems = inner.problems()
        if problems:
            parts.append(problems)
        if self.result is not None:
            parts.append(_once(self, item, self.result.describe()))
        return "\n".join(parts)

    def all_passed(self) -> bool:
        return self.result is not None and self.result.status == 0 and all(map(self._item_passed, self.items))

    def summary(self) -> str:
        failed = [i.nodeid for i in self.items if not self._item_passed(i)]
        where = f"{self.run_dir}" if not self.all_passed() else "removed (all passed)"
        took = f"{self.result.duration_s:.1f} s" if self.result else "n/a"
        return (
            f"toecan: {len(self.items)} vcan tests ran in User-Mode Linux ({took}, "
            f"{len(self.items) - len(failed)} passed, {len(failed)} not); UML logs: {where}"
        )

    def _item_passed(self, item: pytest.Item) -> bool:
        data = self.inner.reports.get(item.nodeid, []) if self.inner else []
        whens = {d.get("when"): d.get("outcome") for d in data}
        return (
            whens.get("teardown") == "passed"
            and whens.get("setup") == "passed"
            and whens.get("call") in ("passed", "skipped")
        )

    def cleanup(self) -> None:
        if self.run_dir is not None and self.all_passed():
            shutil.rmtree(self.run_dir, ignore_errors=True)


def _once(holder: VcanHarness | UmlBatch, item: pytest.Item, text: str) -> str:
    """``text`` in full the first time; later only its first line and where the rest is."""
    first = holder._error_shown_in
    if first is None or first == item.nodeid:
        holder._error_shown_in = item.nodeid
        return text
    return f"{text.splitlines()[0]}\n(the full message is in the failure of {first})"


def _absolute_nodeid(item: pytest.Item) -> str:
    """The node id with its file as an absolute path, valid from any working directory."""
    _, sep, rest = item.nodeid.partition("::")
    return f"{item.path}{sep}{rest}"


def _plugin_args(args: tuple[str, ...]) -> list[str]:
    """The host's ``-p NAME`` options (plugins the tests may need), in order."""
    out: list[str] = []
    it = iter(args)
    for arg in it:
        if arg == "-p":
            value = next(it, None)
            if value is not None:
                out += ["-p", value]
        elif arg.startswith("-p") and len(arg) > 2:
            out += ["-p", arg[2:]]
    return out


# -- fixtures ---------------------------------------------------------------


@pytest.fixture(scope="session")
def vcan_channel(request: pytest.FixtureRequest) -> str:
    """The vcan interface name (e.g. ``vcan0``); using it marks the test ``vcan``."""
    harness = cast(VcanHarness, request.config.pluginmanager.get_plugin(HARNESS))
    env = harness.environment()
    if env is None:
        pytest.fail(harness.error, pytrace=False)
    if env.mode != "native":
        pytest.fail(
            "vcan_channel was requested outside the vcan harness (only tests marked vcan get it)", pytrace=False
        )
    return env.channel


@pytest.fixture
def can_bus_config(request: pytest.FixtureRequest) -> BusConfig:
    """SocketCAN on the vcan interface for tests marked vcan, else a private python-can virtual bus."""
    from toecan.testing.bus import BusConfig

    if request.node.get_closest_marker(MARKER) is not None:
        return BusConfig("socketcan", request.getfixturevalue("vcan_channel"))
    return BusConfig("virtual", f"toecan-{uuid.uuid4().hex[:12]}")


@pytest.fixture
def can_processes(request: pytest.FixtureRequest) -> Iterator[ProcessGroup]:
    """A :class:`ProcessGroup` stopped after the test; a failed test shows every process's output."""
    from toecan.testing.processes import ProcessGroup

    group = ProcessGroup()
    request.node.stash.setdefault(_GROUPS, []).append(group)
    try:
        yield group
    finally:
        group.stop_all()


@pytest.fixture(scope="session")
def can_utils() -> CanUtils:
    """Paths of can-utils' ``candump`` and ``cansend``; fails saying so when they are missing."""
    found = {name: shutil.which(name) for name in ("candump", "cansend")}
    missing = [name for name, path in found.items() if path is None]
    if missing:
        pytest.fail(
            f"can-utils is not installed ({', '.join(missing)} not on PATH): apt-get install can-utils",
            pytrace=False,
        )
    return CanUtils(candump=str(found["candump"]), cansend=str(found["cansend"]))


class CanUtils:
    """Where can-utils' programs are."""

    def __init__(self, *, candump: str, cansend: str) -> None:
        self.candump = candump
        self.cansend = cansend

    def __repr__(self) -> str:
        return f"CanUtils(candump={self.candump!r}, cansend={self.cansend!r})"


__all__ = ["VcanHarness", "UmlBatch", "vcan_channel", "can_bus_config", "can_processes", "can_utils", "CanUtils"]

from toecan.testing.fixtures import canopen_network, sim_sensors  # noqa: E402,F401  (simulated-sensor fixtures)
