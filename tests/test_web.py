"""toecan.web without a browser: the page's data from a reading, the feed's state, the web operator, the guards.

Pure functions and one real server on a free port (no master, no bus), so
these run in well under a second; the browser tests are test_web_browser.py.
"""

from __future__ import annotations

import json
import math
import threading
import urllib.error
import urllib.request
from types import MappingProxyType
from typing import Any

import pytest

from toecan.alignment import WHEEL_QUANTITIES, WHEELS, WheelReading, compute_alignment, heading_from_toe
from toecan.master import Action, EventKind, Instruction, LiveReading, MasterEvent, ProcedureAborted, WheelLive
from toecan.master.errors import TurnTooSmallError
from toecan.spec import VehicleSpec
from toecan.web import LiveFeed, WebOperator, WebServer, parse_listen
from toecan.web.app import host_allowed
from toecan.web.view import Units, event_view, reading_view, wheel_gauge_names

TOE = {"FL": 0.05, "FR": 0.30, "RL": 0.10, "RR": 0.10}  # FR out of the demo spec's ±0.10° around 0.05°
CAMBER = {"FL": -0.5, "FR": -0.5, "RL": -1.0, "RR": -1.0}


def _reading(lost: tuple[str, ...] = ()) -> LiveReading:
    readings = {w: WheelReading.missing() if w in lost else
                WheelReading(heading_from_toe(w, TOE[w]), CAMBER[w], 0.0012, 0.0021) for w in WHEELS}
    wheels = {w: WheelLive(wheel=w, valid=w not in lost, reading=readings[w], reasons=("lost",) if w in lost else (),
                           alive=w not in lost, still=True, still_for_s=3.0, settled=True, referenced=True,
                           calibrated=True, reanchored=False, runout_compensated=True, position=0,
                           drift_deg_per_s=0.0, drift_sigma_deg_per_s=math.nan, samples=100)
              for w in WHEELS}
    return LiveReading(7, 1.0, compute_alignment(readings), MappingProxyType(wheels))


def _gauge(view: dict[str, Any], wheel: str, quantity: str) -> dict[str, Any]:
    return next(g for g in view["wheels"][wheel]["gauges"] if g["slot"] == f"{quantity}.{wheel}")


def test_a_reading_becomes_gauges_against_the_spec_with_band_status_and_sigma() -> None:
    view = reading_view(_reading(), VehicleSpec.load("demo"), Units())
    json.dumps(view, allow_nan=False)  # strict JSON: no NaN anywhere
    assert [g["quantity"] for g in view["wheels"]["FL"]["gauges"]] == list(wheel_gauge_names())
    assert len(wheel_gauge_names()) == len(WHEEL_QUANTITIES) - 1  # every per-wheel quantity but centreline toe
    fr = _gauge(view, "FR", "toe_thrust_deg")
    assert fr["status"] == "out" and fr["text"] == "+0.300°" and fr["sigma_text"].startswith("±0.0")
    assert (fr["nominal"], fr["min"], fr["max"]) == pytest.approx((0.05, -0.05, 0.15))
    assert _gauge(view, "FL", "camber_deg")["status"] == "in"
    assert view["wheels"]["FL"]["health"] == "live"
    assert [g["id"] for g in view["axles"]["front"]] == ["total_toe_deg.front", "cross_camber_deg.front"]
    assert [g["id"] for g in view["single"]] == ["thrust_angle_deg", "steering_wheel_angle_deg"]
    tv = view["top_view"]
    assert tv["wheels"]["FR"]["toe_status"] == "out" and tv["wheels"]["FR"]["toe_text"] == "toe +0.300°"
    assert tv["thrust"]["valid"] and tv["axles"]["front"]["total_toe_text"] == "total toe +0.350°"


def test_a_lost_wheel_has_its_words_and_no_number_and_front_toe_falls_back_to_the_centreline() -> None:
    view = reading_view(_reading(lost=("RR",)), VehicleSpec.load("demo"), Units())
    rr = view["wheels"]["RR"]
    assert rr["health"] == "lost" and not rr["valid"]
    assert all(g["value"] is None and g["text"] is None and g["status"] == "invalid" for g in rr["gauges"])
    assert view["top_view"]["wheels"]["RR"]["toe_text"] == "invalid" and not view["top_view"]["thrust"]["valid"]
    fl = _gauge(view, "FL", "toe_thrust_deg")  # no thrust line without the rear: centreline toe, said so
    assert fl["id"] == "toe_deg.FL" and fl["text"] == "+0.050°" and "centreline" in fl["short"]


