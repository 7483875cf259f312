"""candump's line formats: expected strings written by hand from can-utils' lib.c/candump.c."""

from __future__ import annotations

import time

import pytest

from toecan.dump.candump import (
    BRS,
    ERROR,
    ESI,
    EXTENDED,
    FD,
    REMOTE,
    Frame,
    LineError,
    fast_log_line,
    format_log,
    format_view,
    is_log_form,
    log_fields,
    micros_to_ts,
    parse_line,
    parse_log_line,
    parse_view_line,
    ts_micros,
    view_timestamp,
)


def frame(can_id: int, data: bytes = b"", flags: int = 0, dlc: int | None = None, ts: str | None = "1.000000",
          channel: str = "vcan0") -> Frame:
    return Frame(ts, channel, can_id, flags, data, len(data) if dlc is None else dlc)


# -- the log form ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ("(1436509052.249713) vcan0 044#2A366C2BBA",
         Frame("1436509052.249713", "vcan0", 0x044, 0, bytes.fromhex("2A366C2BBA"), 5)),
        ("(0000000001.000000) can1 080#", Frame("0000000001.000000", "can1", 0x080, 0, b"", 0)),
        ("(1.500000) vcan0 1ABCDEF0#DEADBEEF",
         Frame("1.500000", "vcan0", 0x1ABCDEF0, EXTENDED, bytes.fromhex("DEADBEEF"), 4)),
        ("(1.000000) vcan0 123#R", Frame("1.000000", "vcan0", 0x123, REMOTE, b"", 0)),
        ("(1.000000) vcan0 123#R3", Frame("1.000000", "vcan0", 0x123, REMOTE, b"", 3)),
        ("(1.000000) vcan0 123##1" + "11" * 12,
         Frame("1.000000", "vcan0", 0x123, FD | BRS, b"\x11" * 12, 12)),
        ("(1.000000) vcan0 123##3", Frame("1.000000", "vcan0", 0x123, FD | BRS | ESI, b"", 0)),
        # an error frame: the SocketCAN error flag 0x20000000 in an 8-digit id
        ("(1.000000) vcan0 20000004#0004000000000000",
         Frame("1.000000", "vcan0", 0x4, EXTENDED | ERROR, bytes.fromhex("0004000000000000"), 8)),
        # newer can-utils append the direction
        ("(1.000000) vcan0 123#11 T", Frame("1.000000", "vcan0", 0x123, 0, b"\x11", 1)),
        ("(1.000000) vcan0 123#aabb", Frame("1.000000", "vcan0", 0x123, 0, b"\xaa\xbb", 2)),
        ("(1.000000) vcan0 123#11.22.33", Frame("1.000000", "vcan0", 0x123, 0, b"\x11\x22\x33", 3)),
    ],
)
def test_parse_log_line(line: str, expected: Frame) -> None:
    assert parse_log_line(line + "\n") == expected
    assert parse_line(line) == expected
    assert is_log_form(line)


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("(1.000000) vcan0 123#ZZ", "bad hex data 'ZZ'"),
        ("(1.000000) vcan0 123#11ZZ33", "bad hex data 'ZZ'"),
        ("(1.000000) vcan0 123#112", "odd number of hex digits"),
        ("(1.000000) vcan0 12#11", "bad CAN id '12'"),
        ("(1.000000) vcan0 800#11", "exceeds 11 bits"),
        ("(1.000000) vcan0 12G#11", "bad CAN id '12G'"),
        ("(1.000000) vcan0 40000000#11", "exceeds 29 bits"),
        ("(1.000000) vcan0 123#112233445566778899", "9 data bytes in a classic CAN frame"),
        ("(1.000000) vcan0 123##1" + "00" * 65, "65 data bytes in a CAN FD frame"),
        ("(1.000000) vcan0 123##X11", "bad CAN FD flags"),
        ("(1.000000) vcan0 123#R9", "bad remote frame length"),
        ("(1,000000) vcan0 123#11", "bad timestamp '1,000000'"),
        ("(1e5) vcan0 123#11", "bad timestamp '1e5'"),
        ("(15) vcan0 123#11", "bad timestamp '15'"),
        ("1.000000 vcan0 123#11", "bad timestamp"),
        ("(1.000000) vcan0 12311", "no '#' in frame '12311'"),
        ("(1.000000) vcan0 123#11 X", "not a candump -L line"),
        ("(1.000000) vcän0 123#11", "non-ASCII"),
    ],
)
def test_parse_log_line_says_what_is_wrong(line: str, message: str) -> None:
    with pytest.raises(LineError, match=message.replace("(", r"\(")):
        parse_log_line(line)
    assert log_fields(line) is None


