"""The EDS files against the v1 contract (README "Protocol (v1)"), and toecan.protocol against the files."""

from __future__ import annotations

import configparser
import logging
import random
import re
import struct
import time
from pathlib import Path

import canopen
import pytest
from canopen.objectdictionary import ODArray, ODRecord, ODVariable
from canopen.objectdictionary.datatypes import (
    INTEGER16,
    INTEGER32,
    REAL32,
    UNSIGNED8,
    UNSIGNED16,
    UNSIGNED32,
    VISIBLE_STRING,
)

import toecan
from toecan import protocol as p

SENSOR_IDS = (1, 2, 3, 4)
EDS_FILES = (p.SENSOR_EDS, p.SENSOR_SIM_EDS, p.MASTER_EDS)

# ------------------------------------------------------------------ the contract, as README "Protocol (v1)" states it
# (index, sub, data type, access, PDO-mappable, default, factor, unit); default/factor/unit None = not checked.
E = 180 / 32768
A = 16 / 32768
SENSOR_CONTRACT = [
    (0x1000, 0, UNSIGNED32, "ro", False, 0, None, None),
    (0x1001, 0, UNSIGNED8, "ro", True, 0, None, None),
    (0x1003, 0, UNSIGNED8, "rw", False, 0, None, None),
    *[(0x1003, i, UNSIGNED32, "ro", False, 0, None, None) for i in range(1, 9)],
    (0x1005, 0, UNSIGNED32, "rw", False, 0x80, None, None),
    (0x1008, 0, VISIBLE_STRING, "const", False, "toecan wheel sensor", None, None),
    (0x1009, 0, VISIBLE_STRING, "const", False, None, None, None),
    (0x100A, 0, VISIBLE_STRING, "const", False, toecan.__version__, None, None),
    (0x1010, 1, UNSIGNED32, "rw", False, 1, None, None),  # reads 1: stores on command
    (0x1011, 1, UNSIGNED32, "rw", False, 1, None, None),
    (0x1014, 0, UNSIGNED32, "const", False, "emcy", None, None),
    (0x1017, 0, UNSIGNED16, "rw", False, 100, None, "ms"),
    (0x1018, 1, UNSIGNED32, "ro", False, 0, None, None),  # vendor id 0: none is ours
    (0x1018, 2, UNSIGNED32, "ro", False, 1, None, None),
    (0x1018, 3, UNSIGNED32, "ro", False, 0x00010000, None, None),
    (0x1018, 4, UNSIGNED32, "ro", False, None, None, None),
    (0x1200, 1, UNSIGNED32, "ro", False, "sdo_rx", None, None),
    (0x1200, 2, UNSIGNED32, "ro", False, "sdo_tx", None, None),
    (0x1800, 1, UNSIGNED32, "rw", False, "tpdo1", None, None),
    (0x1800, 2, UNSIGNED8, "rw", False, 1, None, None),  # every SYNC
    (0x1800, 3, UNSIGNED16, "rw", False, 0, None, None),
    (0x1800, 5, UNSIGNED16, "rw", False, 0, None, "ms"),
    (0x1801, 1, UNSIGNED32, "rw", False, "tpdo2", None, None),
    (0x1801, 2, UNSIGNED8, "rw", False, 1, None, None),
    (0x1A00, 0, UNSIGNED8, "ro", False, 5, None, None),
    (0x1A01, 0, UNSIGNED8, "ro", False, 5, None, None),
    *[(0x2000, i, INTEGER16, "ro", True, 0, E, "deg") for i in (1, 2, 3)],
    *[(0x2001, i, INTEGER16, "ro", True, 0, A, "g") for i in (1, 2, 3)],
    (0x2002, 0, UNSIGNED8, "ro", True, 0, None, None),
    (0x2003, 0, UNSIGNED8, "ro", True, 0, None, None),
    (0x2100, 1, UNSIGNED8, "rw", False, 0, None, None),
    (0x2100, 2, UNSIGNED8, "ro", False, 0, None, None),
    (0x2100, 3, UNSIGNED8, "ro", False, 0, None, None),
    (0x2100, 4, UNSIGNED16, "rw", False, 200, None, None),
    (0x2100, 5, UNSIGNED16, "rw", False, 200, 0.001, "deg"),
    *[
        entry
        for pose in range(8)
        for entry in (
            (0x2110 + pose, 1, INTEGER32, "ro", False, 0, 1e-4, "deg"),
            (0x2110 + pose, 2, INTEGER32, "ro", False, 0, 1e-4, "deg"),
            (0x2110 + pose, 3, INTEGER32, "ro", False, 0, 1e-4, "deg"),
            (0x2110 + pose, 4, UNSIGNED32, "ro", False, 0, 1e-4, "deg"),
            (0x2110 + pose, 5, UNSIGNED16, "ro", False, 0, None, None),
        )
    ],
    *[(0x2200, i, REAL32, "rw", False, None, None, None) for i in range(1, 7)],
    (0x2200, 7, REAL32, "rw", False, None, None, "deg"),
    (0x2200, 8, UNSIGNED8, "rw", False, 0, None, None),
]
# Every TPDO mapping of the contract: (index, sub, bits) in frame order.
SENSOR_TPDO1 = [(0x2000, 1, 16), (0x2000, 2, 16), (0x2000, 3, 16), (0x2002, 0, 8), (0x2003, 0, 8)]
SENSOR_TPDO2 = [(0x2001, 1, 16), (0x2001, 2, 16), (0x2001, 3, 16), (0x2002, 0, 8), (0x2003, 0, 8)]

