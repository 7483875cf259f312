"""A real headless Chromium for tests that look at toecan's HTML pages (screenshot, laid-out DOM).

Like the vcan harness with User-Mode Linux: when no Chromium is on PATH and
the tests run as root on Debian/Ubuntu, :func:`chromium` installs the Debian
package ``chromium`` with apt-get (logged; ``TOECAN_NO_INSTALL=1`` forbids it,
``TOECAN_CHROMIUM=/path`` names a browser). When that is impossible it raises
:class:`BrowserUnavailable` with what was tried: the test fails, never skips.

For static pages only Chromium's own command line is used (``--headless
--screenshot``, ``--dump-dom``), no driver: a page script can leave its
measurements in the DOM, and ``--dump-dom`` returns the DOM after the page's
scripts ran. Live pages (``toecan.web``) are driven with Selenium through
Debian's ``chromium-driver`` (:func:`webdriver`), installed the same way and
matched to the browser by its package: Selenium is given both paths, so it
never downloads a browser or a driver.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from toecan.errors import ToecanError

__all__ = ["BrowserUnavailable", "Chromium", "chromium", "chromedriver", "webdriver", "set_viewport", "CHROMIUM_NAMES",
           "CHROMIUM_PACKAGE", "DRIVER_PACKAGE"]

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
CHROMIUM_PACKAGE = "chromium"  # Debian's package
DRIVER_NAMES = ("chromedriver", "chromium-driver")
DRIVER_PACKAGE = "chromium-driver"  # Debian's, the same version as its chromium
ENV_DRIVER = "TOECAN_CHROMEDRIVER"
ENV_CHROMIUM = "TOECAN_CHROMIUM"
ENV_NO_INSTALL = "TOECAN_NO_INSTALL"

_lock = threading.Lock()
_found: Chromium | None = None
_driver: str | None = None


class BrowserUnavailable(ToecanError, RuntimeError):
    """No headless Chromium could be found or installed; the message lists what was tried."""


def _stderr_log(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _find() -> str | None:
    given = os.environ.get(ENV_CHROMIUM)
    if given:
        return given if os.access(given, os.X_OK) else None
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


def _run(argv: Sequence[str], timeout_s: float) -> tuple[int, str]:
    try:
        proc = subprocess.run(list(argv), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True, timeout=timeout_s,
                              env={**os.environ, "DEBIAN_FRONTEND": "noninteractive", "LC_ALL": "C"})
    except FileNotFoundError as exc:
        return 127, str(exc)
    except subprocess.TimeoutExpired:
        return 124, f"timed out after {timeout_s:.0f} s"
    return proc.returncode, proc.stdout


def _tail(text: str, n: int = 15) -> str:
    return "\n".join(text.rstrip().splitlines()[-n:])


def _apt_install(package: str, what: str, purpose: str, tried: list[str], log: Callable[[str], None],
                 allow_install: bool, *, update_first: bool) -> bool:
    """Install Debian's ``package`` with apt-get where allowed and possible; False where it was not tried.

    Each attempt and each reason not to try goes into ``tried`` (the error the caller raises says them).
    ``update_first``: refresh the package lists before installing (the browser's first install); else only
    when the install fails (the lists may be missing or old).
    """
    if not allow_install or os.environ.get(ENV_NO_INSTALL) == "1":
        tried.append(f"installing: disabled ({ENV_NO_INSTALL}=1)")
        return False
    if hasattr(os, "geteuid") and os.geteuid() != 0:
        tried.append(f"installing {package} with apt-get: needs root, and this is not root")
        return False
    if not shutil.which("apt-get"):
        tried.append("installing: apt-get not found (not a Debian/Ubuntu system)")
        return False
    log(f"toecan: no {what} on PATH; installing the Debian package {package} with apt-get for {purpose}")
    lock = ["-o", "DPkg::Lock::Timeout=300"]
    install = ["apt-get", *lock, "install", "-y", "--no-install-recommends", package]

    def update() -> int:
        rc, out = _run(["apt-get", *lock, "update"], 600)
        tried.append(f"apt-get update: exit {rc}" + (f"\n{_tail(out)}" if rc else ""))
        return rc

    if update_first:
        if update() != 0:
            return True
        rc, out = _run(install, 1200)
    else:
        rc, out = _run(install, 1200)
        if rc != 0:
            update()
            rc, out = _run(install, 1200)
    tried.append(f"apt-get install -y {package}: exit {rc}" + (f"\n{_tail(out)}" if rc else ""))
    if rc == 0:
        log(f"toecan: installed {package}")
    return True


def chromium(log: Callable[[str], None] = _stderr_log, allow_install: bool = True) -> Chromium:
    """The headless Chromium to use, installed with apt-get first if missing and allowed (once per process)."""
    global _found
    with _lock:
        if _found is not None:
            return _found
        tried: list[str] = []
        path = _find()
        if path is None:
            if os.environ.get(ENV_CHROMIUM):
                tried.append(f"{ENV_CHROMIUM}={os.environ[ENV_CHROMIUM]}: not an executable file")
            else:
                tried.append(f"none of {', '.join(CHROMIUM_NAMES)} on PATH")
            if _apt_install(CHROMIUM_PACKAGE, "Chromium", "the HTML report's browser test", tried, log,
                            allow_install, update_first=True):
                path = _find()
        if path is None:
            raise BrowserUnavailable("no headless Chromium for the HTML report test:\n  " + "\n  ".join(tried)
                                     + f"\nfix: as root, apt-get install -y {CHROMIUM_PACKAGE} "
                                       f"(or set {ENV_CHROMIUM}=/path/to/chromium)")
        _found = Chromium(path)
        return _found


@dataclass(frozen=True)
class Chromium:
    """One Chromium binary, run headless once per call with a fresh profile."""

    path: str

    def _argv(self, profile: str, width: int, height: int) -> list[str]:
        return [self.path, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--hide-scrollbars", "--no-first-run", "--no-default-browser-check", "--disable-extensions",
                "--disable-background-networking", "--mute-audio", f"--user-data-dir={profile}",
                f"--window-size={width},{height}", "--force-device-scale-factor=1"]

    def _call(self, extra: list[str], page: Path, width: int, height: int, timeout_s: float) -> str:
        with tempfile.TemporaryDirectory(prefix="toecan-chromium-") as profile:
            argv = self._argv(profile, width, height) + extra + [Path(page).resolve().as_uri()]
            try:
                proc = subprocess.run(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True, timeout=timeout_s)
            except subprocess.TimeoutExpired:
                raise BrowserUnavailable(f"{self.path} did not finish within {timeout_s:g} s: {' '.join(argv)}") from None
            if proc.returncode != 0:
                raise BrowserUnavailable(f"{' '.join(argv)}: exit {proc.returncode}\n{_tail(proc.stderr)}")
            return proc.stdout

    def screenshot(self, page: Path, png: Path, width: int, height: int, timeout_s: float = 120.0) -> Path:
        """A PNG of the page in a ``width`` × ``height`` window."""
        png = Path(png).resolve()
        self._call([f"--screenshot={png}"], page, width, height, timeout_s)
        if not png.is_file() or png.stat().st_size == 0:
            raise BrowserUnavailable(f"{self.path} wrote no screenshot to {png}")
        return png

    def dump_dom(self, page: Path, width: int, height: int, timeout_s: float = 120.0) -> str:
        """The serialised DOM after the page loaded and its scripts ran, laid out at ``width`` × ``height``."""
        return self._call(["--dump-dom", "--virtual-time-budget=5000"], page, width, height, timeout_s)


def _find_driver() -> str | None:
    given = os.environ.get(ENV_DRIVER)
    if given:
        return given if os.access(given, os.X_OK) else None
    for name in DRIVER_NAMES:
        path = shutil.which(name)
        if path:
            return path
    for path in ("/usr/bin/chromedriver", "/usr/lib/chromium/chromedriver"):
        if os.access(path, os.X_OK):
            return path
    return None


def chromedriver(log: Callable[[str], None] = _stderr_log, allow_install: bool = True) -> str:
    """Debian's chromedriver (package ``chromium-driver``), installed with apt-get first if missing and allowed."""
    global _driver
    chromium(log, allow_install)  # the browser first: the driver drives that one
    with _lock:
        if _driver is not None:
            return _driver
        tried: list[str] = []
        path = _find_driver()
        if path is None:
            tried.append(f"none of {', '.join(DRIVER_NAMES)} on PATH" if not os.environ.get(ENV_DRIVER)
                         else f"{ENV_DRIVER}={os.environ[ENV_DRIVER]}: not an executable file")
            if _apt_install(DRIVER_PACKAGE, "chromedriver", "the live page's browser tests", tried, log,
                            allow_install, update_first=False):
                path = _find_driver()
        if path is None:
            raise BrowserUnavailable("no chromedriver for the live page's browser tests:\n  " + "\n  ".join(tried)
                                     + f"\nfix: as root, apt-get install -y {DRIVER_PACKAGE} "
                                       f"(or set {ENV_DRIVER}=/path/to/chromedriver)")
        _driver = path
        return path


def webdriver(width: int = 1280, height: int = 900, log: Callable[[str], None] = _stderr_log,
              nice: int | None = None) -> object:
    """A Selenium ``webdriver.Chrome`` on Debian's headless chromium and chromedriver (``quit()`` it after use).

    The window is ``width`` × ``height`` CSS pixels at scale 1; timers of a page in the background are not
    throttled (several pages at once, each measured). ``nice``: the driver and its browser run at that
    niceness, and never above it (a benchmark's pages stand in for tablets: their rendering should not
    take the master's CPU; as root they run as ``nobody`` then, see ``_lower_priority``).
    """
    from selenium import webdriver as sw
    from selenium.webdriver.chrome.service import Service

    browser = chromium(log)
    driver = chromedriver(log)
    opts = sw.ChromeOptions()
    opts.binary_location = browser.path
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--hide-scrollbars",
                "--no-first-run", "--no-default-browser-check", "--disable-extensions",
                "--disable-background-networking", "--mute-audio", "--force-device-scale-factor=1",
                "--disable-background-timer-throttling", "--disable-renderer-backgrounding",
                "--disable-backgrounding-occluded-windows", f"--window-size={width},{height}"):
        opts.add_argument(arg)
    try:
        popen: dict[str, object] = {}
        env = None
        if nice is not None:
            niceness = nice
            popen["preexec_fn"] = lambda: _lower_priority(niceness)
            env = {**os.environ, "HOME": tempfile.gettempdir()}  # nobody's own home is not writable
        d = sw.Chrome(options=opts, service=Service(executable_path=driver, popen_kw=popen, env=env))
    except Exception as exc:  # selenium's WebDriverException and OS errors alike: say what was run
        raise BrowserUnavailable(f"cannot start {driver} with {browser.path}: {exc}") from exc
    set_viewport(d, width, height)
    return d


def _lower_priority(nice: int) -> None:
    """In the driver's child before exec: niceness ``nice``, and as root also drop to ``nobody`` (Chromium raises
    its compositor threads' priority, to nice -8, when it may: as root it may; as nobody it cannot)."""
    if nice:
        os.nice(nice)
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        os.setgroups([])
        os.setgid(65534)
        os.setuid(65534)


def set_viewport(driver: object, width: int, height: int) -> None:
    """Lay the page out ``width`` × ``height`` CSS px (a headless window is at least 500 px wide: a phone's
    390 px needs the DevTools protocol's device metrics; screenshots then have that size too)."""
    driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",  # type: ignore[attr-defined]
                           {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": width < 700})