def test_units_mm_and_dm_write_what_the_report_writes() -> None:
    mm = reading_view(_reading(), None, Units("mm", 400.0))
    fr = _gauge(mm, "FR", "toe_thrust_deg")
    assert fr["unit"] == "mm" and fr["text"].endswith(" mm") and fr["value"] == pytest.approx(400 * math.tan(
        math.radians(0.30)))
    assert _gauge(mm, "FR", "camber_deg")["text"].endswith("°")  # camber stays in degrees
    dm = reading_view(_reading(), None, Units("dm"))
    assert _gauge(dm, "FR", "toe_thrust_deg")["text"] == "+0°18′00″"
    with pytest.raises(ValueError):
        Units("mm")  # needs the diameter


def test_the_feed_follows_the_procedure_in_the_terminal_words() -> None:
    feed = LiveFeed()
    for kind, message, data in [
        (EventKind.STEP_STARTED, "zero FL, FR, RL, RR", {"step": "zero"}),
        (EventKind.PROMPT, "Put sensor(s) FL in the zeroing fixture and let go", {}),
        (EventKind.PROGRESS, "drift dwell", {"step": "zero", "fraction": 0.5}),
    ]:
        feed.on_event(MasterEvent(kind, message, data=data))
    st = feed.state()
    assert st["step"] == "zero" and st["step_line"] == "step: zero FL, FR, RL, RR"
    assert st["instruction"] == "technician: Put sensor(s) FL in the zeroing fixture and let go"
    assert st["progress"] == {"message": "drift dwell", "fraction": 0.5}
    feed.on_event(MasterEvent(EventKind.STEP_FAILED, "sensor lost (no heartbeat) during the zero step", wheel="RR",
                              data={"step": "zero"}))
    st = feed.state()
    assert st["errors"] == ["[step-failed] RR sensor lost (no heartbeat) during the zero step"]
    assert st["step"] is None and st["progress"] is None
    assert event_view(MasterEvent(EventKind.NODE_LOST, "heartbeat missing", wheel="FL"))["line"] == \
        "[node-lost] FL heartbeat missing"


def _ask(op: WebOperator, fn: Any) -> tuple[threading.Thread, list[Any]]:
    out: list[Any] = []

    def run() -> None:
        try:
            out.append(fn())
        except BaseException as exc:  # noqa: B036
            out.append(exc)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    for _ in range(200):
        if op.prompt is not None:
            break
        threading.Event().wait(0.01)
    return t, out


def test_the_web_operator_waits_for_done_cancel_aborts_and_a_stale_answer_changes_nothing() -> None:
    feed = LiveFeed()
    op = WebOperator(feed)
    ins = Instruction(Action.TURN, ("FL",), 90.0, "calibrate", 1)
    t, out = _ask(op, lambda: op.perform(ins))
    prompt = op.prompt
    assert prompt is not None and prompt["text"] == f"{ins.text}." and feed.state()["prompt"] == prompt
    assert not op.answer(prompt["id"] + 1, "done"), "another prompt's answer"
    assert op.answer(prompt["id"], "done")
    t.join(5)
    assert out == [None] and op.performed == [ins] and feed.state()["prompt"] is None
    assert not op.answer(prompt["id"], "cancel"), "a second click"
    t, out = _ask(op, lambda: op.perform(ins))
    assert op.answer(op.prompt["id"], "cancel")  # type: ignore[index]
    t.join(5)
    assert isinstance(out[0], ProcedureAborted) and "aborted by the technician" in str(out[0])
    t, out = _ask(op, lambda: op.offer_retry(TurnTooSmallError("turned 3° of 90°", wheel="FL"), "pose 2 of FL"))
    assert op.prompt["kind"] == "retry" and "Redo pose 2 of FL?" in op.prompt["detail"]  # type: ignore[index]
    op.answer(op.prompt["id"], "done")  # type: ignore[index]
    t.join(5)
    assert out == [True]
    t, out = _ask(op, lambda: op.perform(ins))
    op.close()  # the server stops: an open prompt ends the procedure, like a closed terminal
    t.join(5)
    assert isinstance(out[0], ProcedureAborted)
    with pytest.raises(ValueError):
        op.answer(1, "yes")


def test_listen_addresses_and_host_names() -> None:
    assert parse_listen("8080") == ("127.0.0.1", 8080)
    assert parse_listen("0.0.0.0:80") == ("0.0.0.0", 80)
    assert parse_listen("[::1]:8080") == ("::1", 8080)
    for bad in ("", "http", "::1:80", "host:99999", ":80"):
        with pytest.raises(ValueError):
            parse_listen(bad)
    names = frozenset({"lift-3"})
    for ok in ("127.0.0.1:8080", "localhost:8080", "192.168.1.20", "[::1]:8080", "LIFT-3:8080"):
        assert host_allowed(ok, names), ok
    for bad in ("evil.example", "evil.example:8080", "127.0.0.1.nip.io:8080", ""):
        assert not host_allowed(bad, names), bad