R = 0.001
MASTER_CONTRACT = [
    (0x1000, 0, UNSIGNED32, "ro", False, 0, None, None),
    (0x1001, 0, UNSIGNED8, "ro", True, 0, None, None),
    (0x1003, 0, UNSIGNED8, "rw", False, 0, None, None),
    (0x1005, 0, UNSIGNED32, "rw", False, 0x40000080, None, None),  # SYNC producer
    (0x1006, 0, UNSIGNED32, "rw", False, 10000, None, "us"),  # 100 Hz
    *[(0x1016, n, UNSIGNED32, "rw", False, n << 16 | 300, None, None) for n in (1, 2, 3, 4)],
    (0x1017, 0, UNSIGNED16, "rw", False, 100, None, "ms"),
    (0x1018, 1, UNSIGNED32, "ro", False, 0, None, None),
    (0x1018, 2, UNSIGNED32, "ro", False, 0x10, None, None),
    (0x1200, 1, UNSIGNED32, "ro", False, "sdo_rx", None, None),
    (0x1200, 2, UNSIGNED32, "ro", False, "sdo_tx", None, None),
    (0x1800, 1, UNSIGNED32, "rw", False, "tpdo1", None, None),
    (0x1801, 1, UNSIGNED32, "rw", False, "tpdo2", None, None),
    (0x1802, 1, UNSIGNED32, "rw", False, "tpdo3", None, None),
    *[(0x1800 + n, 2, UNSIGNED8, "rw", False, 10, None, None) for n in range(3)],  # every 10th SYNC
    *[(0x2000, i, INTEGER16, "ro", True, p.NOT_AVAILABLE, R, "deg") for i in (1, 2, 3, 4)],
    *[(0x2001, i, INTEGER16, "ro", True, p.NOT_AVAILABLE, R, "deg") for i in (1, 2, 3, 4)],
    *[(0x2002, i, INTEGER16, "ro", True, p.NOT_AVAILABLE, R, "deg") for i in (1, 2, 3)],
    (0x2003, 0, UNSIGNED8, "ro", True, 0, None, None),
    (0x2004, 0, UNSIGNED8, "ro", True, 0, None, None),
    *[(0x2010, i, INTEGER16, "ro", True, p.NOT_AVAILABLE, R, "deg") for i in range(1, 12)],
    *[(0x2011, i, INTEGER16, "ro", True, p.NOT_AVAILABLE, R, "deg") for i in (1, 2)],
    (0x3006, 0, UNSIGNED8, "const", False, 0x13, None, None),
    *[(0x3006, i, UNSIGNED32, "ro", False, 0, None, None) for i in range(1, 0x14)],  # 09..13: refused input
]
MASTER_TPDO1 = [(0x2000, i, 16) for i in (1, 2, 3, 4)]
MASTER_TPDO2 = [(0x2001, i, 16) for i in (1, 2, 3, 4)]
MASTER_TPDO3 = [(0x2002, 1, 16), (0x2002, 2, 16), (0x2002, 3, 16), (0x2003, 0, 8), (0x2004, 0, 8)]


def _var(od: canopen.ObjectDictionary, index: int, sub: int) -> ODVariable:
    obj = od[index]
    return obj if isinstance(obj, ODVariable) else obj[sub]


def _expected_default(marker: object, node_id: int) -> object:
    symbolic = {"emcy": 0x80, "sdo_rx": 0x600, "sdo_tx": 0x580, "tpdo1": 0x180, "tpdo2": 0x280, "tpdo3": 0x380}
    return symbolic[marker] + node_id if isinstance(marker, str) and marker in symbolic else marker


def _check_contract(od: canopen.ObjectDictionary, contract: list, node_id: int) -> None:
    for index, sub, dtype, access, pdo, default, factor, unit in contract:
        where = f"0x{index:04X} sub{sub}"
        assert index in od, f"{where} missing"
        var = _var(od, index, sub)
        assert var.data_type == dtype, f"{where}: data type 0x{var.data_type:04X}, contract 0x{dtype:04X}"
        assert var.access_type == access, f"{where}: access {var.access_type}, contract {access}"
        assert var.pdo_mappable == pdo, f"{where}: PDOMapping {var.pdo_mappable}"
        assert var.default is not None, f"{where}: no DefaultValue (an SDO read would abort 0x060A0023)"
        if default is not None:
            assert var.default == _expected_default(default, node_id), f"{where}: default {var.default!r}"
        if factor is not None:
            assert var.factor == factor, f"{where}: Factor {var.factor!r}, contract {factor!r}"
        if unit is not None:
            assert var.unit == unit, f"{where}: Unit {var.unit!r}, contract {unit!r}"


