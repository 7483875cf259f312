"""The technician's screen in a real headless Chromium (Debian's, driven by Selenium through Debian's chromedriver).

One shared run (the suite is over its time budget): four simulated sensors,
the master in quick mode, the web page as the operator. The tests run in file
order on it: the whole procedure clicked through in the browser (Start, every
Done); the live numbers on the page equal the API's reading within display
rounding; screenshots at 390 and 1920 px, saved as artefacts under pytest's
tmp dir and checked for the verdict and the four wheels; control without the
token refused (and the page without it view-only); last, a wheel whose sensor
stops shows as lost within a second of the master noticing, with no number.
The browser and driver are installed by ``toecan.testing.browser`` when
missing (as root, with apt-get); when they cannot be had the tests fail, they
never skip.
"""

from __future__ import annotations

import json
import os
import re
import struct
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import pytest

from toecan.master import Action, AlignmentMaster, EventKind, MasterConfig, MasterEvent, SimOperator
from toecan.report import AlignmentReport
from toecan.simnode import SimulatedSensors
from toecan.spec import VehicleSpec
from toecan.testing.browser import set_viewport, webdriver
from toecan.web.session import WebSession

pytestmark = pytest.mark.slow
WHEELS = ("FL", "FR", "RL", "RR")


class Rig:
    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.spec = VehicleSpec.load("demo")
        self.channel = f"test-web-{os.getpid()}-{time.monotonic_ns()}"
        self.events: list[MasterEvent] = []
        self.error: BaseException | None = None
        self.report: AlignmentReport | None = None
        self.done = threading.Event()

    def run(self) -> None:
        try:
            self.session.wait_start()
            proc = self.master.run_procedure(calibrate=True)
            self.report = AlignmentReport(proc.result, self.spec)
            self.session.feed.set_report(self.report)
        except BaseException as exc:  # noqa: B036  # the test reports it
            self.error = exc
        finally:
            self.done.set()


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    r = Rig(tmp_path_factory.mktemp("web-screenshots"))
    sensor_bus = can.Bus(interface="virtual", channel=r.channel)
    driver: Any = None
    try:
        with SimulatedSensors(sensor_bus, grade="navigation", seed=0) as sims:
            r.sims = sims  # type: ignore[attr-defined]
            master = AlignmentMaster.open("virtual", r.channel, config=MasterConfig.quick())
            r.master = master  # type: ignore[attr-defined]
            master.on_event(r.events.append)
            with WebSession("127.0.0.1:0", spec=r.spec, control=True) as session:
                r.session = session  # type: ignore[attr-defined]
                hands = SimOperator(master, turn_s=0.5, transfer_s=0.5, mount_s=0.5, roll_s=0.5, retries=2)
                master.operator = session.operator(master, hands)
                master.start()
                driver = webdriver(1280, 1000)
                r.driver = driver  # type: ignore[attr-defined]
                worker = threading.Thread(target=r.run, daemon=True)
                worker.start()
                try:
                    yield r
                finally:
                    master.abort("test over")
                    session.web_operator.close()  # type: ignore[union-attr]
                    worker.join(30)
                    master.close()
    finally:
        if driver is not None:
            driver.quit()
        sensor_bus.shutdown()


def _wait(cond: Any, what: str, timeout_s: float = 60.0, rig: Rig | None = None) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        if rig is not None and rig.error is not None:
            raise AssertionError(f"the procedure failed while waiting for {what}: {rig.error}")
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _post(url: str, body: dict[str, Any], headers: dict[str, str]) -> tuple[int, str]:
    req = urllib.request.Request(url, data=json.dumps(body).encode(), method="POST",
                                 headers={"Content-Type": "application/json", **headers})
    try:
        with urllib.request.urlopen(req, timeout=10) as resp:
            return resp.status, resp.read().decode()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read().decode()