def _request(url: str, method: str = "GET", headers: dict[str, str] | None = None,
             body: dict[str, Any] | None = None) -> tuple[int, dict[str, str], str]:
    data = json.dumps(body).encode() if body is not None else (b"{}" if method == "POST" else None)
    req = urllib.request.Request(url, data=data, method=method, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, dict(r.headers), r.read().decode()
    except urllib.error.HTTPError as exc:
        return exc.code, dict(exc.headers), exc.read().decode()


def test_the_server_guards_control_with_the_token_origin_and_host() -> None:
    feed = LiveFeed(title="a <b>title</b> from a file")
    op = WebOperator(feed)
    with WebServer(feed, "127.0.0.1:0", operator=op) as web:
        assert web.port != 0 and web.control_url == f"{web.url}#token={web.token}"
        status, headers, page = _request(web.url)
        assert status == 200 and "script-src 'self'" in headers["content-security-policy"]
        assert "<script>" not in page and "<b>" not in page, "the page has no inline script and no data in its HTML"
        good = {"X-Toecan-Token": web.token, "Content-Type": "application/json"}
        assert _request(web.url + "api/cancel", "POST")[0] == 403
        assert _request(web.url + "api/cancel", "POST", {**good, "Origin": "http://evil.example"})[0] == 403
        assert _request(web.url + "api/cancel", "POST", {**good, "Host": "evil.example"})[0] == 421
        assert _request(web.url + "api/cancel", "POST", good)[0] == 409  # nothing to cancel
        t, out = _ask(op, lambda: op.perform(Instruction(Action.MOUNT, WHEELS)))
        pid = op.prompt["id"]  # type: ignore[index]
        assert _request(web.url + "api/answer", "POST", {"Content-Type": "application/json"},
                        {"id": pid, "answer": "done"})[0] == 403
        assert _request(web.url + "api/answer", "POST", {**good, "Origin": web.url.rstrip("/")},
                        {"id": pid, "answer": "done"})[0] == 200
        t.join(5)
        assert out == [None]
        assert _request(web.url + "report.json")[0] == 404  # no report before the end
        state = json.loads(_request(web.url + "api/state")[2])
        assert state["title"] == "a <b>title</b> from a file" and state["control"] is True
        from toecan.report import AlignmentReport

        feed.set_report(AlignmentReport(_reading().result, VehicleSpec.load("demo")))
        status, headers, body = _request(web.url + "report.json")
        assert status == 200 and headers["content-disposition"] == 'attachment; filename="toecan-report.json"'
        assert json.loads(body)["verdict"]["after"]["status"] == "out"  # FR's toe
        status, headers, body = _request(web.url + "report.html")
        assert status == 200 and "sandbox" in headers["content-security-policy"] and "OUT OF TOLERANCE" in body
        assert feed.state()["report"]["text"] == "OUT OF TOLERANCE" and feed.state()["final"]["type"] == "result"


@pytest.mark.parametrize("argv,message", [
    (["master", "--web", "no-port"], "--web: expected [HOST:]PORT"),
    (["master", "--operator", "web"], "--operator web needs --web"),
    (["master", "--sim-hands", "--web", "8080"], "--sim-hands applies only with --operator web"),
    (["master", "--units", "mm"], "--units mm needs --rim-diameter-mm"),
    (["master", "--operator", "lift-controller", "--web", "8080"], "--web does not apply"),
    (["demo", "--web-linger", "3"], "--web-linger applies only with --web"),
    (["demo", "--operator", "web"], "--operator web needs --web"),
])
def test_bad_web_options_are_refused_before_anything_starts(argv: list[str], message: str,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    from toecan.cli import main

    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_without_the_web_extra_web_says_so_and_the_rest_still_works(monkeypatch: pytest.MonkeyPatch,
                                                                      capsys: pytest.CaptureFixture[str]) -> None:
    import sys

    from toecan.cli import main

    for name in [n for n in sys.modules if n == "toecan.web" or n.startswith("toecan.web.")]:
        monkeypatch.delitem(sys.modules, name)
    for name in [n for n in sys.modules if n.split(".")[0] in ("starlette", "uvicorn")] + ["starlette", "uvicorn"]:
        monkeypatch.setitem(sys.modules, name, None)  # import starlette → ImportError, as without the extra
    assert main(["master", "--web", "8080"]) == 2
    assert "--web needs the web extra: pip install 'toecan[web]'" in capsys.readouterr().err
    assert main(["master", "--duration", "1"]) == 2  # other checks still run without it (not an ImportError)
    assert "--duration applies only with --live" in capsys.readouterr().err
