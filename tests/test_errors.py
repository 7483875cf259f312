"""One error root: every exception class toecan defines is a ``toecan.errors.ToecanError``.

The walk imports every toecan module, so a new bare ``class FooError(ValueError)``
anywhere in toecan fails here.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

import toecan
from toecan.errors import ToecanError


def _toecan_modules() -> list[str]:
    names = []
    for info in pkgutil.walk_packages(toecan.__path__, "toecan."):
        if info.name.rsplit(".", 1)[-1] == "__main__":  # runs the CLI when imported
            continue
        names.append(info.name)
    return names


def _exception_classes() -> dict[str, type[BaseException]]:
    """Every Exception subclass defined (not just imported) in a toecan module, nested ones too."""
    found: dict[str, type[BaseException]] = {}

    def visit(owner: object, module: str) -> None:
        for _, obj in inspect.getmembers(owner, inspect.isclass):
            if obj.__module__ != module or f"{module}.{obj.__qualname__}" in found:
                continue
            if issubclass(obj, Exception):
                found[f"{module}.{obj.__qualname__}"] = obj
            visit(obj, module)

    for name in _toecan_modules():
        visit(importlib.import_module(name), name)
    return found


def test_walk_finds_toecan_modules_and_their_exceptions() -> None:
    names = _toecan_modules()
    assert "toecan.protocol.codec" in names and "toecan.master.errors" in names
    found = _exception_classes()
    # a few known ones, so an empty walk cannot pass the test below
    for qual in ("toecan.protocol.codec.PdoLengthError", "toecan.master.errors.MasterError",
                 "toecan.calibration.CalibrationError", "toecan.sdoserver._Abort"):
        assert qual in found


def test_every_toecan_exception_is_a_toecan_error() -> None:
    bare = sorted(q for q, cls in _exception_classes().items() if not issubclass(cls, ToecanError))
    assert bare == [], f"exceptions outside the ToecanError root: {bare}"


@pytest.mark.parametrize(("qualname", "builtin"), [
    ("toecan.master.errors.MasterError", RuntimeError),
    ("toecan.master.errors.ConfigError", ValueError),
    ("toecan.nvm.NvmError", OSError),
    ("toecan.calibration.CalibrationError", ValueError),
    ("toecan.jsonfile.JsonFileError", ValueError),
    ("toecan.protocol.codec.PdoLengthError", ValueError),
    ("toecan.spec.SpecError", ValueError),
    ("toecan.sim.imu.SimStateError", RuntimeError),
    ("toecan.dump.tool.DumpError", ValueError),
    ("toecan.cli.common.UsageError", ValueError),
    ("toecan.testing.vcan.VcanUnavailable", RuntimeError),
])
def test_the_builtin_bases_callers_rely_on_stay(qualname: str, builtin: type[BaseException]) -> None:
    cls = _exception_classes()[qualname]
    assert issubclass(cls, ToecanError) and issubclass(cls, builtin)


def test_a_bare_exception_would_be_caught(monkeypatch: pytest.MonkeyPatch) -> None:
    """The check itself: a module-level bare exception class shows up as outside the root."""
    import toecan.jsonfile as mod

    bare = type("BareError", (ValueError,), {"__module__": mod.__name__, "__qualname__": "BareError"})
    monkeypatch.setattr(mod, "BareError", bare, raising=False)
    assert "toecan.jsonfile.BareError" in _exception_classes()
    assert not issubclass(bare, ToecanError)


def test_nvm_error_still_builds_like_an_os_error() -> None:
    from toecan.nvm import NvmError

    exc = NvmError("disk full")
    assert isinstance(exc, OSError) and isinstance(exc, ToecanError) and str(exc) == "disk full"
