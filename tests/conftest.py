"""Fixtures shared by the whole test suite (the vcan harness itself is the toecan pytest plugin)."""

from __future__ import annotations

from pathlib import Path

import pytest

# pytester runs small inner pytest sessions: the harness tests replay fake UML runs through it.
pytest_plugins = ["pytester"]


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository's top directory (where pyproject.toml, eds/ and dbc/ are)."""
    return Path(__file__).resolve().parent.parent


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
