"""toecan dump end to end: a generated bus log through every output mode, other sources, bad input."""

from __future__ import annotations

import gzip
import io
import json
import random
import sys
import threading
import uuid
from pathlib import Path

import can
import cantools
import pytest

from toecan import protocol
from toecan.dump import buslog
from toecan.dump.candump import parse_log_line
from toecan.dump.cursor import Cursor
from toecan.dump.sources import TextSource
from toecan.dump.tool import Dump, DumpError, DumpOptions, run_dump

FRAMES = 20_000


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, buslog.BusLogTruth]:
    path = tmp_path_factory.mktemp("dump") / "bus.log"
    truth = buslog.write_log(path, FRAMES, seed=3, drop_every=97)
    return path, truth


def dump(**kwargs: object) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    kwargs.setdefault("color", "never")
    status = run_dump(DumpOptions(**kwargs), out, err)  # type: ignore[arg-type]
    return status, out.getvalue(), err.getvalue()


def test_log_form_is_copied_byte_for_byte(log: tuple[Path, buslog.BusLogTruth]) -> None:
    path, truth = log
    status, out, err = dump(source=str(path), log_format=True, decode=False)
    assert (status, err) == (0, "")
    assert out == path.read_text()
    assert out.count("\n") == truth.frames == FRAMES
    parsed = [f for _, f in cantools.logreader.Parser(io.StringIO(out)).iterlines() if f is not None]
    assert len(parsed) == FRAMES  # cantools decode reads every line


def test_log_form_with_meaning_keeps_stdout_a_log_and_sends_the_summary_to_stderr(
        log: tuple[Path, buslog.BusLogTruth]) -> None:
    path, _ = log
    status, out, err = dump(source=str(path), log_format=True)
    assert status == 0
    assert out == path.read_text()
    assert err.startswith("== summary: 20000 frames")


def test_every_pdo_decodes_as_cantools_does(log: tuple[Path, buslog.BusLogTruth]) -> None:
    path, truth = log
    status, out, _ = dump(source=str(path), json=True)
    assert status == 0
    objects = [json.loads(line) for line in out.splitlines()]
    assert "summary" in objects[-1]
    frames = objects[:-1]
    assert len(frames) == truth.frames
    db = protocol.dbc()
    checked = 0
    for obj in frames:
        if obj["service"][1:4] != "PDO":
            continue
        expected = db.decode_message(obj["id"], bytes.fromhex(obj["data"]), decode_choices=False)
        assert obj["signals"].keys() == expected.keys()
        for name, value in expected.items():
            assert obj["signals"][name] == pytest.approx(value, rel=1e-12, abs=1e-12), (obj["id_hex"], name)
        checked += 1
    pdo_cobs = [c for c in truth.by_cob if 0x180 <= c < 0x580]
    assert checked == sum(truth.by_cob[c] for c in pdo_cobs) > 15_000


def test_euler_angles_are_the_generators(tmp_path: Path) -> None:
    path = tmp_path / "clean.log"
    truth = buslog.write_log(path, 2_000, seed=5, drop_every=0, keep_euler=True)
    status, out, _ = dump(source=str(path), json=True, filters=["181:7FF"], summary="none")
    assert status == 0
    got = [(o["signals"]["Yaw"], o["signals"]["Pitch"], o["signals"]["Roll"])
           for o in map(json.loads, out.splitlines())]
    assert len(got) == truth.by_cob[0x181]
    assert got == truth.euler[1][: len(got)]  # both are raw × 180/32768, exact in binary


