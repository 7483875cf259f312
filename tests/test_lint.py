"""ruff and mypy are part of the test suite, so the README's test command (and
so CI) keeps the code lint- and type-clean; their settings are in pyproject.toml.

Run them alone with ``.venv/bin/python -m pytest tests/test_lint.py``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    # Generous timeout: mypy's first run (no cache) takes a minute or more on a loaded machine.
    return subprocess.run(
        [sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, timeout=900
    )


def test_ruff_is_clean() -> None:
    proc = _run("ruff", "check", "--no-cache", "--output-format", "concise", ".")
    assert proc.returncode == 0, f"ruff check found problems:\n{proc.stdout}{proc.stderr}"


def test_mypy_is_clean(request: pytest.FixtureRequest) -> None:
    # files, strictness and the per-module exceptions come from [tool.mypy]; the
    # cache lives in .mypy_cache (git-ignored) so a second run is quick. The run
    # conftest.py started in the background when collection ended, else one now.
    background = getattr(request.config, "_toecan_mypy", None)
    if background is not None:
        request.config._toecan_mypy = None  # type: ignore[attr-defined]  # taken: a rerun runs afresh
        stdout, stderr = background.communicate(timeout=900)
        proc = subprocess.CompletedProcess(background.args, background.returncode, stdout, stderr)
    else:
        proc = _run("mypy", "--cache-dir", str(ROOT / ".mypy_cache"))
    assert proc.returncode == 0, f"mypy found problems:\n{proc.stdout}{proc.stderr}"