def test_a_whole_procedure_is_clicked_through_in_the_browser(rig: Rig) -> None:
    d = rig.driver  # type: ignore[attr-defined]
    d.get(rig.session.server.control_url)  # type: ignore[attr-defined]
    assert d.find_element("id", "mode").text == "control"
    clicked: list[str] = []
    kinds: list[str] = []
    while not rig.done.is_set():
        if rig.error is not None:
            break
        shown = d.execute_script(
            "const b = document.getElementById('done'); const p = document.getElementById('prompt');"
            "return (!p.hidden && !b.hidden && !b.disabled) ? [p.dataset.id, "
            "document.getElementById('prompt-text').textContent, p.dataset.kind] : null")
        if shown:
            if shown[1].startswith("Roll the vehicle"):  # the live view during the procedure, with its prompt
                assert d.save_screenshot(str(rig.tmp / "procedure-1280.png"))
            d.find_element("id", "done").click()
            clicked.append(shown[1])
            kinds.append(shown[2])  # perform, or retry after a slip (a redo under load), or start
            _wait(lambda: d.execute_script("const p = document.getElementById('prompt'); return p.hidden "
                                           "|| p.dataset.id !== arguments[0] || document.getElementById('done')"
                                           ".disabled", shown[0]), "the click taken")
            _wait(lambda: d.execute_script("const p = document.getElementById('prompt'); return p.hidden "
                                           "|| p.dataset.id !== arguments[0]", shown[0]), "the prompt answered",
                  rig=rig)
        time.sleep(0.1)
    assert rig.error is None, f"the procedure failed: {rig.error}"
    assert clicked[0] == "Start the procedure" and kinds[0] == "start"
    performed = rig.session.web_operator.performed  # type: ignore[attr-defined]
    # every kind of instruction the procedure gives (the intrinsic calibration, the caster sweep and the live
    # adjustment are steps of their own, not run here)
    procedure = {Action.PLACE_ON_PLATFORM, Action.TURN, Action.PLACE_IN_FIXTURE, Action.MOUNT, Action.ROLL_WHEEL}
    assert {i.action for i in performed} == procedure, "every kind of instruction was answered on the page"
    assert [f"{i.text}." for i in performed] == [c for c, k in zip(clicked, kinds) if k == "perform"], \
        "each instruction was the terminal's text, clicked once"
    _wait(lambda: not d.find_element("id", "result").get_attribute("hidden"), "the verdict on the page")
    assert rig.report is not None
    assert d.find_element("id", "verdict").text == rig.report.verdict("after")["text"]
    steps = [e.data.get("step") for e in rig.events if e.kind is EventKind.STEP_DONE]
    assert steps == ["calibrate", "zero", "mount", "runout", "measure"], steps


_NUMBER = re.compile(r"^([+-]?)(\d+)(?:\.(\d+))?°$")


def _parse(text: str) -> tuple[float, float]:
    """'+0.0523°' → (0.0523, half a unit of its last decimal)."""
    m = _NUMBER.match(text.replace("−", "-"))
    assert m, f"not a number in degrees: {text!r}"
    decimals = len(m.group(3) or "")
    value = float(f"{m.group(1)}{m.group(2)}.{m.group(3) or '0'}")
    return value, 0.5 * 10.0 ** -decimals


def test_the_live_numbers_on_the_page_equal_the_api_reading_within_display_rounding(rig: Rig) -> None:
    d = rig.driver  # type: ignore[attr-defined]
    _wait(lambda: rig.master.reading() is not None and rig.master.reading().valid, "a valid reading",  # type: ignore[attr-defined]
          rig=rig)
    probe = """
const done = arguments[arguments.length - 1];
fetch('/api/reading', {cache: 'no-store'}).then((r) => r.json()).then((api) => {
  const shown = {};
  for (const g of document.querySelectorAll('.gauge')) shown[g.dataset.id] = g.querySelector('.g-value').textContent;
  done({api, epoch: document.body.dataset.epoch, shown});
});"""
    for _ in range(50):  # the page and the API at the same epoch (readings come at 10 Hz)
        got = d.execute_async_script(probe)
        if got["epoch"] == str(got["api"]["epoch"]):
            break
        time.sleep(0.03)
    else:
        raise AssertionError("the page never showed the API's latest reading")
    api = got["api"]
    gauges = [g for w in WHEELS for g in api["wheels"][w]["gauges"]]
    gauges += [g for a in ("front", "rear") for g in api["axles"][a]] + api["single"]
    compared = 0
    for g in gauges:
        text = got["shown"].get(g["id"])
        assert text is not None, f"{g['id']} has no gauge on the page"
        if not g["valid"]:
            assert text == "—", f"{g['id']} is invalid but the page shows {text!r}"
            continue
        value, half = _parse(text)
        assert abs(value - g["value_deg"]) <= half + 1e-12, (g["id"], text, g["value_deg"])
        compared += 1
    assert compared >= 4 * 2 + 2 + 2, f"only {compared} numbers compared"


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", data[16:24])


