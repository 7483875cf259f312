"""Processes on the bus for tests: start, wait until ready, stop, and keep their output.

A simulated wheel sensor, the master, candump: each is a :class:`CanProcess`.
It runs in its own process group (so its children go with it), its stdout and
stderr are collected line by line for failure messages, readiness is a line
pattern on its output or any predicate (a boot-up frame seen on the bus, see
:class:`toecan.testing.bus.FrameWatcher`), and stopping is SIGTERM, then
SIGKILL after a grace period. A :class:`ProcessGroup` owns several and stops
them all, last started first.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence

from toecan.errors import ToecanError


class CanProcessError(ToecanError, RuntimeError):
    """A process died, was not ready in time, or never printed an expected line; carries its output."""


class CanProcess:
    """One command under test control; use :meth:`start` or a ``with`` block.

    ``ready``: a regular expression (str or compiled) one output line must
    match, or a callable polled until it returns True, or ``None`` (ready as
    soon as started). ``env`` is added to the current environment;
    ``PYTHONUNBUFFERED=1`` is set so Python children print without delay.
    """

    def __init__(
        self,
        argv: Sequence[str],
        *,
        name: str | None = None,
        env: Mapping[str, str] | None = None,
        cwd: str | os.PathLike[str] | None = None,
        ready: str | re.Pattern[str] | Callable[[], bool] | None = None,
        ready_timeout_s: float = 30.0,
        stop_timeout_s: float = 5.0,
        max_lines: int = 10_000,
    ) -> None:
        if not argv:
            raise ValueError("CanProcess needs a command (argv is empty)")
        self.argv = [os.fspath(a) for a in argv]
        self.name = name or os.path.basename(self.argv[0])
        self.env = dict(env or {})
        self.cwd = cwd
        self.ready = re.compile(ready) if isinstance(ready, str) else ready
        self.ready_timeout_s = ready_timeout_s
        self.stop_timeout_s = stop_timeout_s
        self._max_lines = max_lines
        self._lines: list[str] = []
        self._dropped = 0  # lines discarded from the front once max_lines is exceeded
        self._cond = threading.Condition()
        self._eof = False
        self._proc: subprocess.Popen[str] | None = None
        self._reader: threading.Thread | None = None
        self._is_ready = False
        self.killed = False
        """True when :meth:`stop` had to use SIGKILL."""

    # -- lifecycle --------------------------------------------------------
    def spawn(self) -> CanProcess:
        """Start the process without waiting for readiness."""
        if self._proc is not None:
            raise CanProcessError(f"{self.name} was already started")
        try:
            self._proc = subprocess.Popen(
                self.argv,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                errors="replace",
                bufsize=1,
                cwd=self.cwd,
                env={**os.environ, "PYTHONUNBUFFERED": "1", **self.env},
                start_new_session=True,
            )
        except OSError as exc:
            raise CanProcessError(f"{self.name}: cannot start {self.argv!r}: {exc}") from exc
        self._reader = threading.Thread(target=self._read, name=f"CanProcess-{self.name}", daemon=True)
        self._reader.start()
        return self

    def start(self) -> CanProcess:
        """Start the process and wait until it is ready (see ``ready``)."""
        self.spawn()
        self.wait_ready()
        return self

    def wait_ready(self, timeout_s: float | None = None) -> None:
        """Block until ready; on death or timeout stop the process and raise :class:`CanProcessError`."""
        if self._is_ready:
            return
        proc = self._require_started()
        timeout = self.ready_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout
        ready = self.ready
        try:
            if ready is None:
                pass
            elif isinstance(ready, re.Pattern):
                if self._wait_line(ready, 0, deadline) is None:
                    raise self._not_ready(f"a line matching {ready.pattern!r}", timeout)
            else:
                while not ready():
                    if proc.poll() is not None:
                        raise self._not_ready("its readiness check", timeout)
                    if time.monotonic() > deadline:
                        raise self._not_ready("its readiness check", timeout)
                    time.sleep(0.05)
        except BaseException:
            self.stop()
            raise
        self._is_ready = True

    def stop(self) -> int | None:
        """SIGTERM the process group, SIGKILL after ``stop_timeout_s``; return the exit status."""
        proc = self._proc
        if proc is None:
            return None
        if proc.poll() is None:
            self._signal(signal.SIGTERM)
            try:
                proc.wait(timeout=self.stop_timeout_s)
            except subprocess.TimeoutExpired:
                self.killed = True
                self._signal(signal.SIGKILL)
                proc.wait()
        # Children of the process may still hold the group; they go too.
        self._signal(signal.SIGKILL)
        if self._reader is not None:
            self._reader.join(timeout=5)
        return proc.returncode

    def wait(self, timeout_s: float = 30.0) -> int:
        """Wait for the process to end by itself; its exit status, or :class:`CanProcessError` on timeout."""
        proc = self._require_started()
        try:
            rc = proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise CanProcessError(f"{self.name} still running after {timeout_s:g} s\n{self.describe()}") from None
        if self._reader is not None:
            self._reader.join(timeout=5)
        return rc

    def __enter__(self) -> CanProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- observation ------------------------------------------------------
    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc else None

    @property
    def returncode(self) -> int | None:
        return self._proc.poll() if self._proc else None

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    @property
    def lines(self) -> list[str]:
        """Output lines so far (stdout and stderr interleaved, newline stripped)."""
        with self._cond:
            return list(self._lines)

    @property
    def output(self) -> str:
        return "".join(line + "\n" for line in self.lines)

    def wait_for_line(
        self, pattern: str | re.Pattern[str], timeout_s: float = 10.0, *, after: int = 0
    ) -> re.Match[str]:
        """The first output line (number ``after`` or later, counting from 0) matching ``pattern``."""
        self._require_started()
        regex = re.compile(pattern) if isinstance(pattern, str) else pattern
        match = self._wait_line(regex, after, time.monotonic() + timeout_s)
        if match is None:
            state = "exited" if self.returncode is not None else "still running"
            raise CanProcessError(
                f"{self.name} ({state}) printed no line matching {regex.pattern!r} within {timeout_s:g} s\n"
                + self.describe()
            )
        return match

    def line_count(self) -> int:
        """Number of lines printed so far (including any dropped from memory)."""
        with self._cond:
            return self._dropped + len(self._lines)

    def describe(self, tail_lines: int = 60) -> str:
        """Name, command, state and the last output lines: the text for a failure message."""
        if self._proc is None:
            state = "not started"
        elif self._proc.poll() is None:
            state = f"running, pid {self._proc.pid}"
        else:
            state = f"exit status {self._proc.returncode}" + (" (killed)" if self.killed else "")
        lines = self.lines
        shown = lines[-tail_lines:]
        head = f"--- {self.name}: {' '.join(self.argv)} [{state}] ---"
        skipped = self._dropped + len(lines) - len(shown)
        body = ([f"... {skipped} earlier lines ..."] if skipped else []) + (shown or ["(no output)"])
        return "\n".join([head, *body])

    # -- internals --------------------------------------------------------
    def _require_started(self) -> subprocess.Popen[str]:
        if self._proc is None:
            raise CanProcessError(f"{self.name} has not been started")
        return self._proc

    def _read(self) -> None:
        assert self._proc is not None and self._proc.stdout is not None
        for raw in self._proc.stdout:
            with self._cond:
                self._lines.append(raw.rstrip("\n"))
                if len(self._lines) > self._max_lines:
                    del self._lines[0]
                    self._dropped += 1
                self._cond.notify_all()
        with self._cond:
            self._eof = True
            self._cond.notify_all()

    def _wait_line(self, regex: re.Pattern[str], after: int, deadline: float) -> re.Match[str] | None:
        index = after
        with self._cond:
            while True:
                start = max(index - self._dropped, 0)
                for line in self._lines[start:]:
                    match = regex.search(line)
                    if match:
                        return match
                index = self._dropped + len(self._lines)
                remaining = deadline - time.monotonic()
                if self._eof or remaining <= 0:
                    return None
                self._cond.wait(remaining)

    def _not_ready(self, what: str, timeout_s: float) -> CanProcessError:
        if self._eof and self._proc is not None:
            try:  # output ended: the exit status follows within moments
                self._proc.wait(timeout=2)
            except subprocess.TimeoutExpired:
                pass
        rc = self.returncode
        if rc is not None:
            why = f"exited with status {rc} before it was ready (waiting for {what})"
        else:
            why = f"was not ready within {timeout_s:g} s (waiting for {what})"
        return CanProcessError(f"{self.name} {why}\n{self.describe()}")

    def _signal(self, sig: signal.Signals) -> None:
        if self._proc is None:
            return
        try:
            os.killpg(self._proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass


class ProcessGroup:
    """Several :class:`CanProcess` started for one test; :meth:`stop_all` ends them, newest first."""

    def __init__(self) -> None:
        self.processes: list[CanProcess] = []

    def spawn(self, argv: Sequence[str], **options: object) -> CanProcess:
        """Start a process without waiting (then :meth:`wait_ready` waits for all at once)."""
        process = CanProcess(argv, **options)  # type: ignore[arg-type]
        self.processes.append(process)
        return process.spawn()

    def start(self, argv: Sequence[str], **options: object) -> CanProcess:
        """Start a process and wait until it is ready; same options as :class:`CanProcess`."""
        process = self.spawn(argv, **options)
        process.wait_ready()
        return process

    def wait_ready(self, timeout_s: float | None = None) -> None:
        """Wait until every process is ready; the first failure stops them all and raises."""
        try:
            for process in self.processes:
                process.wait_ready(timeout_s)
        except BaseException:
            self.stop_all()
            raise

    def stop_all(self) -> None:
        for process in reversed(self.processes):
            process.stop()

    def describe(self) -> str:
        return "\n".join(p.describe() for p in self.processes)

    def __iter__(self) -> Iterator[CanProcess]:
        return iter(self.processes)

    def __len__(self) -> int:
        return len(self.processes)

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()
