"""Fixtures shared by the whole test suite (the vcan harness itself is the toecan pytest plugin)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

# pytester runs small inner pytest sessions: the harness tests replay fake UML runs through it.
pytest_plugins = ["pytester"]


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository's top directory (where pyproject.toml, eds/ and dbc/ are)."""
    return Path(__file__).resolve().parent.parent


@dataclass
class DemoRun:
    """What one ``run_demo`` gave: its result, its progress lines, its live readings, the job it was given."""

    result: Any
    lines: list[str]
    live: list[Any]
    job: dict[str, str]


@pytest.fixture(scope="session")
def demo_run() -> DemoRun:
    """One whole demo (``run_demo`` as ``toecan demo`` runs it: seed 0, its grade and configuration, 1 s of live
    readings, a job) that several tests assert on: a run takes 30-60 s (test_demo: accuracy, JSON and text;
    test_report_cli: the report's meta, job and rounding)."""
    from toecan.demo import run_demo

    job = {"make": "Volkswagen", "model": "Golf VII", "vin": "WVWZZZAUZFW123456", "plate": "B-TC 1234",
           "technician": "A. Mechanic", "shop": "Example Garage", "date": "2026-12-16"}
    lines: list[str] = []
    live: list[Any] = []
    result = run_demo(progress=lines.append, live_s=1.0, live=lambda t, r: live.append(r), job=job)
    return DemoRun(result, lines, live, job)


# The suite runs in parallel with pytest-xdist (the test extra installs it): most end-to-end tests wait on
# simulated time (sensors at 100 Hz, a technician's motions), so even 2 cores run 3 workers' worth of them.
# Set here rather than in pyproject's addopts so that `-p no:xdist` (or a plain pytest without it) still
# runs the suite as one process; `-n N` / `-n 0` on the command line choose for themselves. --dist loadgroup
# keeps each xdist_group on one worker (the vcan tests: one User-Mode Linux boot; see below for the rest).
#: 3 workers by default (9½ min against 19½ in one process on the loaded 2-core machine; -n 2 took 12½);
#: `-n 0` or `-p no:xdist` runs the suite in one process.
XDIST_WORKERS = 3


@pytest.hookimpl(tryfirst=True)
def pytest_cmdline_main(config: pytest.Config) -> None:
    option = config.option
    workerinput = getattr(config, "workerinput", None)
    if workerinput is not None:
        # A worker parses the command line again (without what this hook set in the controller), and only
        # with loadgroup does it send the controller the items' xdist groups: without them the vcan tests
        # would spread over the workers, each booting User-Mode Linux.
        if workerinput.get("toecan_dist") == "loadgroup":
            option.loadgroup = True
        return
    if not config.pluginmanager.hasplugin("xdist") or option.collectonly or option.usepdb:
        return
    if option.numprocesses is not None:  # -n N: N workers, still loadgroup (xdist's own default, load, would
        if option.numprocesses and option.dist == "no":  # spread the vcan tests: one UML boot per worker)
            option.dist = "loadgroup"  # this runs before xdist's own tryfirst hook (a conftest registers later)
        return
    option.numprocesses = XDIST_WORKERS
    if option.dist == "no":
        option.dist = "loadgroup"
    option.tx = ["popen"] * XDIST_WORKERS  # what xdist's own pytest_cmdline_main makes of -n


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node: Any) -> None:  # pytest-xdist, in the controller: what each worker is given
    node.workerinput["toecan_dist"] = node.config.option.dist


# mypy's cold run (no .mypy_cache in a fresh clone) takes 15 s to over a minute of one core. It does not
# depend on anything the tests do, so when test_lint's mypy test is selected it starts in the background as
# soon as collection ends, beside the tests that mostly wait on simulated time, and the test collects its
# result (the same command, the same verdict). Stopped at the end if the test never ran (-x, a crash).
MYPY_ARGS = ("mypy", "--cache-dir", str(Path(__file__).resolve().parent.parent / ".mypy_cache"))


def pytest_collection_finish(session: pytest.Session) -> None:
    import subprocess
    import sys

    # Under pytest-xdist every worker collects test_mypy_is_clean but only one runs it, and which one is not
    # known yet: there the test runs mypy itself (beside the other workers' tests).
    if hasattr(session.config, "workerinput"):
        return
    if any(item.nodeid.endswith("test_lint.py::test_mypy_is_clean") for item in session.items):
        session.config._toecan_mypy = subprocess.Popen(  # type: ignore[attr-defined]
            [sys.executable, "-m", *MYPY_ARGS], cwd=Path(__file__).resolve().parent.parent,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def pytest_sessionfinish(session: pytest.Session) -> None:
    proc = getattr(session.config, "_toecan_mypy", None)
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.communicate()


# pytest-xdist (`-n 3 --dist loadgroup` from pyproject's addopts): a module- or session-scoped fixture is set up
# once in every worker that runs a test using it. The expensive ones (demo_run: a whole demo; the module fixtures
# that run a procedure or start a browser) would run up to once per worker, so the tests sharing one stay
# together in one xdist group (one worker). Tests that already have a group (vcan: the harness's) keep it.
SHARED_SCOPES = ("module", "package", "session")
#: Cheap shared fixtures (pytest's own, the harness's): no reason to keep their tests together.
CHEAP_SHARED = {"repo_root", "vcan_channel", "can_utils", "tmp_path_factory", "tmpdir_factory", "pytestconfig",
                "worker_id", "testrun_uid", "record_testsuite_property"}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not hasattr(config, "workerinput"):
        return
    for item in items:
        if item.get_closest_marker("xdist_group") is not None:
            continue
        info = getattr(item, "_fixtureinfo", None)
        defs = info.name2fixturedefs if info is not None else {}
        shared = {name: fixturedefs[-1].scope for name, fixturedefs in defs.items()
                  if name not in CHEAP_SHARED and fixturedefs and fixturedefs[-1].scope in SHARED_SCOPES}
        if shared:
            where = item.path.name + ":" if "module" in shared.values() or "package" in shared.values() else ""
            item.add_marker(pytest.mark.xdist_group(where + ",".join(sorted(shared))))
