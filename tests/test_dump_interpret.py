"""The CANopen meaning of frames: one service at a time, expected texts by hand."""

from __future__ import annotations

import datetime
import struct

import pytest

from toecan import protocol
from toecan.dump.candump import EXTENDED, REMOTE
from toecan.dump.decoder import DbcDecoder
from toecan.dump.interpret import Interpreter, NodeNames
from toecan.dump.summary import Summary


@pytest.fixture(scope="module")
def dbc() -> DbcDecoder:
    return DbcDecoder(protocol.dbc().messages)


@pytest.fixture
def interp(dbc: DbcDecoder) -> Interpreter:
    return Interpreter(dbc, Summary())


def text(interp: Interpreter, can_id: int, data: bytes, ts: str | None = "100.000000", flags: int = 0) -> str:
    return interp.meaning(can_id, flags).text(data, ts)


def test_nmt_commands(interp: Interpreter) -> None:
    assert text(interp, 0x000, b"\x01\x01") == "NMT start FL"
    assert text(interp, 0x000, b"\x02\x10") == "NMT stop master"
    assert text(interp, 0x000, b"\x80\x05") == "NMT enter pre operational node 5"
    assert text(interp, 0x000, b"\x81\x00") == "NMT reset node all nodes"
    assert text(interp, 0x000, b"\x82\x04") == "NMT reset communication RR"
    assert text(interp, 0x000, b"\x55\x01") == "NMT unknown command 0x55 FL"
    assert text(interp, 0x000, b"\x01") == "NMT malformed (1 bytes, expected 2)"


def test_sync(interp: Interpreter) -> None:
    assert text(interp, 0x080, b"") == "SYNC"
    assert text(interp, 0x080, b"\x07") == "SYNC counter=7"
    assert interp.summary.sync_count == 2


def test_heartbeat_bootup_and_guarding(interp: Interpreter) -> None:
    assert text(interp, 0x701, b"\x00") == "boot-up FL"
    assert text(interp, 0x701, b"\x7f") == "heartbeat FL pre-operational"
    assert text(interp, 0x702, b"\x05") == "heartbeat FR operational"
    assert text(interp, 0x705, b"\x04") == "heartbeat node 5 stopped"
    assert text(interp, 0x705, b"\x85") == "heartbeat node 5 operational (reserved bit 7 set)"
    assert text(interp, 0x706, b"\x11") == "heartbeat node 6 state 0x11"
    assert text(interp, 0x701, b"", flags=REMOTE) == "node guarding request FL"
    assert text(interp, 0x701, b"\x05\x00") == "heartbeat FL malformed (2 bytes, expected 1)"
    assert interp.summary.nodes[1].state == "pre-operational"
    assert interp.summary.nodes[1].bootups == 1


def test_emcy(interp: Interpreter) -> None:
    data = struct.pack("<HB5B", 0x8130, 0x11, 1, 0, 0, 0, 0)
    assert text(interp, 0x090, data) == ("EMCY master 0x8130 heartbeat or life guard error [communication], "
                                         "register 0x11 (generic, communication), manufacturer 01 00 00 00 00")
    assert text(interp, 0x083, struct.pack("<HB5x", 0x0000, 0)) == \
        "EMCY RL 0x0000 error reset or no error, register 0x00"
    assert text(interp, 0x085, struct.pack("<HB5x", 0x4210, 0x09)) == \
        "EMCY node 5 0x4210 device temperature, register 0x09 (generic, temperature)"
    assert text(interp, 0x081, b"\x00") == "EMCY FL malformed (1 bytes, expected 8)"
    assert interp.summary.nodes[0x10].emcy_count == 1


def test_time_of_day(interp: Interpreter) -> None:
    days = (datetime.date(2024, 5, 1) - datetime.date(1984, 1, 1)).days  # CiA 301 epoch
    ms = ((12 * 60 + 34) * 60 + 56) * 1000 + 789
    assert text(interp, 0x100, struct.pack("<IH", ms, days)) == "TIME 2024-05-01 12:34:56.789"
    assert text(interp, 0x100, b"\x00") == "TIME malformed (1 bytes, expected 6)"


