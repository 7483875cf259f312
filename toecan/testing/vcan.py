"""Where the vcan tests can run: an existing interface, a native one we create, or User-Mode Linux.

The order goes from cheapest to heaviest (on kernels without CAN only User-Mode
Linux, a Linux kernel run as an ordinary process with its CAN modules, gives
real SocketCAN vcan): an existing vcan interface;
creating one natively (``modprobe vcan``, ``ip link add``, as root); UML
(installed from Debian's packages when missing, as root); and only then a
:class:`VcanUnavailable` whose message lists every attempt and what is missing.
Every observation and action on the machine goes through a :class:`Probe`, so
the decision logic is tested with a fake machine.
"""

from __future__ import annotations

import errno
import glob
import json
import os
import shutil
import socket
import subprocess
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

from toecan.errors import ToecanError
from toecan.testing.uml import CAN_MODULES, DEFAULT_MODULES_ROOT, UmlKernel

Mode = Literal["auto", "native", "uml"]
MODES: tuple[str, ...] = ("auto", "native", "uml")

#: ARPHRD_CAN: the link type of every SocketCAN interface in /sys/class/net/*/type.
ARPHRD_CAN = 280

#: Debian packages the harness installs when UML or can-utils are missing.
UML_PACKAGES: tuple[str, ...] = ("user-mode-linux", "kmod", "can-utils")

#: Environment overrides (documented in the README).
ENV_VCAN = "TOECAN_VCAN"  # use this interface as is (set by the harness inside UML)
ENV_IN_UML = "TOECAN_IN_UML"  # "1" inside the harness's UML
ENV_UML = "TOECAN_UML"  # path of the UML kernel binary instead of linux.uml on PATH
ENV_UML_MODULES = "TOECAN_UML_MODULES"  # root of the UML module tree instead of /usr/lib/uml/modules
ENV_NO_INSTALL = "TOECAN_NO_INSTALL"  # "1": never run apt-get, fail instead


class VcanUnavailable(ToecanError, RuntimeError):
    """No way to run the vcan tests here; the message says what was tried and what is missing."""


@dataclass(frozen=True)
class VcanEnvironment:
    """The decision: run natively on ``channel``, or inside UML (where ``channel`` is created)."""

    mode: Literal["native", "uml"]
    channel: str
    kernel: UmlKernel | None = None
    created: bool = False
    """True when the harness created the native interface itself."""
    notes: tuple[str, ...] = ()

    def describe(self) -> str:
        if self.mode == "native":
            how = "created by the harness" if self.created else "existing"
            return f"native SocketCAN on {self.channel} ({how})"
        assert self.kernel is not None
        return f"User-Mode Linux {self.kernel.version} ({self.kernel.binary}), {self.channel} inside"