@pytest.mark.parametrize("width,height", [(390, 2600), (1920, 1300)])
def test_screenshots_at_both_widths_show_the_verdict_and_the_four_wheels(rig: Rig, width: int, height: int) -> None:
    d = rig.driver  # type: ignore[attr-defined]
    set_viewport(d, width, height)
    try:
        d.get("about:blank")  # a new page (the same address with a fragment would not reload)
        d.get(rig.session.server.control_url)  # type: ignore[attr-defined]
        _wait(lambda: d.execute_script("return document.body.dataset.epoch"), "a reading on the page")
        time.sleep(0.5)
        layout = d.execute_script("""
const box = (e) => { const r = e.getBoundingClientRect(); return [r.left, r.top, r.width, r.height]; };
const vw = document.documentElement.clientWidth;
const wheels = {};
for (const w of ['FL', 'FR', 'RL', 'RR']) {
  const e = document.getElementById('wheel-' + w);
  wheels[w] = {box: box(e), name: e.querySelector('.wheel-name').textContent,
               health: e.querySelector('.health').textContent, values: e.querySelectorAll('.g-value').length};
}
return {vw, scroll: document.documentElement.scrollWidth, wheels,
        verdict: document.getElementById('result').hidden ? null : document.getElementById('verdict').textContent,
        verdictBox: box(document.getElementById('verdict')),
        svg: box(document.getElementById('after-top-view')),
        valueSize: parseFloat(getComputedStyle(document.querySelector('.g-value')).fontSize)};""")
        png = rig.tmp / f"live-{width}.png"
        assert d.save_screenshot(str(png)), "no screenshot"
    finally:
        set_viewport(d, 1280, 1000)
    assert _png_size(png) == (width, height)
    assert layout["vw"] == width and layout["scroll"] <= width, f"the page is wider than {width} px: {layout}"
    assert layout["verdict"] == rig.report.verdict("after")["text"]  # type: ignore[union-attr]
    assert layout["verdictBox"][1] < 600, "the verdict is on the first screen"
    for w in WHEELS:
        info = layout["wheels"][w]
        left, top, bw, bh = info["box"]
        assert info["name"] == w and bw > 0 and bh > 0 and left >= 0 and left + bw <= width + 0.5, (w, info)
        assert info["values"] >= 2, f"{w}: toe and camber"
    assert 0 < layout["svg"][2] <= width
    assert layout["valueSize"] >= 28, "the numbers are large type"
    if width == 1920:  # the wheels sit around the top view: FL left of FR, RL below FL
        fl, fr, rl = (layout["wheels"][w]["box"] for w in ("FL", "FR", "RL"))
        assert fl[0] < layout["svg"][0] < fr[0] and rl[1] > fl[1]


def test_control_without_the_token_is_refused_and_the_page_is_view_only(rig: Rig) -> None:
    server = rig.session.server  # type: ignore[attr-defined]
    url = server.url
    body = {"id": 1, "answer": "done"}
    status, text = _post(url + "api/answer", body, {})
    assert status == 403 and "token" in text
    assert _post(url + "api/cancel", {}, {"X-Toecan-Token": "wrong"})[0] == 403
    # the right token from another site's page: refused all the same
    assert _post(url + "api/cancel", {}, {"X-Toecan-Token": server.token, "Origin": "http://evil.example"})[0] == 403
    assert _post(url + "api/cancel", {}, {"X-Toecan-Token": server.token, "Sec-Fetch-Site": "cross-site"})[0] == 403
    assert _post(url + "api/cancel", {}, {"X-Toecan-Token": server.token, "Host": "evil.example"})[0] == 421
    with pytest.raises(urllib.error.HTTPError) as info:  # state never changes on GET
        urllib.request.urlopen(url + "api/cancel", timeout=10)
    assert info.value.code == 405
    d = rig.driver  # type: ignore[attr-defined]
    d.get(url)  # no token in the address
    _wait(lambda: d.find_element("id", "mode").text == "view only", "the view-only badge")
    status = d.execute_async_script("""const done = arguments[arguments.length - 1];
fetch('/api/cancel', {method: 'POST', headers: {'X-Toecan-Token': ''}}).then((r) => done(r.status));""")
    assert status == 403
    assert rig.master.procedure.step is None, "nothing was cancelled"  # type: ignore[attr-defined]


def test_a_lost_wheel_shows_as_lost_within_a_second_with_no_number(rig: Rig) -> None:
    d = rig.driver  # type: ignore[attr-defined]
    d.get(rig.session.server.url)  # type: ignore[attr-defined]
    _wait(lambda: d.execute_script("const e = document.getElementById('health-RR'); return e && e.textContent"
                                   " === 'live'"), "RR live on the page", timeout_s=30)
    d.execute_script("""window.lostAt = null;
new MutationObserver(() => { const t = document.getElementById('health-RR').textContent;
  if (window.lostAt === null && /\\blost\\b/.test(t)) window.lostAt = Date.now(); })
  .observe(document.getElementById('wheel-RR'), {subtree: true, childList: true, characterData: true});""")
    seen = len(rig.events)  # the rig is shared: a loaded machine may have had RR lost for a moment before
    rig.sims["RR"].stop()  # type: ignore[attr-defined]  # its heartbeat stops
    lost = _wait(lambda: next((e for e in rig.events[seen:] if e.kind is EventKind.NODE_LOST and e.wheel == "RR"),
                              None), "the master noticing RR lost", timeout_s=10)
    shown_ms = _wait(lambda: d.execute_script("return window.lostAt"), "RR lost on the page", timeout_s=10)
    delay = shown_ms / 1e3 - lost.t_s
    assert delay <= 1.0, f"the page showed RR lost {delay:.2f} s after the master noticed"
    values = d.execute_script("return [...document.querySelectorAll('#wheel-RR .g-value')].map((e) => e.textContent)")
    assert values and all(v == "—" for v in values), f"a lost wheel shows no number, got {values}"
    assert "invalid" in d.find_element("id", "after-toe-RR").text