def test_summary_agrees_with_what_the_log_holds(log: tuple[Path, buslog.BusLogTruth]) -> None:
    path, truth = log
    status, out, _ = dump(source=str(path), summary="only", json=True)
    assert status == 0
    summary = json.loads(out)["summary"]
    lost = {cob: stats["lost"] for node in summary["nodes"].values() for cob, stats in node["pdos"].items()}
    assert {int(c, 16): n for c, n in lost.items() if n} == dict(truth.dropped)
    assert sum(truth.dropped.values()) >= 15
    nodes = summary["nodes"]
    assert sum(n["emcy_count"] for n in nodes.values()) == truth.emcys == 2
    assert sum(n["sdo_abort_count"] for n in nodes.values()) == truth.sdo_aborts > 0
    assert all(n["nmt_state"] == "operational" for n in nodes.values())
    assert nodes["1"]["heartbeat_period_ms"] == pytest.approx(100.0, abs=0.5)
    assert nodes["1"]["pdos"]["181"]["rate_hz"] == pytest.approx(100.0, abs=0.5)
    bus = summary["bus"]
    assert bus["frames"] == truth.frames
    assert bus["bits_worst_case"] == truth.bits_worst
    assert bus["load_percent_worst_case"] == pytest.approx(
        truth.bits_worst * 100 / (500_000 * truth.duration_s), rel=1e-9)
    assert summary["sync_rate_hz"] == pytest.approx(100.0, abs=0.5)


def test_load_at_another_bitrate_and_without_stuffing(log: tuple[Path, buslog.BusLogTruth]) -> None:
    path, truth = log
    status, out, _ = dump(source=str(path), summary="only", bitrate=250_000, stuffing="none")
    assert status == 0
    mean = truth.bits_worst * 100 / (250_000 * truth.duration_s)
    assert "without stuffing" not in out.splitlines()[1]
    assert f"(worst-case stuffing: {mean:.1f} %)" in out
    assert "assuming no bit stuffing: 47+8n" in out


def _view(line: str) -> str:
    """candump's default view of a -L line, written independently of toecan.dump.candump."""
    ts, channel, field = line.split()
    can_id, data = field.split("#")
    pairs = " ".join(data[i:i + 2] for i in range(0, len(data), 2))
    return f"  {channel}  {can_id}   [{len(data) // 2}]  {pairs}" if data else f"  {channel}  {can_id}   [0] "


def test_default_view_is_candumps_then_the_meaning(log: tuple[Path, buslog.BusLogTruth]) -> None:
    path, _ = log
    lines = path.read_text().splitlines()
    status, out, _ = dump(source=str(path), decode=False)
    assert status == 0
    assert out.splitlines() == [_view(line) for line in lines]
    status, out, _ = dump(source=str(path), count=8, summary="none")
    shown = out.splitlines()
    assert shown[0] == "  vcan0  701   [1]  00  :: boot-up FL"
    assert shown[5] == "  vcan0  000   [2]  01 00  :: NMT start all nodes"
    assert shown[6] == "  vcan0  080   [0]   :: SYNC"
    assert shown[7].startswith("  vcan0  181   [8]  ") and ":: TPDO1 FL Euler: Yaw=" in shown[7]
    assert all(s.split("  :: ")[0] == _view(line) for s, line in zip(shown, lines))


def test_cantools_reads_the_default_view_with_meaning(log: tuple[Path, buslog.BusLogTruth]) -> None:
    path, _ = log
    status, out, _ = dump(source=str(path), count=300, timestamps="a")
    assert status == 0
    parser = cantools.logreader.Parser(io.StringIO(out))
    frames = [f for _, f in parser.iterlines() if f is not None]
    expected = [parse_log_line(line) for line in path.read_text().splitlines()[:300]]
    assert [(f.frame_id, f.data) for f in frames] == [(e.can_id, e.data) for e in expected]


def test_default_view_round_trips_to_the_log(log: tuple[Path, buslog.BusLogTruth], tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    path, _ = log
    status, view, _ = dump(source=str(path), timestamps="a", decode=False, count=2000)
    assert status == 0 and view.startswith(" (1700000000.")
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(view.encode())))
    status, out, err = dump(source="-", log_format=True, decode=False)
    assert (status, err) == (0, "")
    assert out.splitlines() == path.read_text().splitlines()[:2000]