def test_pdos_through_the_dbc_with_counter_gaps(interp: Interpreter) -> None:
    yaw = struct.pack("<hhhBB", 42, -22, -87, 0x03, 1)
    assert text(interp, 0x181, yaw) == ("TPDO1 FL Euler: Yaw=0.2307 deg Pitch=-0.1208 deg Roll=-0.4779 deg "
                                        "[Stationary CalibrationValid] Counter=1")
    assert text(interp, 0x181, struct.pack("<hhhBB", 0, 0, 0, 0, 2)).endswith("Counter=2")
    assert text(interp, 0x181, struct.pack("<hhhBB", 0, 0, 0, 0, 5)).endswith("Counter=5 [counter 2\u21925: 2 lost]")
    assert text(interp, 0x181, struct.pack("<hhhBB", 0, 0, 0, 0, 5)).endswith("[counter repeated]")
    stats = interp.summary.nodes[1].pdos[0x181]
    assert (stats.count, stats.lost, stats.gaps, stats.duplicates) == (4, 2, 1, 1)
    toe = struct.pack("<hhhh", 50, -50, 1234, -32768)
    assert text(interp, 0x190, toe) == "TPDO1 master Toe: ToeFL=0.050 deg ToeFR=-0.050 deg ToeRL=1.234 deg ToeRR=not available"
    assert text(interp, 0x185, b"\x01\x02") == "TPDO1 node 5 (not in the DBC) 2 bytes"
    assert text(interp, 0x201, b"\x01") == "RPDO1 FL (not in the DBC) 1 bytes"


def test_sdo_with_object_names_from_the_eds(interp: Interpreter) -> None:
    assert text(interp, 0x601, bytes.fromhex("4000200100000000"), "1.000000") == \
        'SDO req FL upload 2000:01 "Euler angles.Yaw"'
    assert text(interp, 0x581, bytes.fromhex("4B002001A1000000"), "1.001000") == \
        'SDO rsp FL upload 2000:01 "Euler angles.Yaw" = 0.884399 deg (raw 161) (1.0 ms)'
    assert text(interp, 0x581, bytes.fromhex("8000220122000008"), "1.002000").startswith(
        'SDO rsp FL abort 2200:01 "Calibration result.Housing z-axis x" 0x08000022 data cannot be transferred')
    assert interp.summary.nodes[1].abort_count == 1
    # the master's own dictionary for node 0x10
    master = text(interp, 0x610, bytes.fromhex("4000200100000000"))
    assert master.startswith('SDO req master upload 2000:01 "') and "Toe" in master


def test_other_ids(interp: Interpreter, dbc: DbcDecoder) -> None:
    assert text(interp, 0x7E5, b"\x04\x01") == "LSS_RX 04 01"
    assert text(interp, 0x7FF, b"\x00") == ""
    assert text(interp, 0x12345, b"\x00", flags=EXTENDED) == ""
    assert interp.summary.unknown_ids == {0x7FF: 1, 0x12345: 1}
    assert text(interp, 0x123, b"", flags=REMOTE) == "UNKNOWN remote request"


def test_without_canopen_only_the_dbc_speaks(dbc: DbcDecoder) -> None:
    interp = Interpreter(dbc, Summary(), canopen=False)
    assert text(interp, 0x701, b"\x05") == "FL_Heartbeat: State=operational Reserved=0"
    assert text(interp, 0x181, struct.pack("<hhhBB", 0, 0, 0, 0, 9)).startswith("FL_Euler: Yaw=0.0000 deg")


def test_node_names_can_be_changed(dbc: DbcDecoder) -> None:
    interp = Interpreter(dbc, Summary(), node_names=NodeNames({5: "lift", 1: "front-left"}))
    assert text(interp, 0x705, b"\x05") == "heartbeat lift operational"
    assert text(interp, 0x000, b"\x01\x00") == "NMT start all nodes"
    assert text(interp, 0x000, b"\x01\x02") == "NMT start node 2"


def test_describe_gives_fields_for_json(interp: Interpreter) -> None:
    m = interp.meaning(0x181, 0)
    shown, fields = m.describe(struct.pack("<hhhBB", 16384, 0, 0, 1, 7), "1.0")
    assert shown.startswith("TPDO1 FL Euler: Yaw=90.0000 deg")
    assert fields["message"] == "FL_Euler"
    assert fields["signals"]["Yaw"] == pytest.approx(90.0)
    assert fields["signals"]["Counter"] == 7
    assert fields["units"]["Yaw"] == "deg"
    _, hb = interp.meaning(0x701, 0).describe(b"\x05", "1.0")
    assert hb == {"state": "operational", "state_code": 5, "reserved": 0}