# ------------------------------------------------------------------ loading
@pytest.mark.parametrize("simulated", [False, True])
@pytest.mark.parametrize("node_id", SENSOR_IDS)
def test_sensor_eds_loads_cleanly_as_local_and_remote_node(node_id: int, simulated: bool, caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING):
        od = p.sensor_od(node_id, simulated=simulated)
        canopen.LocalNode(node_id, od)
        canopen.RemoteNode(node_id, p.sensor_od(node_id, simulated=simulated))
    assert [r.getMessage() for r in caplog.records] == []
    assert (0x5F00 in od) is simulated


def test_master_eds_loads_cleanly(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING):
        od = p.master_od()
        canopen.LocalNode(p.MASTER_NODE_ID, od)
        canopen.RemoteNode(p.MASTER_NODE_ID, p.master_od())
    assert [r.getMessage() for r in caplog.records] == []


@pytest.mark.parametrize("bad", [0, 128, -1, 1.0, True, "1"])
def test_bad_node_ids_are_refused_with_a_clear_error(bad: object) -> None:
    with pytest.raises(ValueError, match="node id must be an integer 1..127"):
        p.sensor_od(bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="node id"):
        p.master_od(bad)  # type: ignore[arg-type]


def test_each_call_gives_a_fresh_object_dictionary() -> None:
    assert p.sensor_od(1) is not p.sensor_od(1)
    assert p.dbc() is p.dbc()


# ------------------------------------------------------------------ the contract
@pytest.mark.parametrize("simulated", [False, True])
@pytest.mark.parametrize("node_id", SENSOR_IDS)
def test_sensor_objects_match_the_contract(node_id: int, simulated: bool) -> None:
    _check_contract(p.sensor_od(node_id, simulated), SENSOR_CONTRACT, node_id)


def test_master_objects_match_the_contract() -> None:
    _check_contract(p.master_od(), MASTER_CONTRACT, p.MASTER_NODE_ID)


@pytest.mark.parametrize("node_id", SENSOR_IDS)
def test_sensor_tpdos(node_id: int) -> None:
    od = p.sensor_od(node_id)
    assert p.tpdo_cob_id(od, 1) == 0x180 + node_id
    assert p.tpdo_cob_id(od, 2) == 0x280 + node_id
    assert p.tpdo_mapping(od, 1) == SENSOR_TPDO1
    assert p.tpdo_mapping(od, 2) == SENSOR_TPDO2


def test_master_tpdos() -> None:
    od = p.master_od()
    assert [p.tpdo_cob_id(od, n) for n in (1, 2, 3)] == [0x190, 0x290, 0x390]
    assert [p.tpdo_mapping(od, n) for n in (1, 2, 3)] == [MASTER_TPDO1, MASTER_TPDO2, MASTER_TPDO3]


@pytest.mark.parametrize("eds", EDS_FILES)
def test_mapped_objects_are_mappable_and_sizes_match(eds: str) -> None:
    od = canopen.import_od(str(p.data_path(eds)), 1)
    for n in range(1, 5):
        if p.StdObject.TPDO1_MAPPING + n - 1 not in od:
            continue
        mapping = p.tpdo_mapping(od, n)
        assert sum(bits for *_, bits in mapping) == 64
        for index, sub, bits in mapping:
            var = _var(od, index, sub)
            assert var.pdo_mappable and len(var) == bits, f"TPDO{n}: 0x{index:04X} sub{sub}"


@pytest.mark.parametrize("eds", EDS_FILES)
def test_default_values_lie_within_their_limits(eds: str) -> None:
    od = canopen.import_od(str(p.data_path(eds)), 4)
    checked = 0
    for obj in od.values():
        for var in [obj] if isinstance(obj, ODVariable) else obj.values():
            if var.min is not None:
                assert var.default >= var.min, var.name
                checked += 1
            if var.max is not None:
                assert var.default <= var.max, var.name
    assert checked > 10


def test_limits_that_the_nodes_enforce() -> None:
    od = p.sensor_od(1)
    cal = od[0x2100]
    assert (cal[1].min, cal[1].max) == (0, max(p.CalibrationCommand))
    assert (cal[4].min, cal[4].max) == (10, 6000)
    assert (cal[5].min, cal[5].max) == (10, 10000)
    assert (od[0x2200][8].min, od[0x2200][8].max) == (0, 1)
    assert all((od[0x2200][i].min, od[0x2200][i].max) == (-1, 1) for i in range(1, 7))
    assert (od[0x1800][2].min, od[0x1800][2].max) == (1, 240)
    sim = p.sensor_od(1, simulated=True)
    assert (sim[0x5F00][1].min, sim[0x5F00][1].max) == (0, max(p.SimAction))