def test_timestamps_zero_and_delta(log: tuple[Path, buslog.BusLogTruth]) -> None:
    path, _ = log
    stamps = [parse_log_line(line).ts for line in path.read_text().splitlines()[:3]]
    us = [int(s.replace(".", "")) for s in stamps]  # type: ignore[union-attr]
    _, out, _ = dump(source=str(path), timestamps="z", decode=False, count=3)
    assert [line[:13] for line in out.splitlines()] == [f" ({(u - us[0]) // 10**6:03d}.{(u - us[0]) % 10**6:06d})"
                                                       for u in us]
    _, out, _ = dump(source=str(path), timestamps="d", decode=False, count=3)
    deltas = [0, us[1] - us[0], us[2] - us[1]]
    assert [line[:13] for line in out.splitlines()] == [f" (000.{d:06d})" for d in deltas]


def test_filters_and_count(log: tuple[Path, buslog.BusLogTruth]) -> None:
    path, _ = log
    _, out, _ = dump(source=str(path), filters=["181:7FF,182:7FF"], count=6, decode=False)
    ids = [line.split()[1] for line in out.splitlines()]
    assert ids == ["181", "182"] * 3
    _, out, _ = dump(source=str(path), filters=["700:780", "701~7FF", "j"], decode=False, log_format=True)
    assert {line.split()[2][:3] for line in out.splitlines()} == {"702", "703", "704", "710"}


def test_ascii_column(tmp_path: Path) -> None:
    path = tmp_path / "ascii.log"
    path.write_text("(1.000000) vcan0 123#414243\n")
    _, out, _ = dump(source=str(path), ascii=True, decode=False)
    assert out == "  vcan0  123   [3]  41 42 43" + " " * 18 + "'ABC'\n"


def test_unusual_frames_pass(tmp_path: Path) -> None:
    lines = [
        "(1.000000) vcan0 123#R",
        "(1.000001) vcan0 701#R",
        "(1.000002) vcan0 123##1112233",
        "(1.000003) vcan0 20000004#0004000000000000",
        "(1.000004) vcan0 1ABCDEF0#DEADBEEF",
        "(1.000005) vcan1 181#0000000000000001",
    ]
    path = tmp_path / "odd.log"
    path.write_text("\n".join(lines) + "\n")
    status, out, err = dump(source=str(path), log_format=True, decode=False)
    assert (status, err, out) == (0, "", path.read_text())
    status, out, err = dump(source=str(path))
    assert status == 0 and err == ""
    shown = out.splitlines()
    assert shown[0] == "  vcan0       123   [0]  remote request  :: UNKNOWN remote request" or \
        shown[0] == "  vcan0  123   [0]  remote request  :: UNKNOWN remote request"
    assert shown[1].endswith("remote request  :: node guarding request FL")
    assert shown[2] == "  vcan0  123  [03]  11 22 33"
    assert shown[3] == "  vcan0  20000004   [8]  00 04 00 00 00 00 00 00   ERRORFRAME  :: error frame"
    assert shown[4] == "  vcan0  1ABCDEF0   [4]  DE AD BE EF"
    # after a 29-bit id candump indents 11-bit ids; a new interface name widens the column
    assert shown[5].startswith("  vcan1       181   [8]  00 00 00 00 00 00 00 01  :: TPDO1 FL Euler:")


def test_malformed_lines_are_reported_with_their_number_and_skipped(tmp_path: Path) -> None:
    good = ["(1.000000) vcan0 181#0000000000000001", "(1.000100) vcan0 080#", "(1.000200) vcan0 701#05"]
    lines = [good[0], "(1.000050) vcan0 181#ZZ00", good[1], "garbage", "", good[2], "(1.0003) vcan0 9999#00"]
    path = tmp_path / "bad.log"
    path.write_text("\n".join(lines) + "\n")
    status, out, err = dump(source=str(path), log_format=True, decode=False)
    assert status == 0
    assert out.splitlines() == good
    assert err.splitlines() == [
        "toecan dump: line 2: bad hex data 'ZZ' \u2014 skipped",
        "toecan dump: line 4: not a candump line 'interface id [len] data' \u2014 skipped",
        "toecan dump: line 7: bad CAN id '9999' (3 or 8 hex digits) \u2014 skipped",
    ]
    status, out, err = dump(source=str(path))
    assert "3 malformed lines skipped" in out


