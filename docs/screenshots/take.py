"""Take the README's screenshots of the web view (headless Chromium, Debian's, through Selenium).

Four simulated sensors, the master in quick mode, the page as the operator;
the prompts are answered through the page's own API. The live view is taken
at the runout step's prompt (1280 px), the end of the procedure once all four
wheels read valid (1920 and 390 px).

    .venv/bin/python docs/screenshots/take.py [--out docs/screenshots]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import can  # noqa: E402

from toecan.master import AlignmentMaster, MasterConfig, SimOperator  # noqa: E402
from toecan.report import AlignmentReport  # noqa: E402
from toecan.simnode import SimulatedSensors  # noqa: E402
from toecan.spec import VehicleSpec  # noqa: E402
from toecan.testing.browser import set_viewport, webdriver  # noqa: E402
from toecan.web.session import WebSession  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "screenshots")
    args = ap.parse_args()
    spec = VehicleSpec.load("demo")
    ch = f"screenshots-{os.getpid()}"
    bus = can.Bus(interface="virtual", channel=ch)
    try:
        with SimulatedSensors(bus, grade="navigation", seed=0):
            master = AlignmentMaster.open("virtual", ch, config=MasterConfig.quick())
            with WebSession("127.0.0.1:0", spec=spec, control=True, title="toecan live alignment") as web:
                op = web.web_operator
                assert op is not None
                master.operator = web.operator(master, SimOperator(master, retries=2))
                master.start()
                d = webdriver(1280, 1000)
                d.get(web.server.control_url)  # type: ignore[attr-defined]
                result: list[AlignmentReport] = []

                def run() -> None:
                    web.wait_start()
                    proc = master.run_procedure(calibrate=True)
                    result.append(AlignmentReport(proc.result, spec))
                    web.feed.set_report(result[0])

                worker = threading.Thread(target=run, daemon=True)
                worker.start()
                while worker.is_alive():
                    p = op.prompt
                    if p is not None:
                        if p["text"].startswith("Roll the vehicle"):
                            time.sleep(1.0)
                            d.save_screenshot(str(args.out / "procedure-1280.png"))  # type: ignore[attr-defined]
                        req = urllib.request.Request(
                            web.server.url + "api/answer", method="POST",
                            data=json.dumps({"id": p["id"], "answer": "done"}).encode(),
                            headers={"X-Toecan-Token": web.server.token, "Content-Type": "application/json"})
                        urllib.request.urlopen(req, timeout=10).read()
                    time.sleep(0.2)
                for width, height in ((1920, 1250), (390, 2500)):
                    set_viewport(d, width, height)
                    d.get("about:blank")  # type: ignore[attr-defined]
                    d.get(web.server.control_url)  # type: ignore[attr-defined]
                    deadline = time.monotonic() + 60
                    while time.monotonic() < deadline:  # all four wheels live on the page, and stay so a moment
                        if d.execute_script(  # type: ignore[attr-defined]
                                "return ['FL','FR','RL','RR'].every((w) => {const e = document.getElementById("
                                "'health-' + w); return e && e.textContent === 'live';})"):
                            time.sleep(0.3)
                            if d.execute_script(  # type: ignore[attr-defined]
                                    "return ['FL','FR','RL','RR'].every((w) => document.getElementById("
                                    "'health-' + w).textContent === 'live')"):
                                break
                        time.sleep(0.1)
                    d.save_screenshot(str(args.out / f"end-{width}.png"))  # type: ignore[attr-defined]
                d.quit()  # type: ignore[attr-defined]
                master.close()
    finally:
        bus.shutdown()
    print("wrote", ", ".join(str(p) for p in sorted(args.out.glob("*.png"))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