# ------------------------------------------------------------------ the files as CiA 306 text
def _sections(eds: str) -> configparser.RawConfigParser:
    cp = configparser.RawConfigParser(inline_comment_prefixes=(";",))
    cp.optionxform = str  # type: ignore[assignment]
    cp.read(p.data_path(eds))
    return cp


@pytest.mark.parametrize("eds", EDS_FILES)
def test_object_lists_agree_with_the_sections(eds: str) -> None:
    cp = _sections(eds)
    indices = {int(s, 16) for s in cp.sections() if re.fullmatch(r"[0-9A-F]{4}", s)}
    listed: dict[str, list[int]] = {}
    for title in ("MandatoryObjects", "OptionalObjects", "ManufacturerObjects"):
        n = int(cp[title]["SupportedObjects"])
        listed[title] = [int(cp[title][str(i)], 16) for i in range(1, n + 1)]
        assert len(cp[title]) == n + 1, f"{title}: SupportedObjects={n} but {len(cp[title]) - 1} entries"
    assert listed["MandatoryObjects"] == [0x1000, 0x1001, 0x1018]
    assert all(0x1000 <= i < 0x2000 for i in listed["OptionalObjects"])
    assert all(0x2000 <= i < 0x6000 for i in listed["ManufacturerObjects"])
    everything = sum(listed.values(), [])
    assert len(everything) == len(set(everything)) and set(everything) == indices


@pytest.mark.parametrize("eds", EDS_FILES)
def test_every_entry_is_complete_cia306(eds: str) -> None:
    cp = _sections(eds)
    for s in cp.sections():
        if re.fullmatch(r"[0-9A-F]{4}", s):
            sec = cp[s]
            assert "ParameterName" in sec and "ObjectType" in sec, s
            if int(sec["ObjectType"], 0) in (8, 9):
                subs = [t for t in cp.sections() if re.fullmatch(s + r"sub[0-9A-F]+", t)]
                assert int(sec["SubNumber"], 0) == len(subs), s
                highest = max(int(t[len(s) + 3:], 16) for t in subs)
                if s != "1003":  # 0x1003 sub0 counts the errors stored
                    assert int(cp[s + "sub0"]["DefaultValue"], 0) == highest, f"{s}sub0 must be the highest sub-index"
                names = [cp[t]["ParameterName"] for t in subs]
                assert len(names) == len(set(names)), f"{s}: duplicate sub-entry names"
                continue
        if re.fullmatch(r"[0-9A-F]{4}(sub[0-9A-F]+)?", s):
            sec = cp[s]
            for key in ("ParameterName", "ObjectType", "DataType", "AccessType", "DefaultValue", "PDOMapping"):
                assert key in sec, f"[{s}] lacks {key}"
            assert sec["AccessType"] in ("ro", "wo", "rw", "rwr", "rww", "const"), s
    device = cp["DeviceInfo"]
    for rate in (10, 20, 50, 125, 250, 500, 800, 1000):
        assert f"BaudRate_{rate}" in device
    assert device["BaudRate_500"] == "1"  # the contract's bit rate
    assert device["Granularity"] == "0"  # static mapping: the mapping entries are ro
    assert all(f"Dummy000{i}" in cp["DummyUsage"] for i in range(1, 8))


def test_sim_eds_is_a_strict_superset_of_the_sensor_eds() -> None:
    real, sim = _sections(p.SENSOR_EDS), _sections(p.SENSOR_SIM_EDS)
    obj = re.compile(r"[0-9A-F]{4}(sub[0-9A-F]+)?")
    real_objs = [s for s in real.sections() if obj.fullmatch(s)]
    sim_objs = [s for s in sim.sections() if obj.fullmatch(s)]
    for s in real_objs:
        assert s in sim_objs and dict(real[s]) == dict(sim[s]), f"[{s}] differs in the sim EDS"
    extra = sorted(set(sim_objs) - set(real_objs))
    assert extra, "the sim EDS adds nothing"
    assert all(0x5F00 <= int(s[:4], 16) <= 0x5FFF for s in extra), extra
    # and as loaded by canopen
    a, b = p.sensor_od(3), p.sensor_od(3, simulated=True)
    assert set(b) - set(a) == {int(i) for i in p.SimObject}