class Probe:
    """The real machine. Each method is one observation or one action."""

    @property
    def environ(self) -> Mapping[str, str]:
        return os.environ

    def is_root(self) -> bool:
        return os.geteuid() == 0

    def af_can_error(self) -> str | None:
        """``None`` when raw and BCM CAN sockets can be opened, else why not."""
        family = getattr(socket, "AF_CAN", None)
        if family is None:
            return "this Python has no socket.AF_CAN"
        for kind, proto, label in (
            (socket.SOCK_RAW, socket.CAN_RAW, "CAN_RAW"),
            (socket.SOCK_DGRAM, socket.CAN_BCM, "CAN_BCM"),
        ):
            try:
                socket.socket(family, kind, proto).close()
            except OSError as exc:
                name = errno.errorcode.get(exc.errno or 0, str(exc.errno))
                return f"socket(AF_CAN, {label}) failed: [{name}] {exc.strerror}"
        return None

    def can_interfaces(self) -> dict[str, tuple[str, bool]]:
        """SocketCAN interfaces: name -> (kind, is up); kind is 'vcan' or 'other'."""
        found: dict[str, bool] = {}
        for path in sorted(glob.glob("/sys/class/net/*/type")):
            name = path.split("/")[-2]
            try:
                with open(path) as f:
                    if int(f.read().strip()) != ARPHRD_CAN:
                        continue
                with open(f"/sys/class/net/{name}/flags") as f:
                    found[name] = bool(int(f.read().strip(), 16) & 0x1)  # IFF_UP
            except (OSError, ValueError):
                continue
        vcans = self._vcan_names(found)
        return {name: ("vcan" if name in vcans else "other", up) for name, up in found.items()}

    def _vcan_names(self, names: Mapping[str, bool]) -> set[str]:
        if not names:
            return set()
        if shutil.which("ip"):
            rc, out = self.run(["ip", "-j", "link", "show", "type", "vcan"])
            if rc == 0:
                try:
                    return {link.get("ifname") for link in json.loads(out or "[]")}
                except ValueError:
                    pass
        # Without iproute2: a device-less interface called vcan* is taken for vcan.
        return {n for n in names if n.startswith("vcan") and not os.path.exists(f"/sys/class/net/{n}/device")}

    def which(self, name: str) -> str | None:
        return shutil.which(name)

    def is_executable(self, path: str) -> bool:
        return os.path.isfile(path) and os.access(path, os.X_OK)

    def exists(self, path: str) -> bool:
        return os.path.exists(path)

    def run(self, argv: Sequence[str], timeout_s: float = 60.0) -> tuple[int, str]:
        """Run a command, return (exit status, stdout+stderr); a missing program is status 127."""
        try:
            proc = subprocess.run(
                list(argv),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                timeout=timeout_s,
                env={**os.environ, "DEBIAN_FRONTEND": "noninteractive", "LC_ALL": "C"},
            )
        except FileNotFoundError as exc:
            return 127, str(exc)
        except subprocess.TimeoutExpired:
            return 124, f"timed out after {timeout_s:.0f} s"
        return proc.returncode, proc.stdout


