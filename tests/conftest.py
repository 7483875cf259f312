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


# mypy's cold run (no .mypy_cache in a fresh clone) takes 15 s to over a minute of one core. It does not
# depend on anything the tests do, so when test_lint's mypy test is selected it starts in the background as
# soon as collection ends, beside the tests that mostly wait on simulated time, and the test collects its
# result (the same command, the same verdict). Stopped at the end if the test never ran (-x, a crash).
MYPY_ARGS = ("mypy", "--cache-dir", str(Path(__file__).resolve().parent.parent / ".mypy_cache"))


def pytest_collection_finish(session: pytest.Session) -> None:
    import subprocess
    import sys

    if any(item.nodeid.endswith("test_lint.py::test_mypy_is_clean") for item in session.items):
        session.config._toecan_mypy = subprocess.Popen(  # type: ignore[attr-defined]
            [sys.executable, "-m", *MYPY_ARGS], cwd=Path(__file__).resolve().parent.parent,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def pytest_sessionfinish(session: pytest.Session) -> None:
    proc = getattr(session.config, "_toecan_mypy", None)
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.communicate()
