"""How fast ``toecan dump`` reads a candump -L log, side by side with ``cantools decode``.

Generates a realistic log of a toecan bus (``toecan.dump.buslog``: four sensors'
TPDO1/TPDO2 at 100 Hz, master results, SYNC, heartbeats, SDO, EMCY) in a
temporary directory, then runs each contender as a subprocess on the same file
with its output to /dev/null, one after the other, and prints lines per second
(wall time, process start included) and the ratio of the full decode to cantools.
It prints the CPU seconds of each run too (user + system of the child): on a
loaded machine wall time measures the others' load, CPU time much less so.

    .venv/bin/python benchmarks/dump_speed.py [--frames 1000000] [--repeat 1]

Figures, not a test: nothing here passes or fails.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from toecan.dump import buslog  # noqa: E402


def _bin(name: str) -> str:
    """A console script of the running interpreter's environment (the venv), else on PATH."""
    candidate = Path(sys.executable).parent / name
    if candidate.exists():
        return str(candidate)
    found = shutil.which(name)
    if found is None:
        raise SystemExit(f"{name} not found (install the project into this environment)")
    return found


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _run(argv: list[str], stdin_path: Path | None, repeat: int) -> tuple[float, float]:
    """Best wall time and best CPU time (user + system) of ``repeat`` runs, output to /dev/null."""
    best = best_cpu = float("inf")
    for _ in range(repeat):
        with open(os.devnull, "wb") as devnull:
            stdin = open(stdin_path, "rb") if stdin_path is not None else subprocess.DEVNULL
            try:
                cpu = _children_cpu()
                start = time.perf_counter()
                proc = subprocess.run(argv, stdin=stdin, stdout=devnull, stderr=subprocess.PIPE, check=False)
                elapsed = time.perf_counter() - start
                cpu = _children_cpu() - cpu
            finally:
                if stdin_path is not None:
                    stdin.close()  # type: ignore[union-attr]
        if proc.returncode != 0:
            raise SystemExit(f"{' '.join(argv)} failed ({proc.returncode}): {proc.stderr.decode()[-500:]}")
        best = min(best, elapsed)
        best_cpu = min(best_cpu, cpu)
    return best, best_cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1_000_000, help="frames in the generated log")
    parser.add_argument("--repeat", type=int, default=1, help="runs per contender (the best counts)")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()

    toecan = [_bin("toecan"), "dump"]
    cantools = _bin("cantools")
    dbc = ROOT / "dbc" / "toecan.dbc"
    with tempfile.TemporaryDirectory(prefix="toecan-dump-bench-") as tmp:
        log = Path(tmp) / "bus.log"
        start = time.perf_counter()
        truth = buslog.write_log(log, args.frames, seed=args.seed)
        made = time.perf_counter() - start
        size_mb = log.stat().st_size / 1e6
        print(f"log: {truth.frames:,} frames, {truth.duration_s:,.0f} s of bus time, {size_mb:.1f} MB "
              f"(generated in {made:.1f} s)")
        print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs, load average "
              f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        contenders = [
            ("cat (floor)", ["cat", str(log)], None),
            ("python line iteration (floor)",
             [sys.executable, "-c", f"import sys\nfor line in open({str(log)!r}): pass"], None),
            ("toecan dump -L --no-decode", [*toecan, str(log), "-L", "--no-decode"], None),
            ("toecan dump --no-decode", [*toecan, str(log), "--no-decode"], None),
            ("toecan dump (full decode + summary)", [*toecan, str(log), "--color", "never"], None),
            ("toecan dump --json", [*toecan, str(log), "--json"], None),
            ("cantools decode", [cantools, "decode", str(dbc)], log),
            ("cantools decode --single-line", [cantools, "decode", "--single-line", str(dbc)], log),
        ]
        results: dict[str, float] = {}
        print(f"\n{'contender':<38}{'seconds':>9}{'lines/s':>14}{'CPU s':>9}{'lines/CPU s':>14}")
        for name, argv, stdin in contenders:
            seconds, cpu = _run(argv, stdin, args.repeat)
            results[name] = seconds
            print(f"{name:<38}{seconds:9.2f}{truth.frames / seconds:14,.0f}{cpu:9.2f}"
                  f"{truth.frames / max(cpu, 1e-3):14,.0f}", flush=True)
        full = truth.frames / results["toecan dump (full decode + summary)"]
        ref = truth.frames / results["cantools decode"]
        ref1 = truth.frames / results["cantools decode --single-line"]
        print(f"\nfull decode / cantools decode: {full / ref:.1f}x  (/ cantools --single-line: {full / ref1:.1f}x)")
        nodecode = truth.frames / results["toecan dump --no-decode"]
        floor = truth.frames / results["python line iteration (floor)"]
        print(f"--no-decode / python line iteration: {nodecode / floor:.2f}")


if __name__ == "__main__":
    main()