def test_reports_stop_after_a_limit(tmp_path: Path) -> None:
    path = tmp_path / "many.log"
    path.write_text("".join(f"(1.{k:06d}) vcan0 181#Z{k % 10}\n(1.{k:06d}) vcan0 080#\n" for k in range(300)))
    status, out, err = dump(source=str(path), decode=False)
    assert status == 0 and out.count("\n") == 300
    assert err.count("skipped") == 100
    assert "further malformed lines are counted, not reported" in err


def test_a_truncated_last_line_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "cut.log"
    path.write_text("(1.000000) vcan0 181#0011\n(1.000100) vcan0 181#00112")
    status, out, err = dump(source=str(path), log_format=True, decode=False)
    assert status == 1
    assert out == "(1.000000) vcan0 181#0011\n"
    assert "error:" in err and "line 2: truncated last line" in err and "Traceback" not in err


def test_binary_garbage_is_an_error(tmp_path: Path) -> None:
    rng = random.Random(7)
    path = tmp_path / "noise.log"
    path.write_bytes(bytes(rng.randrange(256) for _ in range(20_000)))
    status, out, err = dump(source=str(path))
    assert status == 1 and out == ""
    assert "binary data, not a CAN log in text form" in err


def test_mostly_binary_stdin_is_an_error(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = random.Random(8)
    noise = b"\n".join(bytes(rng.randrange(1, 256) for _ in range(40)) + b"\x00" for _ in range(50)) + b"\n"
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(noise)))
    status, _, err = dump(source="-", decode=False)
    assert status == 1 and "binary data" in err


def test_missing_file_is_an_error(tmp_path: Path) -> None:
    status, _, err = dump(source=str(tmp_path / "nope.log"))
    assert status == 1 and "no such file" in err


def test_gzip_logs(log: tuple[Path, buslog.BusLogTruth], tmp_path: Path) -> None:
    path, _ = log
    text = path.read_text()
    packed = tmp_path / "bus.log.gz"
    packed.write_bytes(gzip.compress(text.encode()))
    status, out, _ = dump(source=str(packed), log_format=True, decode=False)
    assert status == 0 and out == text
    cut = tmp_path / "cut.log.gz"
    cut.write_bytes(packed.read_bytes()[: len(packed.read_bytes()) // 2])
    status, out, err = dump(source=str(cut), log_format=True, decode=False)
    assert status == 1 and "truncated gzip" in err
    assert text.startswith(out) and out.count("\n") > 1000  # everything up to the damage is out


MESSAGES = [
    can.Message(timestamp=1.0 + k / 100, arbitration_id=0x181 + k % 4, is_extended_id=False,
                data=bytes([k % 256, 0, 1, 2, 3, 4, 5, k % 256]), channel=0) for k in range(200)
] + [can.Message(timestamp=4.0, arbitration_id=0x12345678, is_extended_id=True, data=b"\x01\x02", channel=0)]


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".csv", ".trc", ".asc.gz"])
def test_python_can_log_formats(suffix: str, tmp_path: Path) -> None:
    path = tmp_path / f"bus{suffix}"
    with can.Logger(str(path)) as writer:
        for msg in MESSAGES:
            writer.on_message_received(msg)
    status, out, err = dump(source=str(path), log_format=True, decode=False)
    assert status == 0, err
    frames = [parse_log_line(line) for line in out.splitlines()]
    assert [(f.can_id, f.is_extended, f.data) for f in frames] == \
        [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in MESSAGES]


def test_a_truncated_blf_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "bus.blf"
    with can.Logger(str(path)) as writer:
        for msg in MESSAGES * 20:
            writer.on_message_received(msg)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])
    status, _, err = dump(source=str(path), decode=False)
    assert status == 1
    assert "error:" in err and "bus.blf" in err and "Traceback" not in err


def _live(options: DumpOptions, frames: list[can.Message]) -> tuple[int, str]:
    """Run a dump on a virtual bus while another thread keeps sending ``frames``."""
    out = io.StringIO()
    d = Dump(options, out, io.StringIO())
    done = threading.Event()

    def send() -> None:
        with can.Bus(interface="virtual", channel=options.channel or "", receive_own_messages=False) as bus:
            while not done.is_set():
                for msg in frames:
                    bus.send(msg)
                done.wait(0.02)

    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    try:
        status = d.run()
    finally:
        done.set()
        sender.join(5)
    return status, out.getvalue()