def test_fast_path_agrees_with_the_full_parser() -> None:
    line = "(1700000000.028222) vcan0 181#2A00EAFFA9FF0345\n"
    assert fast_log_line(line) == parse_log_line(line)
    assert log_fields(line) == tuple(parse_log_line(line))
    assert log_fields("(1.000000) vcan0 181#R\n") is None  # remote frames take the full parser
    assert log_fields("(1.000000) vcan0 181##100\n") is None


@pytest.mark.parametrize(
    "line",
    [
        "(1436509052.249713) vcan0 044#2A366C2BBA",
        "(0000000001.000000) can1 080#",
        "(1436509052.000001) vcan0 1ABCDEF0#DEADBEEF",
        "(1436509052.000001) vcan0 00000123#11",  # a 29-bit id below 0x800 keeps its 8 digits
        "(1436509052.000001) vcan0 123#R",
        "(1436509052.000001) vcan0 123#R3",
        "(1436509052.000001) vcan0 123##100112233445566778899AABB",
        "(1436509052.000001) vcan0 123##5112233",  # CANFD_FDF as Linux >= 5.14 reports it
        "(1436509052.000001) vcan0 20000004#0004000000000000",
    ],
)
def test_format_log_round_trips_candump_lines(line: str) -> None:
    assert format_log(parse_log_line(line)) == line


def test_format_log_pads_the_timestamp_like_candump() -> None:
    assert format_log(frame(0x123, b"\x11", ts="1.5")) == "(0000000001.500000) vcan0 123#11"
    assert format_log(frame(0x123, b"\x11", ts=None)) == "(0000000000.000000) vcan0 123#11"


# -- the default view ---------------------------------------------------------------------------------


