"""The CiA 301 checklist both devices are tried against, one row per item, client side only.

Each row names the service, what the device does (the README's conformance
statement: supported, or refused and how) and a check that uses only the
``Dut`` (canopen's client from the EDS, raw python-can frames). The same
table runs on python-can's virtual bus and over vcan. A row leaves the
device in its state after a reset (``Dut.settle_default`` is run before
each row).
"""

from __future__ import annotations

import os
import statistics
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass

from cia301_dut import (
    HB_OPERATIONAL,
    HB_PRE_OPERATIONAL,
    HB_STOPPED,
    NMT_PRE_OPERATIONAL,
    NMT_START,
    NMT_STOP,
    QUIET_S,
    Dut,
    wait_until,
)

BOTH = ("sensor", "master")
SENSOR = ("sensor",)
MASTER = ("master",)

#: CiA 301 Table 3 (restricted CAN-IDs), inclusive ranges.
RESTRICTED = ((0x000, 0x000), (0x001, 0x07F), (0x101, 0x180), (0x581, 0x5FF), (0x601, 0x67F), (0x6E0, 0x6FF),
              (0x701, 0x77F), (0x780, 0x7FF))
#: Every range's ends and middle.
RESTRICTED_SAMPLES = tuple(sorted({x for lo, hi in RESTRICTED for x in (lo, (lo + hi) // 2, hi)}))

TOGGLE, NO_SUB, NO_OBJECT, READ_ONLY, LENGTH, VALUE_RANGE = 0x05030000, 0x06090011, 0x06020000, 0x06010002, \
    0x06070010, 0x06090030
BAD_COMMAND, BAD_BLOCK_SIZE, BAD_SEQUENCE, CRC_ERROR, OUT_OF_MEMORY = 0x05040001, 0x05040002, 0x05040003, \
    0x05040004, 0x05040005
CANNOT_STORE, LOCAL_CONTROL, DEVICE_STATE = 0x08000020, 0x08000021, 0x08000022
SAVE, LOAD = 0x65766173, 0x64616F6C


@dataclass(frozen=True)
class Row:
    id: str
    service: str
    statement: str  # what the device does, for the README's conformance statement
    kinds: tuple[str, ...]
    check: Callable[[Dut], None]


CHECKLIST: list[Row] = []


def row(id: str, service: str, statement: str, kinds: tuple[str, ...] = BOTH) -> Callable[[Callable[[Dut], None]], Callable[[Dut], None]]:
    def add(fn: Callable[[Dut], None]) -> Callable[[Dut], None]:
        assert all(r.id != id for r in CHECKLIST), id
        CHECKLIST.append(Row(id, service, statement, kinds, fn))
        return fn
    return add


def _hb_states(dut: Dut, mark: int) -> list[bytes]:
    return [d for _, _, d in dut.rec.since(mark, dut.hb_cob)]


def _sdo_u16(index: int, sub: int, value: int, command: int = 0x2B) -> bytes:
    return struct.pack("<BHBH2x", command, index, sub, value)


def _upload(index: int, sub: int = 0) -> bytes:
    return struct.pack("<BHB4x", 0x40, index, sub)


def _counter_offset(dut: Dut, mapping: int, counter_index: int) -> int:
    """Byte offset of ``counter_index`` in the TPDO of ``mapping``, from the EDS (as an integrator reads it)."""
    offset = 0
    for sub in range(1, int(dut.default(mapping, 0)) + 1):
        entry = int(dut.default(mapping, sub))
        if entry >> 16 == counter_index:
            return offset
        offset += (entry & 0xFF) // 8
    raise AssertionError(f"0x{counter_index:04X} is not mapped in 0x{mapping:04X}")


def _sync(dut: Dut) -> None:
    dut.send(0x080, b"")


# ======================================================================= NMT
@row("NMT-1", "NMT", "reset node: boot-up frame (0x700+id, 0x00), then heartbeats in PRE-OPERATIONAL; the master "
     "device then enters OPERATIONAL by itself (it is the NMT master)")
def nmt_boot(dut: Dut) -> None:
    mark = dut.reset_node()
    states = _hb_states(dut, mark)
    boot = states.index(b"\x00")
    assert boot <= 1, states  # at most one heartbeat already on its way when the reset came
    first = next(s for s in states[boot + 1:] if s != b"\x00")
    assert first == bytes([HB_PRE_OPERATIONAL]), states
    if dut.kind == "master":
        dut.wait_state(HB_OPERATIONAL, "the master device's OPERATIONAL after its boot")


@row("NMT-2", "NMT", "start, stop, enter PRE-OPERATIONAL addressed to the node: obeyed, the heartbeat shows the state")
def nmt_states(dut: Dut) -> None:
    for command, state in ((NMT_START, HB_OPERATIONAL), (NMT_STOP, HB_STOPPED), (NMT_PRE_OPERATIONAL, HB_PRE_OPERATIONAL),
                           (NMT_STOP, HB_STOPPED), (NMT_START, HB_OPERATIONAL)):
        dut.set_state(command, state)


@row("NMT-3", "NMT", "broadcast NMT (node 0) obeyed; commands for another node, unknown commands and frames that "
     "are not 2 bytes ignored")
def nmt_broadcast(dut: Dut) -> None:
    dut.nmt(NMT_STOP, target=0)
    dut.wait_state(HB_STOPPED)
    dut.nmt(NMT_START, target=(dut.node_id % 127) + 1)  # another node
    dut.nmt(0x55)  # no such command
    dut.send(0x000, bytes([NMT_START, dut.node_id, 0x00]))  # 3 bytes: not an NMT frame (CiA 301: 2)
    dut.send(0x000, bytes([NMT_START]))
    mark = dut.rec.mark()
    time.sleep(QUIET_S)
    assert set(_hb_states(dut, mark)) == {bytes([HB_STOPPED])}, _hb_states(dut, mark)
    dut.nmt(NMT_START, target=0)
    dut.wait_state(HB_OPERATIONAL)


@row("NMT-4", "NMT", "STOPPED: only NMT and heartbeat; SDO not answered, no PDO, no SYNC produced")
def nmt_stopped(dut: Dut) -> None:
    dut.set_state(NMT_START, HB_OPERATIONAL)
    dut.set_state(NMT_STOP, HB_STOPPED)
    assert dut.sdo_raw(_upload(0x1000), answer=False) is None, "an SDO answer in STOPPED"
    time.sleep(0.1)  # a SYNC already on its way when the command came
    own = {int(dut.default(c, 1)) & 0x7FF for c in dut.tpdo_comm()} | {0x80 + dut.node_id, 0x580 + dut.node_id}
    if dut.kind == "master":
        own.add(0x080)  # its SYNC
    mark = dut.rec.mark()
    for _ in range(3):
        if dut.kind == "sensor":
            _sync(dut)
        time.sleep(QUIET_S / 3)
    sent = [f"0x{cob:03X}" for _, cob, _ in dut.rec.since(mark) if cob in own]
    assert not sent, f"frames in STOPPED: {sent[:10]}"
    assert len(dut.rec.since(mark, dut.hb_cob)) >= 2, "no heartbeat in STOPPED"
    dut.set_state(NMT_START, HB_OPERATIONAL)
    if dut.kind == "master":
        wait_until(lambda: dut.rec.since(mark, 0x080), "SYNC again after leaving STOPPED")


@row("NMT-5", "NMT", "reset communication: 0x1000-0x1FFF back to their power-on values, boot-up, PRE-OPERATIONAL")
def nmt_reset_communication(dut: Dut) -> None:
    dut.write(0x1017, 0, 250)
    assert dut.read(0x1017) == 250
    dut.reset_node(communication=True)
    assert dut.read(0x1017) == int(dut.default(0x1017))


@row("NMT-6", "NMT", "reset node resets the application: the sensor's sample counter starts at 1 again; the master "
     "device's result counter (0x2004), results and latched sets start again")
def nmt_reset_node_application(dut: Dut) -> None:
    if dut.kind == "sensor":
        offset = _counter_offset(dut, 0x1A00, 0x2003)
        dut.set_state(NMT_START, HB_OPERATIONAL)
        for _ in range(3):
            mark = dut.rec.mark()
            _sync(dut)
            dut.wait_frame(mark, 0x180 + dut.node_id, "TPDO1 after SYNC")
        assert dut.read(0x2003) >= 3
        dut.reset_node()
        dut.set_state(NMT_START, HB_OPERATIONAL)
        mark = dut.rec.mark()
        _sync(dut)
        first = dut.wait_frame(mark, 0x180 + dut.node_id, "TPDO1 after the reset")[2]
        assert first[offset] == 1, first.hex()
    else:
        cob3 = int(dut.default(0x1802, 1)) & 0x7FF
        offset = _counter_offset(dut, 0x1A02, 0x2004)
        mark = dut.rec.mark()
        wait_until(lambda: len(dut.rec.since(mark, cob3)) >= 3, "three result sets")
        assert dut.read(0x2004) >= 3
        mark = dut.reset_node()
        frames = dut.rec.since(mark)
        boot = mark + next(k for k, (_, cob, d) in enumerate(frames) if cob == dut.hb_cob and d == b"\x00")
        first = dut.wait_frame(boot, cob3, "the first result TPDO3 after the boot-up")[2]  # not one sent before it
        assert first[offset] <= 2, f"result counter {first[offset]} after reset node"  # 1 (2 if a reading latched)


@row("NMT-7", "NMT", "29-bit frames are not CANopen's (11-bit COB-IDs): NMT, SYNC and SDO requests with a 29-bit id "
     "of the same value are ignored")
def nmt_29bit(dut: Dut) -> None:
    dut.set_state(NMT_START, HB_OPERATIONAL)
    mark = dut.rec.mark()
    dut.send_29bit(0x000, bytes([NMT_STOP, 0]))
    dut.send_29bit(0x000, bytes([NMT_STOP, dut.node_id]))
    dut.send_29bit(0x600 + dut.node_id, _upload(0x1000))
    if dut.kind == "sensor":
        for _ in range(3):
            dut.send_29bit(0x080, b"")
    time.sleep(QUIET_S)
    assert set(_hb_states(dut, mark)) == {bytes([HB_OPERATIONAL])}, _hb_states(dut, mark)
    assert not dut.rec.since(mark, 0x580 + dut.node_id), "a 29-bit SDO request was answered"
    if dut.kind == "sensor":
        own = {int(dut.default(c, 1)) & 0x7FF for c in dut.tpdo_comm()}
        assert not [f for f in dut.rec.since(mark) if f[1] in own], "TPDOs after a 29-bit SYNC"
        _sync(dut)  # the same frames with 11-bit ids are obeyed
        dut.wait_frame(mark, min(own), "a TPDO after an 11-bit SYNC")
    assert dut.sdo_raw(_upload(0x1000)) is not None
    dut.nmt(NMT_STOP)
    dut.wait_state(HB_STOPPED)
    dut.nmt(NMT_START)
    dut.wait_state(HB_OPERATIONAL)


# ======================================================================= heartbeat
@row("HB-1", "Heartbeat", "producer heartbeat every 0x1017 ms; 0 switches it off")
def heartbeat_period(dut: Dut) -> None:
    dut.write(0x1017, 0, 200)
    mark = dut.rec.mark()
    wait_until(lambda: len(dut.rec.since(mark, dut.hb_cob)) >= 6, "six heartbeats")
    t = [f[0] for f in dut.rec.since(mark, dut.hb_cob)][1:]
    gap = statistics.median(b - a for a, b in zip(t, t[1:]))
    assert 0.15 <= gap <= 0.6, f"median heartbeat interval {gap:.3f} s for 200 ms"
    dut.write(0x1017, 0, 0)
    time.sleep(0.3)
    mark = dut.rec.mark()
    time.sleep(QUIET_S)
    assert not dut.rec.since(mark, dut.hb_cob), "heartbeats with 0x1017 = 0"
    dut.write(0x1017, 0, int(dut.default(0x1017)))


@row("HB-2", "Heartbeat", "one data byte: the NMT state (0x00 boot-up, 0x04, 0x05, 0x7F); bit 7 is reserved (0)")
def heartbeat_byte(dut: Dut) -> None:
    mark = dut.rec.mark()
    dut.set_state(NMT_STOP, HB_STOPPED)
    dut.set_state(NMT_START, HB_OPERATIONAL)
    dut.reset_node()
    frames = _hb_states(dut, mark)
    assert frames and all(len(d) == 1 and d[0] in (0x00, 0x04, 0x05, 0x7F) for d in frames), frames


# ======================================================================= SYNC
@row("SYNC-1", "SYNC", "sensor: SYNC consumer on 0x1005 (0x80); TPDOs only in OPERATIONAL. Master: SYNC producer "
     "(0x1005 bit 30, period 0x1006), 0-byte SYNC on 0x080 in PRE-OPERATIONAL and OPERATIONAL")
def sync_basic(dut: Dut) -> None:
    if dut.kind == "sensor":
        cob1 = 0x180 + dut.node_id
        mark = dut.rec.mark()
        _sync(dut)
        time.sleep(QUIET_S)
        assert not dut.rec.since(mark, cob1), "a TPDO in PRE-OPERATIONAL"
        dut.set_state(NMT_START, HB_OPERATIONAL)
        mark = dut.rec.mark()
        _sync(dut)
        dut.wait_frame(mark, cob1, "TPDO1 after SYNC in OPERATIONAL")
    else:
        assert dut.read(0x1005) == 0x40000080
        assert dut.read(0x1006) > 0
        for command, state in ((NMT_PRE_OPERATIONAL, HB_PRE_OPERATIONAL), (NMT_START, HB_OPERATIONAL)):
            dut.set_state(command, state)
            mark = dut.rec.mark()
            wait_until(lambda: len(dut.rec.since(mark, 0x080)) >= 3, "SYNC frames")
            assert all(d == b"" for _, _, d in dut.rec.since(mark, 0x080))


@row("SYNC-2", "SYNC", "0x1005: a restricted CAN-ID, one the device uses (its EMCY), a 29-bit id or (sensor) bit 30 "
     "are refused with 0x06090030; the sensor takes any other 11-bit id; the master's 0x1005 follows its "
     "configuration: another allowed value is refused with 0x08000021")
def sync_cob_id(dut: Dut) -> None:
    current = int(dut.read(0x1005))
    for can_id in RESTRICTED_SAMPLES:
        assert dut.abort_code(lambda: dut.write(0x1005, 0, (current & 0x40000000) | can_id)) == VALUE_RANGE, hex(can_id)
    assert dut.abort_code(lambda: dut.write(0x1005, 0, 0x80 + dut.node_id)) == VALUE_RANGE  # its own EMCY
    assert dut.abort_code(lambda: dut.write(0x1005, 0, 0x20000080)) == VALUE_RANGE
    if dut.kind == "sensor":
        assert dut.abort_code(lambda: dut.write(0x1005, 0, 0x40000080)) == VALUE_RANGE
        dut.write(0x1005, 0, 0x0A0)
        dut.set_state(NMT_START, HB_OPERATIONAL)
        mark = dut.rec.mark()
        dut.send(0x0A0, b"")
        dut.wait_frame(mark, 0x180 + dut.node_id, "TPDO1 after a SYNC on 0x0A0")
        dut.write(0x1005, 0, 0x080)
    else:
        assert dut.abort_code(lambda: dut.write(0x1005, 0, 0x400000A0)) == LOCAL_CONTROL
        dut.write(0x1005, 0, current)  # the value it has: accepted
    assert dut.read(0x1005) == current


# ======================================================================= PDO
@row("PDO-1", "PDO", "TPDO communication and mapping parameters read by canopen's tpdo.read() equal the EDS; the "
     "TPDO frames decode with that mapping")
def pdo_read(dut: Dut) -> None:
    dut.node.tpdo.read()
    for n, comm in enumerate(dut.tpdo_comm(), start=1):
        pdo = dut.node.tpdo[n]
        assert pdo.cob_id == int(dut.default(comm, 1)) & 0x7FF and pdo.enabled
        assert pdo.trans_type == int(dut.default(comm, 2))
        entries = [int(dut.default(0x1A00 + n - 1, s)) for s in range(1, int(dut.default(0x1A00 + n - 1, 0)) + 1)]
        assert [(v.index << 16) | (v.subindex << 8) | v.length for v in pdo.map] == entries
    dut.set_state(NMT_START, HB_OPERATIONAL)
    cob1 = dut.node.tpdo[1].cob_id
    mark = dut.rec.mark()
    if dut.kind == "sensor":
        _sync(dut)
    data = dut.wait_frame(mark, cob1, "TPDO1")[2]
    assert len(data) == sum(v.length for v in dut.node.tpdo[1].map) // 8
    dut.node.tpdo[1].on_message(cob1, bytearray(data), 0.0)  # canopen decodes it with the mapping it read
    assert all(isinstance(v.raw, (int, float)) for v in dut.node.tpdo[1].map)


@row("PDO-2", "PDO", "synchronous transmission type n (1..240): every n-th SYNC; other types refused with 0x06090030")
def pdo_transmission_type(dut: Dut) -> None:
    comm = dut.tpdo_comm()[0]
    cob = int(dut.default(comm, 1)) & 0x7FF
    for bad in (0, 241, 254, 255):
        assert dut.abort_code(lambda: dut.write(comm, 2, bad)) == VALUE_RANGE, bad
    dut.write(comm, 2, 2)
    dut.set_state(NMT_START, HB_OPERATIONAL)
    if dut.kind == "sensor":
        mark = dut.rec.mark()
        for k in range(6):
            m = dut.rec.mark()
            _sync(dut)
            if k % 2:
                dut.wait_frame(m, cob, "TPDO1 on every 2nd SYNC")
        time.sleep(0.1)
        assert len(dut.rec.since(mark, cob)) == 3
    else:
        mark = dut.rec.mark()
        wait_until(lambda: len(dut.rec.since(mark, cob)) >= 8, "eight TPDO1")
        frames = dut.rec.since(mark)
        syncs_between, count = [], None
        for _, c, _ in frames:
            if c == 0x080 and count is not None:
                count += 1
            elif c == cob:
                if count is not None:
                    syncs_between.append(count)
                count = 0
        assert abs(statistics.mean(syncs_between) - 2) <= 0.5, syncs_between
    dut.write(comm, 2, int(dut.default(comm, 2)))


@row("PDO-3", "PDO", "COB-ID bit 31 disables a TPDO; a valid TPDO's CAN-ID cannot change (0x06090030: set bit 31 "
     "first); 0x80000000 (not valid, no id yet) is accepted")
def pdo_cob_id_valid(dut: Dut) -> None:
    comm = dut.tpdo_comm()[0]
    cob = int(dut.default(comm, 1)) & 0x7FF
    new = 0x1A0 + dut.node_id
    assert dut.abort_code(lambda: dut.write(comm, 1, new)) == VALUE_RANGE
    dut.write(comm, 1, 0x80000000 | cob)
    dut.set_state(NMT_START, HB_OPERATIONAL)
    mark = dut.rec.mark()
    for _ in range(3):
        if dut.kind == "sensor":
            _sync(dut)
        time.sleep(QUIET_S / 3)
    assert not dut.rec.since(mark, cob), "a disabled TPDO was sent"
    dut.write(comm, 1, 0x80000000)
    dut.write(comm, 1, new)
    mark = dut.rec.mark()
    if dut.kind == "sensor":
        _sync(dut)
    dut.wait_frame(mark, new, f"the TPDO on its new CAN-ID 0x{new:03X}")
    dut.write(comm, 1, 0x80000000 | new)
    dut.write(comm, 1, cob)


@row("PDO-4", "PDO", "restricted CAN-IDs (CiA 301 Table 3), the device's own SYNC and EMCY ids, another TPDO's id "
     "and 29-bit ids are refused for every TPDO COB-ID with 0x06090030")
def pdo_restricted(dut: Dut) -> None:
    comms = dut.tpdo_comm()
    for comm in comms:
        cob = int(dut.default(comm, 1))
        dut.write(comm, 1, 0x80000000 | cob)
        refused = [*RESTRICTED_SAMPLES, 0x080, 0x80 + dut.node_id]
        refused += [int(dut.default(c, 1)) & 0x7FF for c in comms if c != comm]
        for can_id in refused:
            assert dut.abort_code(lambda: dut.write(comm, 1, can_id)) == VALUE_RANGE, f"0x{comm:04X}: 0x{can_id:03X}"
        assert dut.abort_code(lambda: dut.write(comm, 1, 0x20000000 | cob)) == VALUE_RANGE
        assert int(dut.read(comm, 1)) == 0x80000000 | cob
        dut.write(comm, 1, cob)


@row("PDO-5", "PDO", "static mapping: the mapping parameters are read-only (0x06010002); mapping writes are not "
     "supported (0x06040041..47 never occur)")
def pdo_mapping_static(dut: Dut) -> None:
    for n in range(len(dut.tpdo_comm())):
        mapping = 0x1A00 + n
        for sub in range(0, int(dut.default(mapping, 0)) + 1):
            value = int(dut.read(mapping, sub))
            assert value == int(dut.default(mapping, sub))
            assert dut.abort_code(lambda: dut.write(mapping, sub, value)) == READ_ONLY


# ======================================================================= SDO transfers
@row("SDO-1", "SDO", "expedited upload (0x40 → 0x43..0x4F with the size)")
def sdo_expedited_upload(dut: Dut) -> None:
    answer = dut.sdo_raw(_upload(0x1000))
    assert answer[:4] == bytes([0x43, 0x00, 0x10, 0x00]) and answer[4:] == int(dut.default(0x1000)).to_bytes(4, "little")
    answer = dut.sdo_raw(_upload(0x1017))
    assert answer[0] == 0x4B and struct.unpack_from("<H", answer, 4)[0] == dut.read(0x1017)


@row("SDO-2", "SDO", "segmented upload (0x1008 device name) with the toggle bit, size indicated")
def sdo_segmented_upload(dut: Dut) -> None:
    answer = dut.sdo_raw(_upload(0x1008))
    assert answer[0] == 0x41, answer.hex()
    size = struct.unpack_from("<L", answer, 4)[0]
    data, toggle = b"", 0
    while True:
        seg = dut.sdo_raw(bytes([0x60 | toggle]) + bytes(7))
        assert seg[0] & 0xE0 == 0x00 and seg[0] & 0x10 == toggle, seg.hex()
        data += seg[1:8 - ((seg[0] >> 1) & 0x7)]
        toggle ^= 0x10
        if seg[0] & 0x01:
            break
    assert len(data) == size and data.decode("ascii") == dut.default(0x1008)


@row("SDO-3", "SDO", "expedited download with size indicated (0x2B) and without (0x22: the object's length)")
def sdo_expedited_download(dut: Dut) -> None:
    answer = dut.sdo_raw(_sdo_u16(0x1017, 0, 150))
    assert answer[:4] == bytes([0x60, 0x17, 0x10, 0x00]), answer.hex()
    assert dut.read(0x1017) == 150
    answer = dut.sdo_raw(_sdo_u16(0x1017, 0, 120, command=0x22))
    assert answer[0] == 0x60, answer.hex()
    assert dut.read(0x1017) == 120
    dut.write(0x1017, 0, int(dut.default(0x1017)))


@row("SDO-4", "SDO", "segmented download (size indicated, toggle bit)")
def sdo_segmented_download(dut: Dut) -> None:
    assert dut.sdo_raw(struct.pack("<BHBL", 0x21, 0x1017, 0, 2))[0] == 0x60
    answer = dut.sdo_raw(bytes([0x00 | (5 << 1) | 0x01]) + struct.pack("<H", 140) + bytes(5))
    assert answer[0] == 0x20, answer.hex()
    assert dut.read(0x1017) == 140
    dut.write(0x1017, 0, int(dut.default(0x1017)))


@row("SDO-5", "SDO", "block upload (canopen's client, CRC-16-CCITT, the client's block size); protocol switch "
     "threshold: 0 stays in block mode, an object within the threshold goes expedited")
def sdo_block_upload(dut: Dut) -> None:
    with dut.node.sdo.open(0x1008, 0, "rb", block_transfer=True) as f:
        assert f.read().decode("ascii") == dut.default(0x1008)
    with dut.node.sdo.open(0x1017, 0, "rb", block_transfer=True) as f:  # 2 bytes, threshold 0: block mode
        value = f.read()
    assert struct.unpack("<H", value)[0] == dut.read(0x1017)
    # by hand, block size 2: three blocks for the device name
    name = dut.default(0x1008).encode("ascii")
    first = dut.sdo_raw(struct.pack("<BHBBB2x", 0xA4, 0x1008, 0, 2, 0))
    assert first[0] == 0xC6 and struct.unpack_from("<L", first, 4)[0] == len(name), first.hex()
    data = b""
    frames = dut.sdo_frames(bytes([0xA3]) + bytes(7), 2)
    while True:
        assert [f[0] & 0x7F for f in frames] == list(range(1, len(frames) + 1)), [f.hex() for f in frames]
        data += b"".join(f[1:] for f in frames)
        if frames[-1][0] & 0x80:
            end = dut.sdo_raw(bytes([0xA2, len(frames), 2]) + bytes(5))
            break
        frames = dut.sdo_frames(bytes([0xA2, len(frames), 2]) + bytes(5), 2)
    assert end[0] & 0xE3 == 0xC1, end.hex()
    data = data[:len(data) - ((end[0] >> 2) & 0x7)]
    assert data == name
    from_crc = struct.unpack_from("<H", end, 1)[0]
    assert from_crc == _crc16(name)
    dut.send(0x600 + dut.node_id, bytes([0xA1]) + bytes(7))
    # protocol switch threshold 8: 0x1000 (4 bytes) comes as an expedited upload
    answer = dut.sdo_raw(struct.pack("<BHBBB2x", 0xA4, 0x1000, 0, 127, 8))
    assert answer[0] == 0x43 and answer[4:] == int(dut.default(0x1000)).to_bytes(4, "little"), answer.hex()


@row("SDO-6", "SDO", "block download (canopen's client, CRC-16-CCITT); a wrong CRC is refused with 0x05040004 and "
     "nothing is written")
def sdo_block_download(dut: Dut) -> None:
    with dut.node.sdo.open(0x1017, 0, "wb", block_transfer=True, size=2) as f:
        f.write(struct.pack("<H", 170))
    assert dut.read(0x1017) == 170
    answer = dut.sdo_raw(struct.pack("<BHBL", 0xC6, 0x1017, 0, 2))  # CRC, size 2
    assert answer[0] & 0xE3 == 0xA0 and 1 <= answer[4] <= 127, answer.hex()
    ack = dut.sdo_raw(bytes([0x81]) + struct.pack("<H", 190) + bytes(5))
    assert ack[:2] == bytes([0xA2, 1]), ack.hex()
    bad_crc = _crc16(struct.pack("<H", 190)) ^ 0x0101
    assert dut.abort_of(dut.sdo_raw(struct.pack("<BH5x", 0xC1 | (5 << 2), bad_crc))) == CRC_ERROR
    assert dut.read(0x1017) == 170
    dut.write(0x1017, 0, int(dut.default(0x1017)))


@row("SDO-7", "SDO", "block transfer errors: block size 0 or >127 refused with 0x05040002, segment number 0 with "
     "0x05040003")
def sdo_block_errors(dut: Dut) -> None:
    for blksize in (0, 128):
        assert dut.abort_of(dut.sdo_raw(struct.pack("<BHBBB2x", 0xA4, 0x1008, 0, blksize, 0))) == BAD_BLOCK_SIZE
    assert dut.sdo_raw(struct.pack("<BHBL", 0xC6, 0x1017, 0, 2))[0] & 0xE0 == 0xA0
    assert dut.abort_of(dut.sdo_raw(bytes([0x00]) + bytes(7))) == BAD_SEQUENCE
    assert dut.abort_of(dut.sdo_raw(bytes([0x60]) + bytes(7))) == BAD_COMMAND  # and nothing is left open


@row("SDO-8", "SDO", "block transfer repeats what was lost: a block download segment out of sequence is "
     "acknowledged with the last good one and taken again; a block upload acknowledged short is sent again from "
     "there; a block upload within a protocol switch threshold of 32 goes segmented")
def sdo_block_retransmission(dut: Dut) -> None:
    assert dut.sdo_raw(struct.pack("<BHBL", 0xC6, 0x1017, 0, 2))[0] & 0xE0 == 0xA0
    ack = dut.sdo_raw(bytes([0x82]) + struct.pack("<H", 160) + bytes(5))  # segment 2 (last) first: 1 was lost
    assert ack[:2] == bytes([0xA2, 0]), ack.hex()
    ack = dut.sdo_raw(bytes([0x81]) + struct.pack("<H", 160) + bytes(5))  # the repetition
    assert ack[:2] == bytes([0xA2, 1]), ack.hex()
    end = dut.sdo_raw(struct.pack("<BH5x", 0xC1 | (5 << 2), _crc16(struct.pack("<H", 160))))
    assert end[0] == 0xA1, end.hex()
    assert dut.read(0x1017) == 160
    dut.write(0x1017, 0, int(dut.default(0x1017)))
    name = dut.default(0x1008).encode("ascii")
    assert dut.sdo_raw(struct.pack("<BHBBB2x", 0xA4, 0x1008, 0, 2, 0))[0] == 0xC6
    frames = dut.sdo_frames(bytes([0xA3]) + bytes(7), 2)
    assert frames[0][1:] == name[:7]
    frames = dut.sdo_frames(bytes([0xA2, 1, 2]) + bytes(5), 2)  # only segment 1 arrived: again from byte 7
    assert frames[0][0] & 0x7F == 1 and frames[0][1:] == name[7:14], [f.hex() for f in frames]
    dut.send(0x600 + dut.node_id, bytes([0x80]) + struct.pack("<HBL", 0x1008, 0, 0x05040000))  # the client gives up
    assert dut.sdo_raw(_upload(0x1000))[0] == 0x43  # and the server is free
    answer = dut.sdo_raw(struct.pack("<BHBBB2x", 0xA4, 0x1008, 0, 127, 32))
    assert answer[0] == 0x41 and struct.unpack_from("<L", answer, 4)[0] == len(name), answer.hex()
    dut.send(0x600 + dut.node_id, bytes([0x80]) + struct.pack("<HBL", 0x1008, 0, 0x05040000))


# ======================================================================= SDO aborts
@row("SDO-A1", "SDO abort", "object does not exist: 0x06020000")
def abort_no_object(dut: Dut) -> None:
    missing = next(i for i in range(0x2FFF, 0x2000, -1) if i not in dut.od)
    assert dut.abort_of(dut.sdo_raw(_upload(missing))) == NO_OBJECT
    assert dut.abort_of(dut.sdo_raw(_sdo_u16(missing, 0, 1))) == NO_OBJECT


@row("SDO-A2", "SDO abort", "sub-index does not exist: 0x06090011, also a sub-index other than 0 on a VAR object "
     "(upload and download, e.g. 0x1017 sub1)")
def abort_no_sub(dut: Dut) -> None:
    for index in (0x1017, 0x1000, 0x1001, 0x1005, 0x1006) if dut.kind == "master" else (0x1017, 0x1000, 0x1001, 0x1005):
        assert dut.abort_of(dut.sdo_raw(_upload(index, 1))) == NO_SUB, hex(index)
    assert dut.abort_of(dut.sdo_raw(_sdo_u16(0x1017, 1, 500))) == NO_SUB
    assert dut.read(0x1017) == int(dut.default(0x1017))
    assert dut.abort_of(dut.sdo_raw(_upload(0x1018, 0x7F))) == NO_SUB


@row("SDO-A3", "SDO abort", "write to a read-only or const object: 0x06010002")
def abort_read_only(dut: Dut) -> None:
    assert dut.abort_of(dut.sdo_raw(struct.pack("<BHBL", 0x23, 0x1000, 0, 0))) == READ_ONLY
    assert dut.abort_of(dut.sdo_raw(struct.pack("<BHBL", 0x23, 0x1014, 0, 0x85))) == READ_ONLY


@row("SDO-A4", "SDO abort", "length of the data does not match the object: 0x06070010")
def abort_length(dut: Dut) -> None:
    assert dut.abort_of(dut.sdo_raw(struct.pack("<BHBL", 0x23, 0x1017, 0, 100))) == LENGTH
    assert dut.abort_of(dut.sdo_raw(struct.pack("<BHBB3x", 0x2F, 0x1017, 0, 100))) == LENGTH
    assert dut.read(0x1017) == int(dut.default(0x1017))


@row("SDO-A5", "SDO abort", "value outside the EDS's LowLimit/HighLimit: 0x06090030")
def abort_value_range(dut: Dut) -> None:
    comm = dut.tpdo_comm()[0]
    assert dut.abort_of(dut.sdo_raw(struct.pack("<BHBB3x", 0x2F, comm, 2, 0))) == VALUE_RANGE


@row("SDO-A6", "SDO abort", "toggle bit not alternated: 0x05030000, the transfer ends; a further segment then gets "
     "0x05040001 (no stale state)")
def abort_toggle(dut: Dut) -> None:
    assert dut.sdo_raw(struct.pack("<BHBL", 0x21, 0x1017, 0, 2))[0] == 0x60
    assert dut.abort_of(dut.sdo_raw(bytes([0x10 | (5 << 1) | 0x01]) + b"\x2c\x01" + bytes(5))) == TOGGLE
    assert dut.abort_of(dut.sdo_raw(bytes([0x00 | (5 << 1) | 0x01]) + b"\x2c\x01" + bytes(5))) == BAD_COMMAND
    assert dut.read(0x1017) == int(dut.default(0x1017))
    assert dut.sdo_raw(_upload(0x1008))[0] == 0x41
    assert dut.abort_of(dut.sdo_raw(bytes([0x70]) + bytes(7))) == TOGGLE  # first upload segment has toggle 0
    assert dut.abort_of(dut.sdo_raw(bytes([0x60]) + bytes(7))) == BAD_COMMAND


@row("SDO-A7", "SDO abort", "command specifier not valid or out of sequence: 0x05040001 (a segment with no transfer "
     "open, ccs 7, a request shorter than 8 bytes)")
def abort_bad_command(dut: Dut) -> None:
    assert dut.abort_of(dut.sdo_raw(bytes([0x60]) + bytes(7))) == BAD_COMMAND  # upload segment, nothing open
    assert dut.abort_of(dut.sdo_raw(bytes([0x00]) + bytes(7))) == BAD_COMMAND  # download segment, nothing open
    assert dut.abort_of(dut.sdo_raw(bytes([0xE0]) + bytes(7))) == BAD_COMMAND  # ccs 7
    assert dut.abort_of(dut.sdo_raw(bytes([0x40, 0x00, 0x10]))) == BAD_COMMAND  # 3 bytes
    assert dut.abort_of(dut.sdo_raw(bytes([0xA1]) + bytes(7))) == BAD_COMMAND  # block upload end, nothing open
    assert dut.sdo_raw(_upload(0x1000))[0] == 0x43  # the server still works


@row("SDO-A8", "SDO abort", "a download longer than the server takes (4096 bytes): 0x05040005")
def abort_out_of_memory(dut: Dut) -> None:
    assert dut.abort_of(dut.sdo_raw(struct.pack("<BHBL", 0x21, 0x1008, 0, 1 << 20))) in (OUT_OF_MEMORY, READ_ONLY)
    assert dut.abort_of(dut.sdo_raw(struct.pack("<BHBL", 0x21, 0x1017, 0, 1 << 20))) == OUT_OF_MEMORY


@row("SDO-A9", "SDO abort", "device state: 0x08000022 (sensor: 0x2200 written outside PRE-OPERATIONAL; master: "
     "ABORT with no command running)")
def abort_device_state(dut: Dut) -> None:
    if dut.kind == "sensor":
        dut.set_state(NMT_START, HB_OPERATIONAL)
        assert dut.abort_code(lambda: dut.write(0x2200, 7, 0.1)) == DEVICE_STATE
    else:
        assert dut.abort_code(lambda: dut.write(0x3000, 1, 0x10)) == DEVICE_STATE


@row("SDO-A10", "SDO abort", "local control: 0x08000021 (master: 0x1005, 0x1006, 0x1016 follow its configuration)",
     MASTER)
def abort_local_control(dut: Dut) -> None:
    period = int(dut.read(0x1006))
    assert dut.abort_code(lambda: dut.write(0x1006, 0, period + 1000)) == LOCAL_CONTROL
    assert dut.abort_code(lambda: dut.write(0x1016, 1, 0x00010064)) == LOCAL_CONTROL


# ======================================================================= EMCY
@row("EMCY-1", "EMCY", "0x1014 COB-ID EMCY is 0x80 + node id (const: 0x06010002); 0x1001 error register readable; "
     "0x1003 history: writing 0 to sub0 clears it, any other value 0x06090030")
def emcy_objects(dut: Dut) -> None:
    assert dut.read(0x1014) == 0x80 + dut.node_id
    assert 0 <= dut.read(0x1001) <= 0xFF
    dut.write(0x1003, 0, 0)
    assert dut.read(0x1003, 0) == 0
    assert dut.abort_code(lambda: dut.write(0x1003, 0, 1)) == VALUE_RANGE


@row("EMCY-2", "EMCY", "sensor: an error condition sends EMCY (8 bytes: code, 0x1001, manufacturer bytes) and "
     "enters 0x1003; its end sends EMCY 0x0000. Shown with the non-volatile memory damaged: 0xFF01 at boot, "
     "cleared by the next 0x1010 save", SENSOR)
def emcy_frame(dut: Dut) -> None:
    assert dut.state_dir is not None
    for f in dut.state_dir.glob(f"node-{dut.node_id}.json*"):
        f.unlink()
    (dut.state_dir / f"node-{dut.node_id}.json").write_text("this is no parameter file")
    mark = dut.reset_node()
    emcy = dut.wait_frame(mark, 0x80 + dut.node_id, "EMCY after the boot")[2]
    code, register, info = struct.unpack_from("<HBB", emcy)
    assert len(emcy) == 8 and code == 0xFF01 and register & 0x81 == 0x81 and info == 2, emcy.hex()
    assert dut.read(0x1001) == register and dut.read(0x1003, 0) >= 1 and dut.read(0x1003, 1) & 0xFFFF == 0xFF01
    mark = dut.rec.mark()
    dut.write(0x1010, 1, SAVE)
    emcy = dut.wait_frame(mark, 0x80 + dut.node_id, "EMCY error reset")[2]
    assert emcy[:3] == b"\x00\x00\x00", emcy.hex()


# ======================================================================= store / restore
@row("NVM-1", "Store/restore", "sensor: 0x1010 sub1 'save' stores the communication and calibration parameters, "
     "0x1011 sub1 'load' erases them (defaults after the next reset); a wrong signature is refused with "
     "0x08000020; both read 1 (on command)", SENSOR)
def nvm_store_restore(dut: Dut) -> None:
    assert dut.read(0x1010, 1) == 1 and dut.read(0x1011, 1) == 1
    assert dut.abort_code(lambda: dut.write(0x1010, 1, 0x12345678)) == CANNOT_STORE
    assert dut.abort_code(lambda: dut.write(0x1011, 1, SAVE)) == CANNOT_STORE
    dut.write(0x1017, 0, 300)
    dut.write(0x1010, 1, SAVE)
    dut.write(0x1017, 0, 200)
    dut.reset_node()
    assert dut.read(0x1017) == 300
    dut.write(0x1011, 1, LOAD)
    assert dut.read(0x1017) == 300  # until the next reset
    dut.reset_node()
    assert dut.read(0x1017) == int(dut.default(0x1017))


@row("NVM-2", "Store/restore", "master: no non-volatile parameters; 0x1010/0x1011 do not exist (0x06020000)", MASTER)
def nvm_absent(dut: Dut) -> None:
    assert 0x1010 not in dut.od and 0x1011 not in dut.od
    assert dut.abort_of(dut.sdo_raw(_upload(0x1010, 1))) == NO_OBJECT


def _crc16(data: bytes) -> int:
    """CRC-16-CCITT as CiA 301 block transfer uses it (polynomial 0x1021, initial value 0), written out here."""
    crc = 0
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def run_checklist(dut: Dut) -> list[tuple[Row, str | None]]:
    """Every row for this kind of device, each after a reset: (row, None if it held, else why not)."""
    results: list[tuple[Row, str | None]] = []
    only = os.environ.get("TOECAN_CHECKLIST_ROWS")  # "SDO-3,SDO-5": run only these rows (when debugging one)
    for r in CHECKLIST:
        if dut.kind not in r.kinds or (only and r.id not in only.split(",")):
            continue
        try:
            dut.settle_default()
            r.check(dut)
            results.append((r, None))
        except Exception as exc:  # every row is reported, then the test fails on the ones that did not hold
            results.append((r, f"{type(exc).__name__}: {exc}"))
    return results


def report(dut: Dut, results: list[tuple[Row, str | None]]) -> str:
    lines = [f"CiA 301 checklist, {dut.kind} (node 0x{dut.node_id:02X}):"]
    for r, why in results:
        lines.append(f"  {r.id:8} {'ok' if why is None else 'FAILED'}  {r.service}: {r.statement[:70]}")
        if why is not None:
            lines.append(f"           {why}")
    return "\n".join(lines)
