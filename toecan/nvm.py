"""Non-volatile memory of a wheel sensor: one state file per node, written atomically.

What 0x1010 "save" stores survives a power cycle: the node keeps it in
``<state-dir>/node-<id>.json``. A write never endangers the stored data:

1. the new generation goes to a temporary file in the same directory, which is
   flushed and fsynced;
2. the current file, if it is valid, is copied the same way to
   ``node-<id>.json.bak`` (the previous good generation);
3. ``os.replace`` puts the new file in place (atomic on POSIX), and the
   directory is fsynced.

At every instant the main file is the old or the new generation, never a
mixture, and the backup is a good older one. A crash or power loss mid-write
leaves a stray temporary file, which loading ignores and the next start
removes (``remove_stale_temporaries``: one process owns a node's files).

Each file carries a SHA-256 of its content. Any content of a file is data:
it is read bounded in size and nesting (``toecan.jsonfile``), and whatever it
holds, it is either a valid generation or reported. On load a main file that is
missing, truncated, corrupt or for another node is reported (``NvmLoad.status``
and ``NvmLoad.problems``) and the backup is used; when nothing readable is
left the defaults apply. A bad main file is never copied over a good backup.

Without a state directory the memory lives in the process only (it survives
NMT resets, not a restart). Parameters are keyed ``(index, subindex)``; values
are ints or floats (REAL32 values round-trip exactly through JSON). What the
values mean and which are valid is the node's business.
"""

from __future__ import annotations

import enum
import hashlib
import json
import logging
import math
import os
import re
import tempfile
import threading
import time
from glob import escape as glob_escape
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from toecan.errors import ToecanError
from toecan.jsonfile import JsonFileError, read_json_file

__all__ = [
    "FORMAT",
    "VERSION",
    "NvmError",
    "NvmStatus",
    "NvmLoad",
    "NodeNvm",
    "atomic_write_text",
    "remove_stale_temporaries",
    "param_key",
    "parse_param_key",
]

log = logging.getLogger("toecan.nvm")

FORMAT = "toecan-nvm"
VERSION = 1

Parameters = dict[tuple[int, int], "int | float"]
_LARGEST = 2**64  # no stored integer is larger (UNSIGNED64 at most); a larger one is not a float either


class NvmError(ToecanError, OSError):
    """The state file could not be written (the previous generation is untouched)."""


class NvmStatus(enum.Enum):
    """What loading found."""

    EMPTY = "empty"  # nothing stored yet: defaults apply, nothing wrong
    OK = "ok"  # the current generation was read
    BACKUP = "backup"  # the current file was unreadable: the previous good generation was used
    LOST = "lost"  # state files exist but none is readable: defaults apply

    @property
    def is_problem(self) -> bool:
        return self in (NvmStatus.BACKUP, NvmStatus.LOST)


@dataclass(frozen=True)
class NvmLoad:
    """Result of :meth:`NodeNvm.load`."""

    parameters: Parameters
    status: NvmStatus
    generation: int = 0
    problems: tuple[str, ...] = field(default_factory=tuple)


def param_key(index: int, subindex: int) -> str:
    """The JSON key of a parameter, EDS style: ``"2200sub8"``."""
    return f"{index:04X}sub{subindex}"


_KEY = re.compile(r"^([0-9A-F]{4})sub([0-9]{1,3})$")


def parse_param_key(key: str) -> tuple[int, int]:
    m = _KEY.match(key)
    if not m or int(m.group(2)) > 255:
        raise ValueError(f"bad parameter key {key!r} (expected e.g. '2200sub8')")
    return int(m.group(1), 16), int(m.group(2))


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return  # not possible on every platform; the rename itself is atomic
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Replace ``path`` by ``text`` atomically: temp file, fsync, ``os.replace``, fsync of the directory."""
    target = Path(path)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    _fsync_dir(target.parent)


def remove_stale_temporaries(path: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporary files ``atomic_write_text`` left for ``path`` when a process died mid-write.

    Call it at start, before anything writes ``path``; returns what was removed (never raises).
    """
    target = Path(path)
    removed: list[Path] = []
    try:
        stale = list(target.parent.glob(f".{glob_escape(target.name)}.{'?' * 8}.tmp"))  # mkstemp's 8 characters
    except OSError:
        return removed
    for tmp in stale:
        try:
            tmp.unlink()
            removed.append(tmp)
        except OSError as exc:
            log.warning("cannot remove the stale temporary file %s: %s", tmp, exc)
    if removed:
        log.warning("removed %d temporary file(s) of %s left by an interrupted write", len(removed), target)
    return removed


def _digest(body: Mapping[str, Any]) -> str:
    canonical = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()