# ------------------------------------------------------------------ constants against the files
def test_object_index_constants_exist_with_their_subs() -> None:
    sensor, sim, master = p.sensor_od(1), p.sensor_od(1, simulated=True), p.master_od()
    for index in p.SensorObject:
        assert index in sensor, index.name
    for pose in range(p.NUM_POSES):
        assert sensor[p.pose_index(pose)].name == f"Captured pose {pose}"
    assert p.pose_index(7) + 1 not in sensor
    with pytest.raises(ValueError, match="pose number must be 0..7"):
        p.pose_index(8)
    for index in p.MasterObject:
        assert index in master, index.name
    for index in p.SimObject:
        assert index in sim and index not in sensor, index.name
    subs = [
        (sensor, p.SensorObject.EULER, p.EulerSub, INTEGER16, "ro"),
        (sensor, p.SensorObject.ACCEL, p.AccelSub, INTEGER16, "ro"),
        (sensor, p.SensorObject.CALIBRATION, p.CalibrationSub, None, None),
        (sensor, p.SensorObject.POSE_0, p.PoseSub, None, "ro"),
        (sensor, p.SensorObject.CAL_RESULT, p.CalResultSub, None, "rw"),
        (master, p.MasterObject.TOTALS, p.MasterTotalsSub, INTEGER16, "ro"),
        (master, p.MasterObject.UNCERTAINTY, p.UncertaintySub, INTEGER16, "ro"),
        (master, p.MasterObject.BUS_STATISTICS, p.BusStatisticsSub, UNSIGNED32, "ro"),
        (sim, p.SimObject.ACTION, p.SimActionSub, None, None),
        (sim, p.SimObject.WHEEL_TRUTH, p.WheelTruthSub, None, "rw"),
        (sim, p.SimObject.TRUE_MISALIGNMENT, p.TrueMisalignmentSub, REAL32, "ro"),
        (sim, p.SimObject.PLATFORM, p.PlatformSub, REAL32, "rw"),
        (sim, p.SimObject.STEERING, p.SteeringSub, None, "rw"),
        (sim, p.SimObject.STEERING_TRUTH, p.SteeringTruthSub, None, "ro"),
    ]
    for od, index, enum_, dtype, access in subs:
        record = od[index]
        assert isinstance(record, (ODRecord, ODArray))
        assert sorted(s for s in record if s) == sorted(int(e) for e in enum_), enum_.__name__
        for e in enum_:
            if dtype is not None:
                assert record[e].data_type == dtype, (enum_.__name__, e.name)
            if access is not None:
                assert record[e].access_type == access, (enum_.__name__, e.name)
    for wheel, sub in p.MASTER_WHEEL_SUB.items():
        assert master[p.MasterObject.TOE][sub].name == f"Toe {wheel}"
        assert master[p.MasterObject.CAMBER][sub].name == f"Camber {wheel}"
    cal = sensor[p.SensorObject.CALIBRATION]
    assert cal[p.CalibrationSub.COMMAND].access_type == "rw" and cal[p.CalibrationSub.STATE].access_type == "ro"
    assert sim[p.SimObject.ACTION][p.SimActionSub.STATE].access_type == "ro"
    assert sim[p.SimObject.ACTION][p.SimActionSub.PLACEMENT].access_type == "ro"


def test_standard_object_constants() -> None:
    sensor, master = p.sensor_od(2), p.master_od()
    for index in p.StdObject:
        assert index in sensor or index in master, index.name
    assert p.StdObject.COMM_CYCLE_PERIOD not in sensor and p.StdObject.STORE_PARAMETERS not in master


def test_scaling_constants_equal_the_eds_factors() -> None:
    sensor, master = p.sensor_od(1), p.master_od()
    assert p.EULER_DEG_PER_LSB == sensor[0x2000][1].factor == 0.0054931640625
    assert p.ACCEL_G_PER_LSB == sensor[0x2001][1].factor == 0.00048828125
    assert p.POSE_DEG_PER_LSB == sensor[0x2110][1].factor
    assert p.STATIONARITY_DEG_PER_LSB == sensor[0x2100][5].factor
    assert p.RESULT_DEG_PER_LSB == master[0x2000][1].factor
    assert p.NOT_AVAILABLE == master[0x2000][1].default == -0x8000
    # the OD's own physical conversion agrees: raw 16384 = 90 deg, raw 2048 = 1 g
    assert sensor[0x2000][1].decode_phys(16384) == 90.0
    assert sensor[0x2001][3].decode_phys(2048) == 1.0


def test_signatures_spell_save_and_load() -> None:
    assert p.STORE_SIGNATURE == int.from_bytes(b"save", "little")
    assert p.RESTORE_SIGNATURE == int.from_bytes(b"load", "little")