def test_format_view_matches_candump() -> None:
    assert format_view(frame(0x181, bytes.fromhex("0011223344556677"))) == "181   [8]  00 11 22 33 44 55 66 77"
    assert format_view(frame(0x123, b"\x11\x22\x33")) == "123   [3]  11 22 33"
    assert format_view(frame(0x080)) == "080   [0] "
    assert format_view(frame(0x123, flags=REMOTE, dlc=3)) == "123   [3]  remote request"
    assert format_view(frame(0x1ABCDEF0, b"\xde\xad", EXTENDED)) == "1ABCDEF0   [2]  DE AD"
    assert format_view(frame(0x123, b"\x11"), indent_sff=True) == "     123   [1]  11"
    assert format_view(frame(0x123, b"\x11" * 12, FD)) == "123  [12]  " + " ".join(["11"] * 12)
    # error frame: "ERRORFRAME" right-aligned in 3*(8-len)+13 columns
    assert format_view(frame(0x4, bytes(8), EXTENDED | ERROR)) == \
        "20000004   [8]  00 00 00 00 00 00 00 00   ERRORFRAME"
    # -a: the quote right-aligned in 3*(8-len)+4 columns, non-printables as '.'
    assert format_view(frame(0x123, b"12\x01"), ascii=True) == "123   [3]  31 32 01" + " " * 18 + "'12.'"
    assert format_view(frame(0x123, b"ABCDEFGH"), ascii=True) == \
        "123   [8]  41 42 43 44 45 46 47 48   'ABCDEFGH'"


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ("  vcan0  123   [3]  11 22 33", Frame(None, "vcan0", 0x123, 0, b"\x11\x22\x33", 3)),
        (" (1436509052.249713)  vcan0  123   [3]  11 22 33",
         Frame("1436509052.249713", "vcan0", 0x123, 0, b"\x11\x22\x33", 3)),
        (" (000.000100)  vcan0  123   [1]  11", Frame("000.000100", "vcan0", 0x123, 0, b"\x11", 1)),
        ("  vcan0  123   [3]  31 32 01                  '12.'", Frame(None, "vcan0", 0x123, 0, b"12\x01", 3)),
        ("  vcan0  RX - -  123   [1]  11", Frame(None, "vcan0", 0x123, 0, b"\x11", 1)),
        ("  vcan0  123   [3]  remote request", Frame(None, "vcan0", 0x123, REMOTE, b"", 3)),
        ("  vcan0  1ABCDEF0   [2]  DE AD", Frame(None, "vcan0", 0x1ABCDEF0, EXTENDED, b"\xde\xad", 2)),
        ("  vcan0  123  [12]  " + " ".join(["11"] * 12), Frame(None, "vcan0", 0x123, FD, b"\x11" * 12, 12)),
        ("  vcan0  20000004   [8]  00 00 00 00 00 00 00 00   ERRORFRAME",
         Frame(None, "vcan0", 0x4, EXTENDED | ERROR, bytes(8), 8)),
        ("  vcan0  080   [0] ", Frame(None, "vcan0", 0x080, 0, b"", 0)),
        # a toecan dump line: the meaning after the payload is ignored
        ("  vcan0  701   [1]  05  :: heartbeat FL operational", Frame(None, "vcan0", 0x701, 0, b"\x05", 1)),
    ],
)
def test_parse_view_line(line: str, expected: Frame) -> None:
    assert parse_view_line(line + "\n") == expected
    assert parse_line(line) == expected
    assert not is_log_form(line)


def test_parse_view_line_with_date_timestamp(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TZ", "UTC")
    time.tzset()
    try:
        got = parse_view_line(" (2015-07-10 08:17:32.249713)  vcan0  123   [1]  11")
    finally:
        monkeypatch.delenv("TZ")
        time.tzset()
    assert got.ts == "1436516252.249713"  # 2015-07-10 08:17:32 UTC
    assert got.data == b"\x11"


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("  vcan0  123   [3]  11 22", "2 data bytes for length 3"),
        ("  vcan0  123   [2]  11 22 33", "more data bytes than length 2"),
        ("  vcan0  123   [3]  11 ZZ 33", "bad hex data 'ZZ'"),
        ("  vcan0  123   [9]  11", "bad length field"),
        ("  vcan0  123   3  11", "bad length field"),
        ("  vcan0  12345   [1]  11", "bad CAN id"),
        ("vcan0", "not a candump line"),
        ("   ", "empty line"),
    ],
)
def test_parse_view_line_says_what_is_wrong(line: str, message: str) -> None:
    with pytest.raises(LineError, match=message):
        parse_view_line(line)


# -- timestamps ----------------------------------------------------------------------------------------


def test_timestamps_are_exact_microseconds() -> None:
    assert ts_micros("1436509052.249713") == 1436509052_249713
    assert ts_micros("1.5") == 1_500_000
    assert ts_micros("000.000100") == 100
    assert micros_to_ts(1436509052_000001) == "1436509052.000001"


def test_view_timestamps_like_candump_t() -> None:
    us = 1436509052_249713
    assert view_timestamp("a", us, None) == "(1436509052.249713) "
    assert view_timestamp("a", 1_500_000, None) == "(0000000001.500000) "
    assert view_timestamp("z", us, us - 1_000_001) == "(001.000001) "
    assert view_timestamp("d", us, us) == "(000.000000) "
    assert view_timestamp("d", us, us + 5) == "(000.000000) "  # never negative, as candump
