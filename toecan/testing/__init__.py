"""Test support for toecan and for projects that integrate it (pytest plugin, vcan harness).

Public API (imported lazily, so loading the pytest plugin stays cheap):

- :class:`CanProcess`, :class:`ProcessGroup`, :class:`CanProcessError` — processes on the bus;
- :class:`BusConfig`, :class:`FrameWatcher` — which bus a test uses, frames seen on it;
- :func:`detect`, :class:`VcanEnvironment`, :class:`VcanUnavailable` — where vcan tests can run;
- :func:`run_in_uml`, :class:`UmlKernel`, :class:`UmlResult` — one command inside User-Mode Linux;
- :class:`CanUtils` — paths of candump/cansend (the ``can_utils`` fixture);
- :func:`wait_until` — poll a condition with a timeout that names what was awaited;
- :func:`chromium`, :class:`Chromium`, :class:`BrowserUnavailable` — a headless Chromium for HTML pages
  (installed from Debian's packages when missing, as root).

The fixtures ``vcan_channel``, ``can_bus_config``, ``can_processes`` and ``can_utils``
come from the plugin :mod:`toecan.testing.plugin`, loaded by pytest automatically.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "CanProcess": "processes",
    "CanProcessError": "processes",
    "ProcessGroup": "processes",
    "BusConfig": "bus",
    "FrameWatcher": "bus",
    "detect": "vcan",
    "VcanEnvironment": "vcan",
    "VcanUnavailable": "vcan",
    "run_in_uml": "uml",
    "UmlKernel": "uml",
    "UmlResult": "uml",
    "CanUtils": "plugin",
    "wait_until": "waiting",
    "chromium": "browser",
    "Chromium": "browser",
    "BrowserUnavailable": "browser",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'toecan.testing' has no attribute {name!r}")
    return getattr(importlib.import_module(f"toecan.testing.{module}"), name)