def test_bit_and_state_enums_match_the_eds_descriptions() -> None:
    sensor, master = p.sensor_od(1), p.master_od()
    status = sensor[0x2002].description
    for flag, text in [(p.StatusFlag.STATIONARY, "bit0 stationary"), (p.StatusFlag.CALIBRATION_VALID, "bit1 calibration valid"),
                       (p.StatusFlag.CAPTURE_BUSY, "bit2 capture busy"), (p.StatusFlag.IMU_FAULT, "bit3 IMU fault"),
                       (p.StatusFlag.SATURATED, "bit4 value saturated")]:
        assert text in status and flag == 1 << int(text[3])
    validity = master[0x2003].description
    assert "bit7 measuring" in validity and p.ValidityFlag.MEASURING == 0x80
    assert "bit4 total toe front valid" in validity and p.ValidityFlag.TOTAL_TOE_FRONT == 0x10
    state = sensor[0x2100][2].description
    for s in p.CalibrationState:
        assert (f"0x{s.value:02X}" if s.is_error else str(s.value)) in state
    assert [s.is_error for s in p.CalibrationState] == [False, False, False, True, True]
    command = sensor[0x2100][1].description
    for c in (p.CalibrationCommand.ZERO, p.CalibrationCommand.CAPTURE, p.CalibrationCommand.CLEAR):
        assert f"{c.value} {c.name}" in command
    action = p.sensor_od(1, simulated=True)[0x5F00][1].description
    for a, text in [(p.SimAction.TURN, "2 turn"), (p.SimAction.MOUNT, "4 mount"), (p.SimAction.POWER_CYCLE, "9 power cycle")]:
        assert text in action and a == int(text[0])


def test_nmt_enums() -> None:
    assert [int(c) for c in p.NmtCommand] == [0x01, 0x02, 0x80, 0x81, 0x82]
    assert {s.label: int(s) for s in p.NmtState} == {"boot-up": 0, "stopped": 4, "operational": 5, "pre-operational": 0x7F}
    assert p.NmtState(0x7F).canopen_name == "PRE-OPERATIONAL"
    assert all(s.canopen_name in canopen.nmt.NMT_STATES.values() for s in p.NmtState)


def test_sdo_abort_texts() -> None:
    research = [0x05040000, 0x05040001, 0x06010002, 0x06020000, 0x06070010, 0x06090011, 0x06090030, 0x08000020, 0x08000022]
    for code in research:
        assert code in p.SDO_ABORT_TEXT
    assert set(p.SDO_ABORT_TEXT) == {int(c) for c in p.SdoAbortCode}
    assert p.sdo_abort_text(p.SdoAbortCode.READ_ONLY) == "attempt to write a read-only object"
    assert p.sdo_abort_text(0x12345678) == "unknown abort code 0x12345678"
    # canopen's own table names the same codes (wording differs)
    assert set(research) <= set(canopen.sdo.exceptions.SdoAbortedError.CODES)


def test_emcy_codes_and_classes() -> None:
    assert set(p.EMCY_CODE_TEXT) == {int(c) for c in p.EmcyCode}
    assert p.emcy_class(0x8130) == "communication"
    assert p.emcy_class(0x5000) == "device hardware"
    assert p.emcy_class(0xFF01) == "device specific"
    assert p.emcy_class(0x0000) == "error reset or no error"
    assert p.emcy_class(0x2310) == "current, device output side"
    assert p.emcy_class(0x8611) == "monitoring"  # 0x86xx: no sub-class named, falls back to 0x80
    assert p.emcy_class(0xA000) == "unknown class"
    with pytest.raises(ValueError, match="0..0xFFFF"):
        p.emcy_class(0x10000)
    assert p.ErrorRegister.COMMUNICATION == 0x10 and p.ErrorRegister.GENERIC == 0x01


def test_wheels_and_node_ids() -> None:
    assert p.DEFAULT_NODE_IDS == {"FL": 1, "FR": 2, "RL": 3, "RR": 4}
    assert p.NODE_WHEELS == {1: "FL", 2: "FR", 3: "RL", 4: "RR"}
    assert p.MASTER_NODE_ID == 0x10 and p.WHEELS == ("FL", "FR", "RL", "RR")
    sim = p.sensor_od(3, simulated=True)
    assert sim[0x5F01][1].default == 3  # the wheel defaults to the node id: RL


# ------------------------------------------------------------------ COB-IDs
@pytest.mark.parametrize(
    "cob, service, node",
    [
        (0x000, "NMT", None), (0x080, "SYNC", None), (0x081, "EMCY", 1), (0x090, "EMCY", 0x10), (0x0FF, "EMCY", 127),
        (0x100, "TIME", None), (0x181, "TPDO1", 1), (0x190, "TPDO1", 0x10), (0x201, "RPDO1", 1), (0x282, "TPDO2", 2),
        (0x303, "RPDO2", 3), (0x384, "TPDO3", 4), (0x390, "TPDO3", 0x10), (0x405, "RPDO3", 5), (0x4FF, "TPDO4", 127),
        (0x501, "RPDO4", 1), (0x581, "SDO_TX", 1), (0x590, "SDO_TX", 0x10), (0x601, "SDO_RX", 1), (0x67F, "SDO_RX", 127),
        (0x701, "HEARTBEAT", 1), (0x710, "HEARTBEAT", 0x10), (0x77F, "HEARTBEAT", 127), (0x7E4, "LSS_TX", None),
        (0x7E5, "LSS_RX", None), (0x180, "UNKNOWN", None), (0x700, "UNKNOWN", None), (0x001, "UNKNOWN", None),
        (0x7FF, "UNKNOWN", None), (0x1FFFFFFF, "UNKNOWN", None),
    ],
)
def test_classify_cob_id(cob: int, service: str, node: int | None) -> None:
    assert p.classify_cob_id(cob) == (p.Service(service), node)
    assert p.classify_cob_id(cob)[0] == service  # a str enum: compares with plain names


