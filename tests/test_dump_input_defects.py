"""Input that broke ``toecan dump`` (issue 12): each case fails without its fix.

Short and blank lines among canonical ones, a line of megabytes, a huge interface
name, candump's len8_dlc suffix, timestamps without six fraction digits, CAN FD
from CSV, ASC dates and channel names, damaged ASC/TRC records, prose, and a
summary that must not count PDOs a node's NMT state forbade as lost.
"""

from __future__ import annotations

import io
import json
import struct
import sys
import time
from pathlib import Path

import can
import pytest

from toecan.dump import buslog
from toecan.dump.candump import FD, LineError, REMOTE, format_log, parse_log_line, parse_view_line
from toecan.dump.tool import DumpOptions, run_dump

VIEWS = [
    pytest.param({"summary": "none"}, id="default"),
    pytest.param({"log_format": True, "summary": "none"}, id="-L"),
    pytest.param({"log_format": True, "decode": False}, id="-L --no-decode"),
    pytest.param({"decode": False}, id="--no-decode"),
    pytest.param({"json": True, "summary": "none"}, id="--json"),
    pytest.param({"summary": "only"}, id="--summary"),
]


def dump(**kwargs: object) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    kwargs.setdefault("color", "never")
    status = run_dump(DumpOptions(**kwargs), out, err)  # type: ignore[arg-type]
    return status, out.getvalue(), err.getvalue()


def frames_out(options: dict, out: str) -> int:
    """Frames a view printed (the summary's own count for --summary)."""
    if options.get("summary") == "only":
        return int(out.split("== summary: ")[1].split(" frames")[0])
    if options.get("json"):
        return sum(1 for line in out.splitlines() if line.startswith("{") and '"summary"' not in line[:12])
    return sum(1 for line in out.splitlines() if line.startswith(("  vcan0", "(")))


class Chunked(io.RawIOBase):
    """stdin as a pipe delivers it: each read returns the next of ``pieces`` (at most ``n`` bytes)."""

    def __init__(self, pieces: list[bytes]) -> None:
        self._pieces = [p for p in pieces if p]

    def readable(self) -> bool:
        return True

    def read1(self, n: int = -1) -> bytes:
        if not self._pieces:
            return b""
        piece = self._pieces.pop(0)
        if 0 < n < len(piece):
            piece, rest = piece[:n], piece[n:]
            self._pieces.insert(0, rest)
        return piece

    read = read1


def as_stdin(monkeypatch: pytest.MonkeyPatch, data: bytes | list[bytes], size: int = 65536) -> None:
    pieces = data if isinstance(data, list) else [data[k:k + size] for k in range(0, len(data), size)]

    class Stdin:
        buffer = Chunked(pieces)
    monkeypatch.setattr(sys, "stdin", Stdin)


# -- short lines among canonical ones ----------------------------------------------------------------


@pytest.mark.parametrize("options", VIEWS)
def test_a_blank_last_line_after_many_frames(options: dict, tmp_path: Path) -> None:
    lines = list(buslog.iter_lines(300, seed=4))
    path = tmp_path / "blank.log"
    path.write_text("".join(lines) + "\n")
    status, out, err = dump(source=str(path), **options)
    assert status == 0, err
    assert "Traceback" not in err and "IndexError" not in err
    assert frames_out(options, out) == 300