def test_live_bus_through_python_can() -> None:
    channel = f"dump-{uuid.uuid4().hex[:8]}"
    frames = [can.Message(arbitration_id=0x701, data=b"\x05", is_extended_id=False),
              can.Message(arbitration_id=0x080, data=b"", is_extended_id=False)]
    status, out = _live(DumpOptions(interface="virtual", channel=channel, count=6, duration=30, color="never"),
                        frames)
    assert status == 0
    shown = out.splitlines()
    assert len(shown) == 6
    assert set(shown) == {f"  {channel}  701   [1]  05  :: heartbeat FL operational",
                          f"  {channel}  080   [0]   :: SYNC"}


def test_live_bus_from_python_can_configuration(monkeypatch: pytest.MonkeyPatch) -> None:
    channel = f"dump-{uuid.uuid4().hex[:8]}"
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", channel)
    frames = [can.Message(arbitration_id=0x000, data=b"\x01\x00", is_extended_id=False)]
    options = DumpOptions(count=2, duration=30, summary="only", color="never")
    options.channel = None
    out = io.StringIO()
    d = Dump(options, out, io.StringIO())
    done = threading.Event()

    def send() -> None:
        with can.Bus(interface="virtual", channel=channel) as bus:
            while not done.is_set():
                bus.send(frames[0])
                done.wait(0.02)

    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    try:
        assert d.run() == 0
    finally:
        done.set()
        sender.join(5)
    assert out.getvalue().startswith("== summary: 2 frames")


def test_a_bus_that_cannot_open_is_an_error() -> None:
    status, _, err = dump(interface="no-such-interface", channel="x", duration=1)
    assert status == 1 and "cannot open bus" in err


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"log_format": True, "json": True}, "-L writes candump's log form"),
        ({"timestamps": "x"}, "timestamp mode"),
        ({"count": 0}, "count must be at least 1"),
        ({"source": "a.log", "interface": "virtual"}, "either a log file or a bus"),
        ({"source": "a.log", "duration": 1.0}, "live bus only"),
        ({"bitrate": 0}, "bit rate"),
        ({"dbc": ["/nonexistent.dbc"]}, "not found"),
    ],
)
def test_options_that_do_not_fit_are_refused(options: dict, message: str) -> None:
    with pytest.raises(DumpError, match=message):
        Dump(DumpOptions(**options), io.StringIO(), io.StringIO())


ODD_LINES = [
    "(1700000000.500000) vcan0 1ABCDEF0#DEADBEEF",  # 29-bit: candump indents 11-bit ids from here on
    "(1700000000.500000) vcan0 123#R",
    "(1700000000.500000) vcan0 123#R2",
    "(1700000000.500000) vcan0 123##1AABB",
    "(1700000000.500000) vcan0 181#aabbccdd",  # lower-case data
    "(1700000000.500000) vcan1234 181#00",  # another, longer interface name
    "(1700000000.500000) vcan0 181#0011223344556677_C",  # candump's len8_dlc suffix
    "(1700000000.5) vcan0 181#00",  # a short timestamp: malformed
    "(1700000000.500000)  vcan0 181#00",  # two spaces
    "(1700000000.500000) vcan0 181#00\r",  # CRLF
    "(1700000000.500000) vcan0 181#0G",  # malformed
    "",  # blank
    "(1700000000.500000) vcan0 20000004#0004000000000000",
]