def test_cob_id_is_the_inverse_of_classify() -> None:
    for cob in range(0x800):
        service, node = p.classify_cob_id(cob)
        if service is not p.Service.UNKNOWN:
            assert p.cob_id(service, node) == cob
    with pytest.raises(ValueError, match="needs a node id"):
        p.cob_id("TPDO1")
    with pytest.raises(ValueError, match="has no node id"):
        p.cob_id("SYNC", 1)
    with pytest.raises(ValueError):
        p.classify_cob_id(-1)
    with pytest.raises(ValueError):
        p.classify_cob_id(0x20000000)


# ------------------------------------------------------------------ codecs
def _pdo_messages() -> list:
    return [m for m in p.dbc().messages if p.classify_cob_id(m.frame_id)[0].value.startswith(("TPDO", "RPDO"))]


def test_every_pdo_message_has_a_codec_accessor() -> None:
    names = {c.name for n in SENSOR_IDS for c in p.sensor_codecs(n)} | {c.name for c in p.master_codecs()}
    assert names == {m.name for m in _pdo_messages()}
    assert len(names) == 11


@pytest.mark.parametrize("name", sorted(m.name for m in p.dbc().messages))
def test_codec_decode_equals_cantools_and_encode_round_trips(name: str) -> None:
    message = p.dbc().get_message_by_name(name)
    codec = p.PdoCodec(message)
    assert codec.names == tuple(s.name for s in message.signals)
    used = 0  # bits some signal covers; the others are reserved and encode as 0
    for s in message.signals:
        used |= ((1 << s.length) - 1) << s.start
    rng = random.Random(f"codec-{name}")
    payloads = [bytes(message.length), b"\xff" * message.length]
    payloads += [rng.randbytes(message.length) for _ in range(300)]
    for data in payloads:
        expected = message.decode(data, decode_choices=False)
        got = codec.decode(data)
        assert got == tuple(expected.values()), data.hex()
        assert [type(v) for v in got] == [type(v) for v in expected.values()], data.hex()
        masked = (int.from_bytes(data, "little") & used).to_bytes(message.length, "little")
        assert codec.encode(got) == masked
        assert codec.encode(got) == message.encode(expected, scaling=True, strict=False, padding=False)


def test_codec_hand_computed_values() -> None:
    euler, accel = p.sensor_codecs(1)
    # yaw 0x4000 = 90 deg, pitch 0xC000 = -90 deg, roll 0x8000 = -180 deg, status stationary+calibrated, counter 5
    assert euler.decode(bytes.fromhex("0040" "00C0" "0080" "03" "05")) == (90.0, -90.0, -180.0, 1, 1, 0, 0, 0, 5)
    assert euler.names == ("Yaw", "Pitch", "Roll", "Stationary", "CalibrationValid", "CaptureBusy", "ImuFault", "Saturated", "Counter")
    assert euler.units[:3] == ("deg", "deg", "deg") and euler.units[3] == ""
    # accel z raw 2048 = 1 g, x raw -1 = -16/32768 g, IMU fault bit, counter 255
    assert accel.decode(bytes.fromhex("FFFF" "0000" "0008" "08" "FF")) == (-16 / 32768, 0.0, 1.0, 0, 0, 0, 1, 0, 255)
    toe, camber, totals = p.master_codecs()
    assert toe.decode(bytes.fromhex("0080" "2C01" "D4FE" "0000")) == (-32.768, 0.3, -0.3, 0.0)
    assert toe.decode(bytes.fromhex("0080" "0000" "0000" "0000"))[0] == p.NOT_AVAILABLE_DEG
    assert toe.encode((p.NOT_AVAILABLE_DEG, 0, 0, 0))[:2] == b"\x00\x80"
    assert totals.decode(bytes.fromhex("E803" "1800" "F6FF" "8F" "07"))[:4] == (1.0, 0.024, -0.01, 1)
    assert totals.decode(bytes.fromhex("E803" "1800" "F6FF" "8F" "07"))[-2:] == (1, 7)  # measuring, counter
    assert euler.encode((90.0, -90.0, 0.0054931640625, 1, 0, 0, 0, 1, 200)) == bytes.fromhex("0040" "00C0" "0100" "11" "C8")
    assert euler.index("Counter") == 8
    assert euler.decode_dict(bytes(8))["Yaw"] == 0