@pytest.mark.parametrize("options", VIEWS)
def test_short_lines_between_canonical_ones_in_a_pipe(options: dict, monkeypatch: pytest.MonkeyPatch) -> None:
    lines = list(buslog.iter_lines(5000, seed=5))
    shorts = ["\n", "x\n", "(1)\n", "   \n"]
    # every read ends with a short line after 100 canonical ones: the block ends with it
    pieces = ["".join(lines[k:k + 100]) + shorts[k // 100 % 4] for k in range(0, 5000, 100)]
    as_stdin(monkeypatch, [p.encode() for p in pieces])
    status, out, err = dump(source="-", **options)
    assert status == 0, err
    assert "Traceback" not in err
    assert frames_out(options, out) == 5000


# -- a line of megabytes -----------------------------------------------------------------------------


@pytest.mark.parametrize("where", ["file", "pipe"])
def test_a_ten_megabyte_line_is_skipped_with_its_number(where: str, tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    good = list(buslog.iter_lines(400, seed=6))
    data = ("".join(good[:200]) + "A" * 10_000_000 + "\n" + "".join(good[200:])).encode()
    if where == "file":
        path = tmp_path / "long.log"
        path.write_bytes(data)
        source = str(path)
    else:
        as_stdin(monkeypatch, data, size=1 << 16)
        source = "-"
    status, out, err = dump(source=source, log_format=True, decode=False)
    assert status == 0, err
    assert out == "".join(good)  # everything before and after the long line
    assert "line 201:" in err and "skipped" in err


# -- a huge interface name ---------------------------------------------------------------------------


def test_a_huge_interface_name_does_not_pad_the_other_lines(tmp_path: Path) -> None:
    good = list(buslog.iter_lines(1000, seed=7))
    long_name = "x" * 3000
    path = tmp_path / "name.log"
    path.write_text(f"(1700000000.000000) {long_name} 123#11\n" + "".join(good))
    status, out, err = dump(source=str(path), decode=False)
    assert status == 0, err
    lines = out.splitlines()
    assert len(lines) == 1001
    assert max(len(line) for line in lines[1:]) < 80  # "  vcan0  181   [8]  …" stays short
    assert long_name in lines[0]  # the name itself is kept


# -- candump's len8_dlc and six-digit timestamps -----------------------------------------------------


def test_len8_dlc_suffix_is_read_as_can_utils_does(tmp_path: Path) -> None:
    f = parse_log_line("(1700000000.000000) can0 123#0011223344556677_C")
    assert f.data == bytes.fromhex("0011223344556677") and f.dlc == 12 and not f.flags
    assert format_log(f) == "(1700000000.000000) can0 123#0011223344556677_C"
    r = parse_log_line("(1700000000.000000) can0 123#R8_9")
    assert r.flags == REMOTE and r.dlc == 9 and format_log(r).endswith("123#R8_9")
    for bad in ("123#00112233445566_C", "123#0011223344556677_8", "123#0011223344556677_",
                "123#0011223344556677_CC", "123##10011223344556677_C", "123#0011223344556677_G"):
        with pytest.raises(LineError):
            parse_log_line(f"(1700000000.000000) can0 {bad}")
    path = tmp_path / "dlc.log"
    text = "(1700000000.000000) can0 123#0011223344556677_C\n(1700000000.000100) can0 080#\n"
    path.write_text(text)
    status, out, err = dump(source=str(path), log_format=True, decode=False)
    assert status == 0 and out == text and err == ""
    status, out, _ = dump(source=str(path), json=True, summary="none")
    assert json.loads(out.splitlines()[0])["dlc"] == 12


@pytest.mark.parametrize("ts", ["1700000000.5", "1700000000.12345", "1700000000.1234567", "1700000000."])
def test_a_timestamp_without_six_fraction_digits_is_malformed(ts: str, tmp_path: Path) -> None:
    with pytest.raises(LineError, match="timestamp"):
        parse_log_line(f"({ts}) can0 123#00")
    with pytest.raises(LineError, match="timestamp"):
        parse_view_line(f" ({ts})  can0  123   [1]  00")
    path = tmp_path / "ts.log"
    path.write_text(f"(1700000000.000000) can0 080#\n({ts}) can0 123#00\n")
    status, out, err = dump(source=str(path), log_format=True, decode=False)
    assert status == 0 and out == "(1700000000.000000) can0 080#\n"
    assert "line 2: bad timestamp" in err


# -- python-can's formats ----------------------------------------------------------------------------


def _write(path: Path, messages: list[can.Message]) -> None:
    with can.Logger(str(path)) as writer:
        for msg in messages:
            writer.on_message_received(msg)


def test_csv_frames_longer_than_8_bytes_are_can_fd(tmp_path: Path) -> None:
    path = tmp_path / "fd.csv"
    _write(path, [can.Message(timestamp=1700000000.0, arbitration_id=0x190, is_extended_id=False,
                              data=bytes(range(12)), is_fd=True),
                  can.Message(timestamp=1700000000.1, arbitration_id=0x181, is_extended_id=False,
                              data=bytes(range(8)))])
    status, out, err = dump(source=str(path), log_format=True, decode=False)
    assert status == 0, err
    first, second = out.splitlines()
    assert first.endswith(" 190##0000102030405060708090A0B")
    assert parse_log_line(first).flags & FD and len(parse_log_line(first).data) == 12
    assert second.endswith(" 181#0001020304050607")


def test_asc_timestamps_keep_the_date_of_the_header(tmp_path: Path) -> None:
    path = tmp_path / "bus.asc"
    t0 = 1700000000.25
    _write(path, [can.Message(timestamp=t0 + k, arbitration_id=0x181, is_extended_id=False, data=b"\x01",
                              channel=0) for k in range(3)])
    status, out, err = dump(source=str(path), timestamps="A", decode=False)
    assert status == 0, err
    day = time.strftime("%Y-%m-%d", time.localtime(t0))
    assert out.splitlines()[0].startswith(f" ({day} ")
    status, out, err = dump(source=str(path), json=True, summary="none")
    assert json.loads(out.splitlines()[0])["t"] == pytest.approx(t0, abs=0.001)


# MF4 is left out: python-can reads it only with asammdf, which toecan does not install.
@pytest.mark.parametrize("suffix", [".asc", ".blf", ".trc", ".csv"])
def test_channels_are_named_as_candump_would_whatever_the_source(suffix: str, tmp_path: Path) -> None:
    path = tmp_path / f"bus{suffix}"
    _write(path, [can.Message(timestamp=1700000000.0 + k / 10, arbitration_id=0x181, is_extended_id=False,
                              data=bytes(8), channel=k % 2) for k in range(4)])
    status, out, err = dump(source=str(path), log_format=True, decode=False)
    assert status == 0, err
    names = [line.split()[1] for line in out.splitlines()]
    # python-can's channel 0 is the first interface: can0 (CSV keeps no channel: all can0)
    assert names == (["can0"] * 4 if suffix == ".csv" else ["can0", "can1", "can0", "can1"])


def _asc(tmp_path: Path, n: int = 5) -> Path:
    path = tmp_path / "bus.asc"
    _write(path, [can.Message(timestamp=1700000000.0 + k / 10, arbitration_id=0x181, is_extended_id=False,
                              data=bytes(range(8)), channel=0) for k in range(n)])
    return path


def test_a_truncated_last_asc_line_is_reported_with_its_number(tmp_path: Path) -> None:
    path = _asc(tmp_path)
    lines = path.read_text().splitlines(keepends=True)
    last = max(k for k, line in enumerate(lines) if " d 8 " in line)
    cut = lines[last][:lines[last].index(" d 8 ") + 6]  # "... d 8 0": the rest of the file lost
    path.write_text("".join(lines[:last]) + cut)
    status, out, err = dump(source=str(path), log_format=True, decode=False)
    assert status == 1
    assert len(out.splitlines()) == 4  # the four whole frames, not a 1-byte fifth
    assert f"line {last + 1}" in err and "Traceback" not in err


def test_a_damaged_asc_line_is_reported_and_skipped(tmp_path: Path) -> None:
    path = _asc(tmp_path)
    lines = path.read_text().splitlines(keepends=True)
    k = [i for i, line in enumerate(lines) if " d 8 " in line][2]
    lines[k] = lines[k].replace(" 05 06 07", "")  # 5 data bytes for DLC 8
    lines.insert(k + 1, lines[k].replace(" 01 ", " 0G "))  # not hex
    path.write_text("".join(lines))
    status, out, err = dump(source=str(path), log_format=True, decode=False)
    assert status == 0, err
    assert len(out.splitlines()) == 4
    assert f"line {k + 1}:" in err and f"line {k + 2}:" in err and "Traceback" not in err


def test_a_truncated_trc_is_reported_with_its_line_number(tmp_path: Path) -> None:
    path = tmp_path / "bus.trc"
    _write(path, [can.Message(timestamp=1700000000.0 + k / 10, arbitration_id=0x181, is_extended_id=False,
                              data=bytes(range(8)), channel=0) for k in range(5)])
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    path.write_text("".join(lines[:-1]) + lines[-1][: len(lines[-1]) - 9])  # the last 3 bytes are cut
    status, out, err = dump(source=str(path), log_format=True, decode=False)
    assert status == 1
    assert len(out.splitlines()) == 4
    assert f"line {len(lines)}" in err and "Traceback" not in err


# -- prose -------------------------------------------------------------------------------------------


def test_a_file_without_a_single_frame_is_not_a_can_log(tmp_path: Path) -> None:
    path = tmp_path / "letter.txt"
    path.write_text("Dear customer,\n\nplease find the measurement attached.\n")
    for options in ({}, {"log_format": True}, {"json": True}, {"summary": "only"}):
        status, _, err = dump(source=str(path), **options)
        assert status == 1, options
        assert "not a CAN log" in err
    empty = tmp_path / "empty.log"
    empty.write_text("")
    status, out, err = dump(source=str(empty))
    assert status == 0 and "0 frames" in out  # an idle bus: an empty log is a log


# -- the summary and NMT states ----------------------------------------------------------------------


def _euler(counter: int) -> str:
    return struct.pack("<hhhBB", 0, 0, 0, 3, counter).hex().upper()


def _gap_log(between: list[str]) -> str:
    lines = [f"(1700000000.{k * 10000:06d}) vcan0 181#{_euler(k)}" for k in range(1, 6)]
    lines += [f"(1700000000.{60000 + k * 1000:06d}) vcan0 {field}" for k, field in enumerate(between)]
    lines += [f"(1700000000.{200000 + k * 10000:06d}) vcan0 181#{_euler(25 + k)}" for k in range(3)]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("between", [
    ["000#8001", "000#0101"],  # enter pre-operational, start: node 1
    ["000#0200", "000#0100"],  # stop, start: all nodes
    ["701#7F", "701#05"],  # its heartbeat says pre-operational
    ["701#04"],  # its heartbeat says stopped
    ["000#8101", "701#00"],  # reset node, boot-up
])
def test_no_pdo_is_lost_while_the_nmt_state_forbids_pdos(between: list[str], tmp_path: Path) -> None:
    path = tmp_path / "nmt.log"
    path.write_text(_gap_log(between))
    status, out, err = dump(source=str(path), summary="only")
    assert status == 0, err
    line = next(line for line in out.splitlines() if " 181 " in line)
    assert "counter: no gaps" in line, out
    status, out, _ = dump(source=str(path), summary="none")
    assert "lost" not in out


def test_a_gap_while_operational_is_still_lost(tmp_path: Path) -> None:
    path = tmp_path / "gap.log"
    path.write_text(_gap_log(["701#05", "000#0101"]))  # operational all along
    status, out, _ = dump(source=str(path), summary="only")
    assert status == 0
    assert "counter: 19 lost in 1 gap" in out


def test_python_cans_own_warning_about_a_trc_line_gets_its_line_number(tmp_path: Path) -> None:
    path = tmp_path / "v11.trc"
    path.write_text(";$FILEVERSION=1.1\n;$STARTTIME=45244.925927354816\n;\n"
                    "     1)         0.0  Rx         0181  8  00 01 02 03 04 05 06 07\n"
                    "     2)        10.0  Rx         0181  8  00 01 02\n"
                    "     3)        20.0  Rx         0181  8  00 01 02 03 04 05 06 07\n")
    status, out, err = dump(source=str(path), log_format=True, decode=False)
    assert status == 0, err
    assert [line.split()[2] for line in out.splitlines()] == ["181#0001020304050607"] * 2
    assert "line 5: python-can: TRCReader: Failed to parse message" in err and "skipped" in err


def test_candumps_raw_dlc_view_is_read_too() -> None:
    """candump -8 shows the DLC in braces, {C} for 8 bytes with len8_dlc 12."""
    f = parse_view_line("  can0  123  {C}  00 11 22 33 44 55 66 77")
    assert f.data == bytes.fromhex("0011223344556677") and f.dlc == 12
    assert format_log(f).endswith("123#0011223344556677_C")
    assert parse_view_line("  can0  123  {3}  00 11 22").dlc == 3
    assert parse_view_line("  can0  123  {A}  remote request").dlc == 10
    with pytest.raises(LineError):
        parse_view_line("  can0  123  {C}  00 11 22")