def _stderr_log(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _tail(text: str, lines: int = 15) -> str:
    return "\n".join("      " + line for line in text.strip().splitlines()[-lines:])


class _Detector:
    """One detection run: the attempts made so far become the failure message."""

    def __init__(self, probe: Probe, log: Callable[[str], None], channel: str) -> None:
        self.probe = probe
        self.log = log
        self.channel = channel
        self.tried: list[str] = []

    def note(self, line: str) -> None:
        self.tried.append(line)

    def unavailable(self, headline: str, missing: Sequence[str], fixes: Sequence[str] = ()) -> VcanUnavailable:
        parts = [headline, "tried:"]
        parts += [f"  - {t}" for t in self.tried] or ["  - nothing"]
        if missing:
            parts.append("missing:")
            parts += [f"  - {m}" for m in missing]
        if fixes:
            parts.append("to fix:")
            parts += [f"  - {f}" for f in fixes]
        return VcanUnavailable("\n".join(parts))

    # -- TOECAN_VCAN ------------------------------------------------------
    def named(self, name: str) -> VcanEnvironment:
        error = self.probe.af_can_error()
        interfaces = self.probe.can_interfaces()
        where = "inside the harness's User-Mode Linux" if self.probe.environ.get(ENV_IN_UML) == "1" else "here"
        if error is None and name in interfaces and interfaces[name][1]:
            return VcanEnvironment("native", name)
        self.note(f"{ENV_VCAN}={name} names the interface to use ({where})")
        missing = []
        if error is not None:
            missing.append(f"kernel CAN sockets: {error}")
        if name not in interfaces:
            missing.append(f"a SocketCAN interface called {name} (have: {', '.join(interfaces) or 'none'})")
        elif not interfaces[name][1]:
            missing.append(f"{name} is down (ip link set up {name})")
        raise self.unavailable(f"{ENV_VCAN}={name} cannot be used for the vcan tests.", missing)

    # -- native -----------------------------------------------------------
    def native(self) -> VcanEnvironment | None:
        probe = self.probe
        error = probe.af_can_error()
        if error is None:
            interfaces = probe.can_interfaces()
            vcans = [n for n, (kind, _) in interfaces.items() if kind == "vcan"]
            for name in vcans:
                if interfaces[name][1]:
                    self.note(f"existing vcan interface {name}: up")
                    return VcanEnvironment("native", name, notes=tuple(self.tried))
            if vcans:
                name = vcans[0]
                if probe.is_root():
                    rc, out = probe.run(["ip", "link", "set", "up", name])
                    self.note(f"ip link set up {name}: exit {rc}" + (f"\n{_tail(out)}" if rc else ""))
                    if rc == 0:
                        return VcanEnvironment("native", name, notes=tuple(self.tried))
                else:
                    self.note(f"vcan interface {name} exists but is down, and not root to bring it up")
            else:
                self.note("kernel CAN sockets work, but no vcan interface exists")
        else:
            self.note(f"kernel CAN sockets: {error}")
        if not probe.is_root():
            self.note("creating a vcan interface natively needs root (modprobe, ip link add): not root")
            return None
        if probe.which("modprobe"):
            rc, out = probe.run(["modprobe", "-a", "can", "can_raw", "can_bcm", "vcan"])
            self.note(f"modprobe -a can can_raw can_bcm vcan: exit {rc}" + (f"\n{_tail(out)}" if rc else ""))
        else:
            self.note("modprobe: not installed")
        error = probe.af_can_error()
        if error is not None:
            self.note(f"kernel CAN sockets after modprobe: {error}")
            return None
        if not probe.which("ip"):
            self.note("ip (iproute2): not installed")
            return None
        name = self._free_name(probe.can_interfaces())
        rc, out = probe.run(["ip", "link", "add", "dev", name, "type", "vcan"])
        self.note(f"ip link add dev {name} type vcan: exit {rc}" + (f"\n{_tail(out)}" if rc else ""))
        if rc != 0:
            return None
        rc, out = probe.run(["ip", "link", "set", "up", name])
        self.note(f"ip link set up {name}: exit {rc}" + (f"\n{_tail(out)}" if rc else ""))
        if rc != 0:
            return None
        return VcanEnvironment("native", name, created=True, notes=tuple(self.tried))

    @staticmethod
    def _free_name(interfaces: Mapping[str, object]) -> str:
        n = 0
        while f"vcan{n}" in interfaces:
            n += 1
        return f"vcan{n}"

    # -- User-Mode Linux --------------------------------------------------
    def uml(self, *, allow_install: bool) -> VcanEnvironment:
        probe = self.probe
        override = probe.environ.get(ENV_UML)
        if override:
            if not probe.is_executable(override):
                self.note(f"{ENV_UML}={override}: not an executable file")
                raise self.unavailable(
                    "No vcan for the tests marked vcan: the kernel has no usable CAN, and the "
                    f"User-Mode Linux kernel named by {ENV_UML} does not exist.",
                    [f"the UML kernel {override} ({ENV_UML})"],
                    [f"point {ENV_UML} at a User-Mode Linux kernel, or unset it to use linux.uml"],
                )
        missing, kernel = self._uml_missing(override)
        if missing and allow_install:
            missing, kernel = self._install(missing, kernel, override)
        if missing:
            fixes = [f"as root: apt-get update && apt-get install -y {' '.join(UML_PACKAGES)}"]
            if not probe.is_root():
                fixes.append("(the harness installs them itself when pytest runs as root)")
            raise self.unavailable(
                "No vcan for the tests marked vcan: the kernel has no usable CAN and User-Mode Linux is not ready.",
                missing,
                fixes,
            )
        assert kernel is not None
        self.note(f"User-Mode Linux {kernel.version}: {kernel.binary}, CAN modules in {kernel.modules_dir}")
        return VcanEnvironment("uml", self.channel, kernel=kernel, notes=tuple(self.tried))

    def _kernel(self, override: str | None) -> tuple[str | None, str | None, str]:
        probe = self.probe
        binary = (
            override
            or probe.which("linux.uml")
            or ("/usr/bin/linux.uml" if probe.is_executable("/usr/bin/linux.uml") else None)
        )
        root = probe.environ.get(ENV_UML_MODULES) or DEFAULT_MODULES_ROOT
        if not binary:
            return None, None, root
        rc, out = probe.run([binary, "--version"], timeout_s=30)
        version = out.strip().splitlines()[-1].strip() if rc == 0 and out.strip() else None
        if version is None:
            self.note(f"{binary} --version: exit {rc}\n{_tail(out)}")
        return binary, version, root

    def _uml_missing(self, override: str | None) -> tuple[list[str], UmlKernel | None]:
        """What UML mode still lacks, and the kernel when it is complete."""
        probe = self.probe
        missing: list[str] = []
        binary, version, root = self._kernel(override)
        if binary is None:
            self.note("linux.uml (User-Mode Linux kernel): not found on PATH nor at /usr/bin/linux.uml")
            missing.append("linux.uml, the User-Mode Linux kernel (Debian package user-mode-linux)")
        elif version is None:
            missing.append(f"a working UML kernel: {binary} --version failed")
        else:
            absent = [m for m in CAN_MODULES if not probe.exists(f"{root}/{version}/kernel/{m}")]
            if absent:
                self.note(f"UML CAN modules in {root}/{version}/kernel: missing {', '.join(absent)}")
                missing.append(
                    f"the UML CAN modules {', '.join(absent)} under {root}/{version}/kernel (user-mode-linux)"
                )
        for tool, package in (
            ("insmod", "kmod"),
            ("ip", "iproute2"),
            ("candump", "can-utils"),
            ("cansend", "can-utils"),
        ):
            if not probe.which(tool):
                self.note(f"{tool}: not installed")
                missing.append(f"{tool} (Debian package {package})")
        if missing or binary is None or version is None:
            return missing, None
        return missing, UmlKernel(binary, version, root)

    def _install(
        self, missing: list[str], kernel: UmlKernel | None, override: str | None
    ) -> tuple[list[str], UmlKernel | None]:
        probe = self.probe
        if probe.environ.get(ENV_NO_INSTALL) == "1":
            self.note(f"installing packages: disabled by {ENV_NO_INSTALL}=1")
            return missing, kernel
        if not probe.is_root():
            self.note(f"installing {' '.join(UML_PACKAGES)} with apt-get: needs root, and this is not root")
            return missing, kernel
        if not probe.which("apt-get"):
            self.note("installing packages: apt-get not found (not a Debian/Ubuntu system)")
            return missing, kernel
        packages = list(UML_PACKAGES)
        if not probe.which("ip"):
            packages.append("iproute2")
        self.log(
            "toecan: the kernel has no usable CAN; installing "
            f"{' '.join(packages)} with apt-get to run the vcan tests in User-Mode Linux"
        )
        rc, out = probe.run(["apt-get", "-o", "DPkg::Lock::Timeout=300", "update"], timeout_s=600)
        self.note(f"apt-get update: exit {rc}" + (f"\n{_tail(out)}" if rc else ""))
        if rc != 0:
            return missing, kernel
        rc, out = probe.run(
            ["apt-get", "-o", "DPkg::Lock::Timeout=300", "install", "-y", "--no-install-recommends", *packages],
            timeout_s=900,
        )
        self.note(f"apt-get install -y {' '.join(packages)}: exit {rc}" + (f"\n{_tail(out)}" if rc else ""))
        if rc != 0:
            return missing, kernel
        self.log(f"toecan: installed {' '.join(packages)}")
        return self._uml_missing(override)


def detect(
    mode: str = "auto",
    *,
    probe: Probe | None = None,
    log: Callable[[str], None] = _stderr_log,
    allow_install: bool = True,
    channel: str = "vcan0",
) -> VcanEnvironment:
    """Decide where the vcan tests run, creating or installing what is needed.

    ``mode``: ``auto`` (native if possible, else UML), ``native`` (never UML),
    ``uml`` (always UML, even where native works). ``channel`` is the interface
    name created inside UML. Raises :class:`VcanUnavailable` with the full story.
    """
    if mode not in MODES:
        raise ValueError(f"vcan mode must be one of {', '.join(MODES)}, not {mode!r}")
    detector = _Detector(probe or Probe(), log, channel)
    named = detector.probe.environ.get(ENV_VCAN)
    if named:
        return detector.named(named)
    if mode in ("auto", "native"):
        env = detector.native()
        if env is not None:
            return env
        if mode == "native":
            raise detector.unavailable(
                "No native vcan for the tests marked vcan (--vcan-mode=native forbids User-Mode Linux).",
                ["a kernel with SocketCAN and a vcan interface (or root to create one)"],
                ["sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0"],
            )
    else:
        detector.note("native vcan: not tried (--vcan-mode=uml)")
    return detector.uml(allow_install=allow_install)