def test_codec_errors_are_clear() -> None:
    euler, _ = p.sensor_codecs(2)
    with pytest.raises(p.PdoLengthError, match=r"FR_Euler \(0x182\) needs 8 data bytes, got 7"):
        euler.decode(bytes(7))
    with pytest.raises(ValueError, match=r"FR_Euler.Yaw: 180.0 is out of range"):
        euler.encode((180.0, 0, 0, 0, 0, 0, 0, 0, 0))
    with pytest.raises(ValueError, match="FR_Euler.Counter"):
        euler.encode((0, 0, 0, 0, 0, 0, 0, 0, 256))
    with pytest.raises(ValueError, match="takes 9 values"):
        euler.encode((0, 0))
    with pytest.raises(ValueError, match="takes 9 values"):
        euler.encode(5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"FR_Euler.Pitch: nan is not a finite number"):
        euler.encode((0, float("nan"), 0, 0, 0, 0, 0, 0, 0))
    with pytest.raises(ValueError, match=r"FR_Euler.Roll: '1' is not a number"):
        euler.encode((0, 0, "1", 0, 0, 0, 0, 0, 0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"FR_Euler.Stationary: 2 is out of range \(raw 2 not in 0..1\)"):
        euler.encode((0, 0, 0, 2, 0, 0, 0, 0, 0))
    import numpy as np

    assert euler.encode((np.float64(90.0), 0, 0, True, False, 0, 0, 0, np.int64(3))) == bytes.fromhex("0040000000000103")
    with pytest.raises(KeyError, match="no signal 'Heading'"):
        euler.index("Heading")


def test_codecs_for_node_ids_outside_the_dbc_use_the_common_layout() -> None:
    euler, accel = p.sensor_codecs(7)
    assert (euler.frame_id, accel.frame_id) == (0x187, 0x287)
    assert euler.decode(bytes.fromhex("004000C000800305")) == p.sensor_codecs(1)[0].decode(bytes.fromhex("004000C000800305"))
    assert [c.frame_id for c in p.master_codecs(0x11)] == [0x191, 0x291, 0x391]
    with pytest.raises(ValueError):
        p.sensor_codecs(0)


def test_codec_refuses_what_it_cannot_compile() -> None:
    import cantools

    db = cantools.database.can.Database()
    db.add_dbc_string(
        'VERSION ""\nBS_:\nBU_: A\n'
        'BO_ 1 M: 8 A\n SG_ S : 7|16@0+ (1,0) [0|0] "" A\n\n'
        'BO_ 2 N: 8 A\n SG_ U : 3|13@1- (0.5,1) [0|0] "" A\n SG_ V : 16|24@1+ (1,0) [0|0] "" A\n SG_ W : 40|8@1+ (1,0) [0|0] "" A\n'
    )
    with pytest.raises(ValueError, match="big-endian"):
        p.PdoCodec(db.get_message_by_name("M"))
    # odd positions, lengths and a 3-byte chunk still agree with cantools
    n = db.get_message_by_name("N")
    codec = p.PdoCodec(n)
    rng = random.Random(3)
    for _ in range(200):
        data = rng.randbytes(8)
        assert codec.decode(data) == tuple(n.decode(data, decode_choices=False).values())


def test_sensor_od_serves_sdo_on_a_virtual_bus() -> None:
    """LocalNode with the EDS serves the contract's defaults; read-only objects refuse writes."""
    channel = f"toecan-protocol-{time.monotonic_ns()}"
    server_net, client_net = canopen.Network(), canopen.Network()
    server_net.connect(interface="virtual", channel=channel, receive_own_messages=False)
    client_net.connect(interface="virtual", channel=channel, receive_own_messages=False)
    try:
        local = canopen.LocalNode(2, p.sensor_od(2))
        server_net.add_node(local)
        remote = canopen.RemoteNode(2, p.sensor_od(2))
        client_net.add_node(remote)
        remote.sdo.RESPONSE_TIMEOUT = 2.0
        assert remote.sdo[0x1018][2].raw == 1
        assert remote.sdo[0x1800][1].raw == 0x182
        assert remote.sdo[0x2100][p.CalibrationSub.SAMPLES_PER_CAPTURE].raw == 200
        assert remote.sdo[0x2100][p.CalibrationSub.STATIONARITY_LIMIT].phys == pytest.approx(0.2)
        assert remote.sdo[0x1008].raw == "toecan wheel sensor"
        with pytest.raises(canopen.SdoAbortedError) as err:
            remote.sdo[0x2000][1].raw = 5
        assert err.value.code == p.SdoAbortCode.READ_ONLY
        remote.sdo[0x2200][p.CalResultSub.UNCERTAINTY].raw = 0.05
        assert remote.sdo[0x2200][p.CalResultSub.UNCERTAINTY].raw == pytest.approx(0.05)
    finally:
        server_net.disconnect()
        client_net.disconnect()


def test_data_path_names_the_missing_file() -> None:
    with pytest.raises(FileNotFoundError, match="'eds/nope.eds' not found"):
        p.data_path("eds/nope.eds")
    assert Path(p.data_path(p.DBC_FILE)).name == "toecan.dbc"


def test_struct_layout_is_precompiled() -> None:
    euler, _ = p.sensor_codecs(1)
    assert euler._struct.format == "<hhhBB"
    assert struct.calcsize(euler._struct.format) == 8
