"""The DBC and the EDS files describe the same frames; `cantools decode` reads a candump log with the DBC."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import canopen
import pytest
from canopen.objectdictionary import ODVariable
from canopen.objectdictionary.datatypes import SIGNED_TYPES

from toecan import protocol as p

SENSOR_IDS = (1, 2, 3, 4)
ALL_NODES = {**p.DEFAULT_NODE_IDS, "Master": p.MASTER_NODE_ID}

# Objects sent as a byte of flags: the DBC splits them into single-bit signals.
BITFIELDS = {
    ("sensor", 0x2002): {
        p.StatusFlag.STATIONARY: "Stationary",
        p.StatusFlag.CALIBRATION_VALID: "CalibrationValid",
        p.StatusFlag.CAPTURE_BUSY: "CaptureBusy",
        p.StatusFlag.IMU_FAULT: "ImuFault",
        p.StatusFlag.SATURATED: "Saturated",
    },
    ("master", 0x2003): {
        p.ValidityFlag.FL: "ValidFL",
        p.ValidityFlag.FR: "ValidFR",
        p.ValidityFlag.RL: "ValidRL",
        p.ValidityFlag.RR: "ValidRR",
        p.ValidityFlag.TOTAL_TOE_FRONT: "ValidTotalToeFront",
        p.ValidityFlag.TOTAL_TOE_REAR: "ValidTotalToeRear",
        p.ValidityFlag.THRUST_ANGLE: "ValidThrustAngle",
        p.ValidityFlag.MEASURING: "Measuring",
    },
}


def _devices() -> list[tuple[str, int, canopen.ObjectDictionary]]:
    return [("sensor", n, p.sensor_od(n)) for n in SENSOR_IDS] + [("master", p.MASTER_NODE_ID, p.master_od())]


def _tpdo_numbers(od: canopen.ObjectDictionary) -> list[int]:
    return [n for n in range(1, 5) if p.StdObject.TPDO1_MAPPING + n - 1 in od]


def _var(od: canopen.ObjectDictionary, index: int, sub: int) -> ODVariable:
    obj = od[index]
    return obj if isinstance(obj, ODVariable) else obj[sub]


@pytest.mark.parametrize("kind, node_id, od", _devices(), ids=lambda v: str(v) if not isinstance(v, canopen.ObjectDictionary) else "")
def test_every_eds_tpdo_is_the_dbc_message_at_its_cob_id(kind: str, node_id: int, od: canopen.ObjectDictionary) -> None:
    db = p.dbc()
    for n in _tpdo_numbers(od):
        cob = p.tpdo_cob_id(od, n)
        message = db.get_message_by_frame_id(cob)
        mapping = p.tpdo_mapping(od, n)
        assert message.length * 8 == sum(bits for *_, bits in mapping), message.name
        signals = iter(message.signals)  # cantools sorts them by start bit: frame order
        offset = 0
        for index, sub, bits in mapping:
            var = _var(od, index, sub)
            flags = BITFIELDS.get((kind, index))
            if flags is not None:
                for flag, name in flags.items():
                    s = next(signals)
                    assert (s.name, s.start, s.length, s.is_signed) == (name, offset + flag.bit_length() - 1, 1, False)
                    assert (s.scale, s.offset) == (1, 0)
            else:
                s = next(signals)
                where = f"{message.name}.{s.name} vs 0x{index:04X} sub{sub}"
                assert (s.start, s.length) == (offset, bits), where
                assert s.byte_order == "little_endian", where
                assert s.is_signed == (var.data_type in SIGNED_TYPES), where
                assert s.scale == var.factor and s.offset == 0, where
                assert (s.unit or "") == (var.unit or ""), where
                # the DBC range lies within the EDS limits (the DBC leaves out "not available")
                if var.min is not None:
                    assert s.minimum >= var.min * var.factor and s.maximum <= var.max * var.factor, where
            offset += bits
        assert next(signals, None) is None, f"{message.name} has signals beyond the EDS mapping"


def test_every_dbc_pdo_message_is_an_eds_tpdo() -> None:
    eds_pdos = {p.tpdo_cob_id(od, n) for _, _, od in _devices() for n in _tpdo_numbers(od)}
    dbc_pdos = {m.frame_id for m in p.dbc().messages if str(p.classify_cob_id(m.frame_id)[0]).endswith(("PDO1", "PDO2", "PDO3", "PDO4"))}
    assert dbc_pdos == eds_pdos
    assert len(eds_pdos) == 12


def test_pdo_message_names_and_transmitters_name_the_wheel() -> None:
    db = p.dbc()
    for wheel, node in p.DEFAULT_NODE_IDS.items():
        assert db.get_message_by_frame_id(0x180 + node).name == f"{wheel}_Euler"
        assert db.get_message_by_frame_id(0x280 + node).name == f"{wheel}_Accel"
        assert db.get_message_by_frame_id(0x180 + node).senders == [wheel]
    assert [db.get_message_by_frame_id(c).name for c in (0x190, 0x290, 0x390, 0x490)] == [
        "Master_Toe", "Master_Camber", "Master_Totals", "Master_Steering"]


@pytest.mark.parametrize("who, node", ALL_NODES.items())
def test_service_messages_exist_for_every_node(who: str, node: int) -> None:
    db = p.dbc()
    heartbeat = db.get_message_by_frame_id(0x700 + node)
    assert heartbeat.name == f"{who}_Heartbeat" and heartbeat.length == 1
    state = heartbeat.get_signal_by_name("State")
    assert {int(k): str(v) for k, v in state.choices.items()} == {int(s): s.label for s in p.NmtState}
    emcy = db.get_message_by_frame_id(0x80 + node)
    assert emcy.name == f"{who}_EMCY" and emcy.length == 8
    assert [(s.name, s.start, s.length) for s in emcy.signals] == [
        ("ErrorCode", 0, 16), ("ErrorRegister", 16, 8), *[(f"Manufacturer{i}", 24 + 8 * i, 8) for i in range(5)]]
    codes = emcy.get_signal_by_name("ErrorCode").choices
    assert {int(k): str(v) for k, v in codes.items()} == p.EMCY_CODE_TEXT
    for cob, kind in ((0x600 + node, "Request"), (0x580 + node, "Response")):
        sdo = db.get_message_by_frame_id(cob)
        assert sdo.name == f"{who}_SDO_{kind}"
        assert [(s.name, s.start, s.length) for s in sdo.signals] == [("Command", 0, 8), ("Index", 8, 16), ("SubIndex", 24, 8), ("Data", 32, 32)]


def test_nmt_and_sync_messages() -> None:
    db = p.dbc()
    nmt = db.get_message_by_frame_id(0x000)
    assert nmt.length == 2
    command = nmt.get_signal_by_name("Command")
    assert {int(k) for k in command.choices} == {int(c) for c in p.NmtCommand}
    assert str(nmt.get_signal_by_name("NodeId").choices[0]) == "all nodes"
    sync = db.get_message_by_frame_id(0x080)
    assert sync.name == "SYNC" and sync.length == 0 and sync.signals == []


def test_master_results_mark_not_available() -> None:
    db = p.dbc()
    for cob in (0x190, 0x290, 0x390, 0x490):
        for s in db.get_message_by_frame_id(cob).signals:
            if s.length == 16:
                assert {int(k): str(v) for k, v in s.choices.items()} == {p.NOT_AVAILABLE: "not available"}, s.name


def test_dbc_scale_is_exactly_180_over_32768() -> None:
    db = p.dbc()
    yaw = db.get_message_by_name("RR_Euler").get_signal_by_name("Yaw")
    assert yaw.scale == 180 / 32768
    ax = db.get_message_by_name("RR_Accel").get_signal_by_name("AccelZ")
    assert ax.scale == 16 / 32768
    for raw in range(-32768, 32768, 7):
        assert yaw.conversion.raw_to_scaled(raw) == raw * 180 / 32768
        assert ax.conversion.raw_to_scaled(raw) == raw * 16 / 32768
    # the EDS carries the same number
    assert p.sensor_od(4)[0x2000][1].factor == yaw.scale


def test_dbc_loads_strictly_and_signals_do_not_overlap() -> None:
    import cantools

    db = cantools.database.load_file(str(p.data_path(p.DBC_FILE)), strict=True)
    for m in db.messages:
        used = 0
        for s in m.signals:
            bits = ((1 << s.length) - 1) << s.start
            assert not used & bits, f"{m.name}.{s.name} overlaps"
            used |= bits
        assert m.comment, f"{m.name} has no comment"
    assert {n.name for n in db.nodes} == {"FL", "FR", "RL", "RR", "Master"}


# ------------------------------------------------------------------ the real cantools CLI
# Hand-made candump -L log and the physical values expected (hand-computed from the raw bytes).
LOG = """\
(1700000000.000000) vcan0 701#00
(1700000000.001000) vcan0 000#0100
(1700000000.010000) vcan0 080#
(1700000000.010200) vcan0 181#004000C001800305
(1700000000.010400) vcan0 282#FFFF00000008080A
(1700000000.010600) vcan0 190#00802C01D4FEE803
(1700000000.010800) vcan0 290#0CFEF4010000FFFF
(1700000000.011000) vcan0 390#E8031800F6FF8F07
(1700000000.011200) vcan0 084#00500108000000FF
(1700000000.011400) vcan0 710#05
(1700000000.011600) vcan0 603#4000210300000000
(1700000000.011800) vcan0 583#800021030000020608
"""
EXPECTED = {
    "FL_Heartbeat": {"State": "boot-up", "Reserved": "0"},
    "NMT_Command": {"Command": "start", "NodeId": "all nodes"},
    "SYNC": {},
    # 0x4000 = 16384 -> 90, 0xC000 -> -90, 0x8001 = -32767 -> -179.9945068359375; status 0x03; counter 5
    "FL_Euler": {"Yaw": 90.0, "Pitch": -90.0, "Roll": -32767 * 180 / 32768, "Stationary": 1, "CalibrationValid": 1,
                 "CaptureBusy": 0, "ImuFault": 0, "Saturated": 0, "Counter": 5},
    # x = -1 LSB, z = 0x0800 = 2048 -> 1 g; status 0x08 = IMU fault; counter 10
    "FR_Accel": {"AccelX": -16 / 32768, "AccelY": 0.0, "AccelZ": 1.0, "Stationary": 0, "ImuFault": 1, "Counter": 10},
    # 0x8000 not available, 0x012C = 300 -> 0.3, 0xFED4 = -300 -> -0.3, 0x03E8 = 1000 -> 1.0
    "Master_Toe": {"ToeFL": "not available", "ToeFR": 0.3, "ToeRL": -0.3, "ToeRR": 1.0},
    # 0xFE0C = -500, 0x01F4 = 500, 0, 0xFFFF = -1
    "Master_Camber": {"CamberFL": -0.5, "CamberFR": 0.5, "CamberRL": 0.0, "CamberRR": -0.001},
    # validity 0x8F: wheels valid, totals not, measuring; counter 7
    "Master_Totals": {"TotalToeFront": 1.0, "TotalToeRear": 0.024, "ThrustAngle": -0.01, "ValidFL": 1, "ValidRR": 1,
                      "ValidTotalToeFront": 0, "ValidThrustAngle": 0, "Measuring": 1, "ResultCounter": 7},
    "RR_EMCY": {"ErrorCode": "device hardware: IMU fault", "ErrorRegister": 1, "Manufacturer0": 8, "Manufacturer4": 255},
    "Master_Heartbeat": {"State": "operational"},
    "RL_SDO_Request": {"Command": "upload initiate", "Index": 0x2100, "SubIndex": 3},
}


def _parse_values(text: str) -> dict[str, str]:
    values = {}
    for part in re.split(r", (?=\w+: )", text):
        if part:
            name, _, value = part.partition(": ")
            values[name] = value
    return values


def test_cantools_decode_cli_gives_physical_values(tmp_path: Path) -> None:
    cantools_bin = Path(sys.executable).with_name("cantools")
    assert cantools_bin.exists(), f"cantools CLI not found beside {sys.executable}"
    result = subprocess.run([str(cantools_bin), "decode", "--single-line", str(p.data_path(p.DBC_FILE))],
                            input=LOG, capture_output=True, text=True, timeout=60, check=True)
    lines = result.stdout.splitlines()
    assert len(lines) == len(LOG.splitlines())
    decoded: dict[str, dict[str, str]] = {}
    for line in lines:
        m = re.fullmatch(r"\(\d+\.\d+\) vcan0 [0-9A-F]+#[0-9A-F]* :: (\w+)\((.*)\)", line)
        if m:
            decoded[m.group(1)] = _parse_values(m.group(2))
    # the SDO abort response has 9 data bytes in the log on purpose: cantools reports it, does not crash
    assert "583#800021030000020608 :: " in lines[-1] and "RL_SDO_Response(" not in lines[-1]
    assert set(decoded) == set(EXPECTED)
    for message, expected in EXPECTED.items():
        for signal, value in expected.items():
            got = decoded[message][signal]
            if isinstance(value, float):
                number, _, unit = got.partition(" ")
                assert float(number) == value, (message, signal, got)
                assert unit == ("g" if signal.startswith("Accel") else "deg"), (message, signal, got)
            else:
                assert got == str(value), (message, signal, got)
