"""The HTML report in a real headless Chromium: it renders, leads with the verdict, draws the SVG, fits a phone.

Chromium comes from Debian's package (installed by toecan.testing.browser when
missing and running as root, like the vcan harness installs User-Mode Linux);
when it cannot be had the test fails with what was tried, it never skips.
A probe script added to a copy of the page measures the layout after load and
leaves it in the DOM, which ``--dump-dom`` returns. Headless Chromium lays a
``--dump-dom`` window out at least 500 px wide, so the copy is measured inside
an iframe exactly as wide as the phone (media queries use the frame's width);
the screenshots are taken of the page itself at the width asked.
"""

from __future__ import annotations

import html
import json
import re
import struct
from pathlib import Path

import pytest

from toecan.alignment import WHEELS, WheelReading, compute_alignment, truth_result
from toecan.report import AlignmentReport
from toecan.spec import VehicleSpec
from toecan.testing.browser import chromium

CAMBER = {"FL": -0.5, "FR": -0.5, "RL": -1.0, "RR": -1.0}
BEFORE = {"FL": 0.30, "FR": 0.05, "RL": 0.10, "RR": 0.10}
AFTER = {"FL": 0.05, "FR": 0.05, "RL": 0.10, "RR": 0.10}

PROBE = """<script>
window.addEventListener("load", () => {
  const vw = document.documentElement.clientWidth;
  const over = [];
  for (const e of document.body.querySelectorAll("*")) {
    if (!(e instanceof HTMLElement) && e.tagName !== "svg") continue;  // SVG children are clipped by their svg
    const r = e.getBoundingClientRect();
    if (r.width > 0 && (r.right > vw + 0.5 || r.left < -0.5))
      over.push(`${e.tagName.toLowerCase()}#${e.id} ${Math.round(r.left)}..${Math.round(r.right)}`);
  }
  const box = (sel) => { const e = document.querySelector(sel); if (!e) return null;
                         const r = e.getBoundingClientRect(); return [r.left, r.top, r.width, r.height]; };
  const out = {vw, scrollWidth: document.documentElement.scrollWidth, over,
               verdict: (document.querySelector("#verdict-after strong") || {}).textContent || null,
               verdictBox: box("#verdict-after"), valuesBox: box("#values"), svgBox: box("#after-top-view"),
               wheels: document.querySelectorAll("svg rect.wheel").length};
  parent.document.getElementById("probe").textContent = JSON.stringify(out);
});
</script>"""


def _framed(page: str, width: int, height: int) -> str:
    """The page with the probe, in an iframe of ``width`` px (srcdoc: same origin, so the probe reports up)."""
    inner = html.escape(page.replace("</body>", PROBE + "</body>"), quote=True)
    return ('<!DOCTYPE html><html><head><meta charset="utf-8"/></head><body style="margin:0">'
            f'<iframe style="width:{width}px;height:{height}px;border:0;display:block" srcdoc="{inner}"></iframe>'
            '<pre id="probe"></pre></body></html>')


def _result(toe: dict[str, float]) -> object:
    readings = {w: WheelReading(-toe[w] if w in ("FL", "RL") else toe[w], CAMBER[w], 0.0004, 0.0006) for w in WHEELS}
    return compute_alignment(readings)


def _report() -> AlignmentReport:
    """A report as `toecan master` writes it: before/after, truth, the job, and wide metadata."""
    meta = {
        "source": "toecan master on udp_multicast channel 'ff15:7079:7468:6f6e:6465:6d6f:6d63:6173'",
        "operator": "sim", "sync_hz": 100.0, "calibrated": list(WHEELS), "runout_compensated": True,
        "timings_s": {"calibrate": 12.31, "zero": 5.2, "mount": 2.1, "runout": 4.4, "measure": 3.0},
        "bus": {"frames": 123456, "sample_sets": 30000, "lost_frames": 0, "malformed_frames": 0,
                "unknown_frames": 0, "unknown_ids": {}, "malformed_ids": {}, "foreign_syncs": 0},
        "nodes": {w: {"node_id": i + 1, "alive": True, "configured": True, "nmt_state": "OPERATIONAL", "boots": 1,
                      "bogus_boots": 0, "losses": 0, "calibrated": True}  # MasterStats.to_dict()["nodes"]
                  for i, w in enumerate(WHEELS)},
        "a_very_long_unbroken_value": "x" * 300,
    }
    job = {"make": "Volkswagen", "model": "Golf VII 1.4 TSI", "vin": "WVWZZZAUZFW123456", "plate": "B-TC 1234",
           "technician": "A. Mechanic", "shop": "Example Garage, Hauptstraße 1, 10115 Berlin"}
    return AlignmentReport(_result(AFTER), VehicleSpec.load("demo"), before=_result(BEFORE),
                           truth=truth_result(AFTER, CAMBER), meta=meta, job=job)


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    width, height = struct.unpack(">II", data[16:24])
    return width, height


@pytest.mark.slow
@pytest.mark.parametrize("width", [390, 1920])
def test_the_report_renders_in_chromium_with_the_verdict_first_and_nothing_overflowing(
        tmp_path: Path, width: int) -> None:
    browser = chromium()
    page = _report().to_html()
    (tmp_path / "report.html").write_text(page, encoding="utf-8")
    probed = tmp_path / "report-probe.html"
    probed.write_text(_framed(page, width, 2400), encoding="utf-8")

    png = browser.screenshot(tmp_path / "report.html", tmp_path / f"report-{width}.png", width, 2400)
    assert _png_size(png) == (width, 2400)

    dom = browser.dump_dom(probed, max(width, 500) + 40, 2500)
    m = re.search(r'<pre id="probe">(.+?)</pre>', dom, re.S)
    assert m, "the probe script did not run (#probe is empty in the dumped DOM):\n" + dom[-2000:]
    layout = json.loads(html.unescape(m.group(1)))
    assert layout["vw"] == width, layout
    assert layout["over"] == [], f"elements wider than the {width} px window: {layout['over']}"
    assert layout["scrollWidth"] <= width, layout
    assert layout["verdict"] == "within tolerance"
    assert "OUT OF TOLERANCE" in page and "OUT OF TOLERANCE" not in layout["verdict"]  # before, after
    assert layout["wheels"] == 8  # before and after, four wheels each
    vl, vt, vw_, vh = layout["verdictBox"]
    sl, st, sw, sh = layout["svgBox"]
    assert vt < layout["valuesBox"][1] < st, "the verdict leads, then the values, then the drawing"
    assert vt < 400, "the verdict is on the first screen"
    assert 0 < sw <= width and sh > 0.5 * sw, layout  # the SVG is drawn, scaled to the window


def test_without_a_browser_and_without_installing_the_test_fails_saying_what_was_tried(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from toecan.testing import browser

    monkeypatch.setattr(browser, "_found", None)
    monkeypatch.setenv("PATH", str(tmp_path))  # no chromium here
    monkeypatch.delenv("TOECAN_CHROMIUM", raising=False)
    monkeypatch.setenv("TOECAN_NO_INSTALL", "1")
    with pytest.raises(browser.BrowserUnavailable) as info:
        browser.chromium(log=lambda line: None)
    text = str(info.value)
    assert "none of chromium" in text and "TOECAN_NO_INSTALL=1" in text and "apt-get install -y chromium" in text
    monkeypatch.setenv("TOECAN_CHROMIUM", str(tmp_path / "no-such-browser"))
    with pytest.raises(browser.BrowserUnavailable, match="not an executable file"):
        browser.chromium(log=lambda line: None)