class NodeNvm:
    """The non-volatile memory of node ``node_id``: a state file in ``state_dir``, or memory only (None)."""

    def __init__(self, node_id: int, state_dir: str | os.PathLike[str] | None = None) -> None:
        if isinstance(node_id, bool) or not isinstance(node_id, int) or not 1 <= node_id <= 127:
            raise ValueError(f"node id must be 1..127, got {node_id!r}")
        self.node_id = node_id
        self.state_dir = None if state_dir is None else Path(state_dir)
        self._lock = threading.Lock()
        self._memory: Parameters | None = None
        self._generation = 0
        if self.state_dir is not None:
            try:
                self.state_dir.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise NvmError(f"cannot create the state directory {self.state_dir}: {exc}") from exc
            assert self.path is not None and self.backup_path is not None
            for p in (self.path, self.backup_path):
                remove_stale_temporaries(p)

    @property
    def path(self) -> Path | None:
        """The current generation's file (None when memory only)."""
        return None if self.state_dir is None else self.state_dir / f"node-{self.node_id}.json"

    @property
    def backup_path(self) -> Path | None:
        """The previous good generation's file."""
        return None if self.state_dir is None else self.state_dir / f"node-{self.node_id}.json.bak"

    def __repr__(self) -> str:
        return f"NodeNvm(node {self.node_id}, {self.path or 'memory only'})"

    # ----------------------------------------------------------------- load
    def load(self) -> NvmLoad:
        """What is stored, with a clear report when the current file had to be passed over."""
        with self._lock:
            if self.state_dir is None:
                if self._memory is None:
                    return NvmLoad({}, NvmStatus.EMPTY)
                return NvmLoad(dict(self._memory), NvmStatus.OK, self._generation)
            assert self.path is not None and self.backup_path is not None
            problems: list[str] = []
            main_exists = self.path.exists()
            if main_exists:
                try:
                    params, generation = self._read(self.path)
                    return NvmLoad(params, NvmStatus.OK, generation)
                except ValueError as exc:
                    problems.append(str(exc))
            backup_exists = self.backup_path.exists()
            if backup_exists:
                try:
                    params, generation = self._read(self.backup_path)
                except ValueError as exc:
                    problems.append(str(exc))
                else:
                    if not main_exists:
                        problems.append(f"{self.path} is missing")
                    problems.append(f"using the previous generation {generation} from {self.backup_path}")
                    for p in problems:
                        log.error("node %d: non-volatile memory: %s", self.node_id, p)
                    return NvmLoad(params, NvmStatus.BACKUP, generation, tuple(problems))
            if not main_exists and not backup_exists:
                return NvmLoad({}, NvmStatus.EMPTY)
            problems.append("no readable state file left: the defaults apply")
            for p in problems:
                log.error("node %d: non-volatile memory: %s", self.node_id, p)
            return NvmLoad({}, NvmStatus.LOST, 0, tuple(problems))

    def _read(self, path: Path) -> tuple[Parameters, int]:
        """Parameters and generation of one file; ValueError saying what is wrong with it."""
        try:
            data = read_json_file(path)
        except OSError as exc:
            raise ValueError(f"{path} cannot be read: {exc}") from None
        except JsonFileError as exc:
            raise ValueError(f"{path} is corrupt or half-written ({exc})") from None
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise ValueError(f"{path} is not a toecan state file")
        if data.get("version") != VERSION:
            raise ValueError(f"{path} has unsupported version {data.get('version')!r} (expected {VERSION})")
        checksum = data.pop("sha256", None)
        try:
            ok = checksum == _digest(data)
        except (TypeError, ValueError, RecursionError):
            ok = False
        if not ok:
            raise ValueError(f"{path} is corrupt (checksum mismatch)")
        if data.get("node_id") != self.node_id:
            raise ValueError(f"{path} belongs to node {data.get('node_id')!r}, not node {self.node_id}")
        generation = data.get("generation")
        raw = data.get("parameters")
        if isinstance(generation, bool) or not isinstance(generation, int) or not 0 <= generation < 2**63 \
                or not isinstance(raw, dict):
            raise ValueError(f"{path} lacks its generation or parameters")
        params: Parameters = {}
        for key, value in raw.items():
            try:
                index, sub = parse_param_key(key)
            except ValueError as exc:
                raise ValueError(f"{path}: {exc}") from None
            if isinstance(value, bool) or not isinstance(value, (int, float)) or (
                    abs(value) > _LARGEST if isinstance(value, int) else not math.isfinite(value)):
                raise ValueError(f"{path}: parameter {key} = {value!r:.40} is not a finite number of 64 bits")
            params[(index, sub)] = value
        return params, generation

    # ---------------------------------------------------------------- store
    def store(self, parameters: Mapping[tuple[int, int], int | float]) -> int:
        """Write a new generation with ``parameters``; returns its number. NvmError if it cannot be written."""
        params: Parameters = {}
        for (index, sub), value in parameters.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"parameter {param_key(index, sub)} = {value!r} is not a finite number")
            params[(int(index), int(sub))] = value
        with self._lock:
            if self.state_dir is None:
                self._memory = params
                self._generation += 1
                return self._generation
            assert self.path is not None and self.backup_path is not None
            previous_text: str | None = None
            generation = 0
            try:
                _, generation = self._read(self.path)
                previous_text = self.path.read_text(encoding="utf-8")
            except ValueError:
                if self.backup_path.exists():
                    try:
                        _, generation = self._read(self.backup_path)
                    except ValueError:
                        pass
            generation += 1
            body: dict[str, Any] = {
                "format": FORMAT,
                "version": VERSION,
                "node_id": self.node_id,
                "generation": generation,
                "saved_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "parameters": {param_key(i, s): v for (i, s), v in sorted(params.items())},
            }
            body["sha256"] = _digest(body)
            text = json.dumps(body, indent=1, sort_keys=True) + "\n"
            try:
                if previous_text is not None:  # only a good current file becomes the backup
                    atomic_write_text(self.backup_path, previous_text)
                atomic_write_text(self.path, text)
            except OSError as exc:
                raise NvmError(f"node {self.node_id}: cannot write {self.path}: {exc}") from exc
            log.info("node %d: stored %d parameters (generation %d) in %s", self.node_id, len(params), generation, self.path)
            return generation

    def erase(self) -> int:
        """Store an empty generation (0x1011 "load"): the defaults apply after the next reset."""
        return self.store({})
