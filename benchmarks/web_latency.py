"""Reading → screen latency of the web view with several pages open, and what viewers cost the master.

One run, so the figures compare on the same (shared, noisy) machine:

1. The master's SYNC → reading latency without viewers (as
   ``benchmarks/master_ingest.py`` measures it: from the SYNC frame, the
   epoch's timestamp, to the live reading of that epoch's sample set arriving
   in ``on_reading``, each epoch once), then with the web server and
   ``--pages`` event streams read by plain HTTP clients in another process
   (the server's own cost, no rendering), then with ``--pages`` pages open
   (headless Chromium, Debian's, through Selenium and chromedriver, at
   ``--browser-nice``: on a tablet their rendering is not the master's CPU),
   then without again (the machine's drift shows as the difference between
   the two rows without).
2. While the pages are open: reading → screen per page, from the moment the
   master published the reading (``LiveFeed.on_reading``, ``time.time()``) to
   the page's ``requestAnimationFrame`` after it updated the DOM (the frame
   that paints it; ``Date.now()``, the same clock), and SYNC → screen; the
   readings each page got per second against the master's publishing rate;
   the web thread's cost per reading (JSON once for all pages).

Sensors: ``master_ingest``'s ``EchoSensor``s (canopen LocalNodes answering
each SYNC from the Notifier thread), zeroed, so the full estimator path runs
and every reading is valid.

    .venv/bin/python benchmarks/web_latency.py [--pages 5] [--seconds 10] [--hz 100]

Figures, not a test: nothing here passes or fails (the targets are printed beside them).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import can  # noqa: E402

from master_ingest import MachineNoise, NoTechnician, _channel, _percentile, _sensors, _wait  # noqa: E402
from toecan.master import AlignmentMaster, LiveReading, MasterConfig  # noqa: E402
from toecan.spec import VehicleSpec  # noqa: E402
from toecan.testing.browser import webdriver  # noqa: E402
from toecan.web import LiveFeed, WebServer  # noqa: E402


def _stats(ms: list[float]) -> str:
    if not ms:
        return "no samples"
    return f"p50 {statistics.median(ms):6.1f}  p99 {_percentile(ms, 99):6.1f}  max {max(ms):6.1f} ms  (n={len(ms)})"


class SyncToReading:
    """SYNC → reading of each epoch, at its first reading (``master_ingest.latency``'s rule)."""

    def __init__(self, master: AlignmentMaster) -> None:
        self.ms: list[float] = []
        self._seen: set[int] = set()
        self.readings = 0
        self._on = False
        master.on_reading(self._on_reading)

    def _on_reading(self, r: LiveReading) -> None:
        now = time.time()
        if not self._on:
            return
        self.readings += 1
        if r.t_s and r.epoch not in self._seen:
            self._seen.add(r.epoch)
            self.ms.append(1e3 * (now - r.t_s))

    def measure(self, seconds: float) -> tuple[list[float], float]:
        self.ms, self.readings = [], 0
        self._on = True
        time.sleep(seconds)
        self._on = False
        return self.ms, self.readings / seconds


_SSE_READER = r"""
import json, sys, threading, time, urllib.request
url, n, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
lat = [[] for _ in range(n)]
ready = threading.Barrier(n + 1)
def read(i):
    with urllib.request.urlopen(url, timeout=30) as r:
        ready.wait()
        end = time.time() + seconds
        for line in r:
            if time.time() > end:
                return
            if line.startswith(b"data: {\"type\": \"reading\""):
                m = json.loads(line[6:])
                lat[i].append(time.time() * 1e3 - m["published_ms"])
ts = [threading.Thread(target=read, args=(i,), daemon=True) for i in range(n)]
for t in ts: t.start()
ready.wait()
print("ready", flush=True)
for t in ts: t.join(seconds + 30)
print(json.dumps(lat), flush=True)
"""


def sse_clients(url: str, n: int, seconds: float, probe: SyncToReading) -> tuple[list[float], float, list[float]]:
    """``n`` event streams read by plain HTTP clients in another process (no rendering): the server's own cost."""
    import json
    import subprocess

    proc = subprocess.Popen([sys.executable, "-c", _SSE_READER, url, str(n), str(seconds)], stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "ready"
    viewed, rate = probe.measure(seconds)
    lat = json.loads(proc.stdout.readline())
    proc.wait(30)
    return viewed, rate, [x for one in lat for x in one]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--pages", type=int, default=5, help="pages open at once (default 5)")
    ap.add_argument("--seconds", type=float, default=10.0, help="seconds per row (default 10)")
    ap.add_argument("--hz", type=float, default=100.0, help="SYNC rate (default 100)")
    ap.add_argument("--browser-nice", type=int, default=10,
                    help="niceness of the browsers (default 10: on a tablet the pages' rendering is not the "
                         "master's CPU; 0 = they compete with the master as equals)")
    args = ap.parse_args(argv)

    channel = _channel("web")
    noise = MachineNoise(3 * args.seconds + 60.0)
    with _sensors(channel, "echo", args.hz):
        cfg = MasterConfig.quick(sync_hz=args.hz)
        bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=True)
        with AlignmentMaster(bus, config=cfg, own_bus=True) as master:
            master.operator = NoTechnician()
            _wait(lambda: not master.needs_calibration(), 5.0)
            master.zero()
            probe = SyncToReading(master)
            print(f"master: SYNC {args.hz:g} Hz, a live reading every {cfg.reading_interval_s:g} s; "
                  f"{args.seconds:g} s per row", flush=True)
            alone1, rate1 = probe.measure(args.seconds)

            feed = LiveFeed(VehicleSpec.load("demo"), title="benchmark")
            taken: list[float] = []
            take = feed._take_reading

            def timed_take() -> None:  # diagnosis: the web thread's cost per reading (all pages at once)
                t = time.perf_counter()
                take()
                taken.append(1e3 * (time.perf_counter() - t))

            feed._take_reading = timed_take  # type: ignore[method-assign]
            feed.attach(master)
            drivers: list[Any] = []
            with WebServer(feed, "127.0.0.1:0") as web:
                streamed, rate_sse, received = sse_clients(web.url + "events", args.pages, args.seconds, probe)
                try:
                    for _ in range(args.pages):
                        d = webdriver(1280, 900, nice=args.browser_nice)
                        d.get(web.url + "?bench")
                        drivers.append(d)
                    for d in drivers:
                        _wait(lambda: d.execute_script("return window.toecanBench && window.toecanBench.n > 5"), 30.0)
                        d.execute_script("window.toecanBench.lat = []; window.toecanBench.sync = [];"
                                         "window.toecanBench.pub = []; window.toecanBench.n = 0;")
                    sent0, t0, w0 = feed.readings_sent, time.monotonic(), time.time() * 1e3
                    viewed, rate2 = probe.measure(args.seconds)
                    w1 = time.time() * 1e3
                    time.sleep(2.0)  # the pages finish painting what was published in the window
                    pages = [d.execute_script("return window.toecanBench") for d in drivers]
                    elapsed = time.monotonic() - t0 - 2.0
                    sent = feed.readings_sent - sent0
                    open_pages = feed.pages
                finally:
                    for d in drivers:
                        d.quit()
            feed.detach()
            alone2, rate3 = probe.measure(args.seconds)

    def window(p: dict[str, list[float]], key: str) -> list[float]:  # readings published within the window
        return [x for x, pub in zip(p[key], p["pub"]) if w0 <= pub <= w1 and x is not None]

    screen = [x for p in pages for x in window(p, "lat")]
    sync_screen = [x for p in pages for x in window(p, "sync")]
    per_page = [len(window(p, "lat")) / ((w1 - w0) / 1e3) for p in pages]
    print()
    print("1. the master's SYNC -> reading (target: no worse with viewers)")
    print(f"   no viewers        {_stats(alone1)}   readings {rate1:5.1f}/s")
    print(f"   {args.pages} event streams  {_stats(streamed)}   readings {rate_sse:5.1f}/s  "
          "(plain HTTP readers in another process: the server's own cost)")
    print(f"   {open_pages} pages open      {_stats(viewed)}   readings {rate2:5.1f}/s  "
          f"(headless Chromium on this machine, nice {args.browser_nice})")
    print(f"   no viewers again  {_stats(alone2)}   readings {rate3:5.1f}/s")
    print()
    print(f"2. {len(pages)} pages open at once (target: reading -> screen p99 <= 100 ms, >= 10 readings/s per page)")
    print(f"   reading -> client {_stats(received)}   (the event streams above: delivery without rendering)")
    print(f"   reading -> screen {_stats(screen)}")
    print(f"   SYNC -> screen    {_stats(sync_screen)}")
    print(f"   readings per page {min(per_page):.1f} .. {max(per_page):.1f} /s; the web thread took {sent / elapsed:.1f} "
          f"readings/s from the master (published {rate2:.1f}/s), {statistics.median(taken or [float('nan')]):.2f} ms "
          "each (JSON once for all pages)")
    print()
    print("machine:", noise.result())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