@pytest.mark.parametrize("mode", [
    {"decode": False}, {"decode": False, "timestamps": "a"}, {"decode": False, "log_format": True},
    {}, {"log_format": True}, {"json": True}, {"timestamps": "d", "ascii": True}, {"count": 4321},
    {"filters": ["181:7FF,0~780"]}, {"summary": "only"},
])
@pytest.mark.parametrize("block", [4096, 1 << 20])
def test_the_block_path_prints_what_the_line_path_prints(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                         mode: dict, block: int) -> None:
    rng = random.Random(11)
    lines = list(buslog.iter_lines(6000, seed=4))
    for k in range(len(ODD_LINES) * 3):
        lines.insert(rng.randrange(len(lines)), ODD_LINES[k % len(ODD_LINES)] + "\n")
    path = tmp_path / "mixed.log"
    path.write_text("".join(lines) + "(1700000099.000000) vcan0 181#0011")  # no newline at the end
    monkeypatch.setattr(TextSource, "block_size", block)
    from toecan.dump import blockscan
    scans = []
    real_scan = blockscan.BlockScanner.scan
    monkeypatch.setattr(blockscan.BlockScanner, "scan", lambda self, b: scans.append(1) or real_scan(self, b))
    fast = dump(source=str(path), **mode)
    assert scans  # the vectorised path ran
    monkeypatch.setattr(Cursor, "_scan_block", lambda self, b: self._lines(b.decode("utf-8", "surrogateescape")))
    slow = dump(source=str(path), **mode)
    assert fast == slow
    assert fast[0] == 0 and "line " in fast[2]
    if mode == {"decode": False}:
        assert fast[1].count("\n") == len(lines) + 1 - 3 * 3  # less 6 malformed and 3 blank lines


def test_colour_only_when_asked_or_on_a_terminal(log: tuple[Path, buslog.BusLogTruth]) -> None:
    path, _ = log
    _, plain, _ = dump(source=str(path), count=6, summary="none", color="auto")  # a StringIO is no terminal
    assert "\x1b[" not in plain
    _, painted, _ = dump(source=str(path), count=6, summary="none", color="always")
    lines = painted.splitlines()
    assert lines[0] == "  vcan0  701   [1]  00  :: \x1b[33mboot-up FL\x1b[0m"  # the frame itself stays plain
    assert lines[5] == "  vcan0  000   [2]  01 00  :: \x1b[33mNMT start all nodes\x1b[0m"
    assert [line.split("  :: ")[0] for line in lines] == [line.split("  :: ")[0] for line in plain.splitlines()]


def test_json_without_meaning(log: tuple[Path, buslog.BusLogTruth]) -> None:
    path, _ = log
    _, out, _ = dump(source=str(path), json=True, decode=False, count=2)
    first = json.loads(out.splitlines()[0])
    ts = parse_log_line(path.read_text().splitlines()[0]).ts
    assert first == {"t": float(ts), "channel": "vcan0", "id": 0x701, "id_hex": "701", "extended": False,  # type: ignore[arg-type]
                     "remote": False, "error": False, "fd": False, "dlc": 1, "data": "00"}
    assert len(out.splitlines()) == 2


def test_no_bus_configured_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    status, _, err = dump(duration=1)
    assert status == 1 and "names no interface" in err and "--interface" in err


def test_a_text_stream_of_the_caller(log: tuple[Path, buslog.BusLogTruth], monkeypatch: pytest.MonkeyPatch) -> None:
    path, _ = log
    monkeypatch.setattr(TextSource, "block_size", 4096)
    source = TextSource("mine", stream=io.StringIO(path.read_text()))
    chunks = list(source.blocks(source.open_binary(), 1 << 22))
    assert b"".join(chunks).decode() == path.read_text()
    assert len(chunks) > 1  # read a block at a time, not all at once


def test_the_steering_tpdo_decodes_with_its_not_available(tmp_path: Path) -> None:
    """Master TPDO4 (0x490, issue 15): caster FL/FR, SAI FL/FR in 0.001 deg; -32768 is "not available"."""
    path = tmp_path / "steering.log"
    # 0x170C = 5900 -> 5.9 deg, 0x1798 = 6040 -> 6.04, 0x8000 not available, 0x32C8 = 13000 -> 13.0
    path.write_text("(1.000000) vcan0 490#0C1798170080C832\n")
    status, out, err = dump(source=str(path))
    assert (status, err) == (0, "")
    assert "TPDO4 Master" in out or "Master_Steering" in out, out
    assert "CasterFL=5.900 deg" in out and "CasterFR=6.040 deg" in out and "SaiFR=13.000 deg" in out, out
    assert "SaiFL=not available" in out, out
