"""The master as CANopen node 0x10: a lift controller that knows only eds/toe_master.eds and dbc/toecan.dbc.

The lift controller side of these tests is plain canopen (a ``RemoteNode``
built from the EDS file) and cantools: no toecan import is used there except
to set up the simulation (sensors, master, the truth). Object indices are
written out as an integrator would copy them from the EDS.
"""

from __future__ import annotations

import configparser
import contextlib
import math
import re
import struct
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import can
import canopen
import cantools
import pytest
from canopen.sdo.exceptions import SdoAbortedError

from toecan import protocol as p
from toecan.alignment import WHEELS, WheelReading, compute_alignment, truth_result
from toecan.master import AlignmentMaster, MasterConfig, errors
from toecan.master.config import CalibrationPlan
from toecan.master.device import ERROR_CODES, MasterDevice, encode_results
from toecan.master.liftcontroller import LiftControllerOperator
from toecan.sim import Vehicle
from toecan.simnode import SimulatedSensors
from toecan.testing import wait_until

ROOT = Path(__file__).resolve().parent.parent
MASTER_EDS = str(ROOT / "eds" / "toe_master.eds")
SIM_EDS = str(ROOT / "eds" / "toe_sensor_sim.eds")
DBC = str(ROOT / "dbc" / "toecan.dbc")

# what the integrator copies from the EDS
PROC, PROMPT, WSTATUS, WNMT, WLOST, WMALFORMED, BUSSTATS = 0x3000, 0x3001, 0x3002, 0x3003, 0x3004, 0x3005, 0x3006
CMD, WHEEL_SEL, STATE, STEP, PROGRESS, ERR_CODE, ERR_WHEEL, ERR_DETAIL, ERR_TEXT, PROGRESS_TEXT = range(1, 11)
P_CODE, P_WHEELS, P_ANGLE, P_SEQ, P_ACK, P_TEXT, P_TIMEOUT = range(1, 8)
IDLE, BUSY, WAITING, DONE, ERROR = 0, 1, 2, 3, 0x80
CALIBRATE, ZERO, MOUNT, RUNOUT, MEASURE, FULL, FULL_CAL, ABORT, RESET = 1, 2, 3, 4, 5, 6, 7, 0x10, 0x11
DEVICE_STATE, VALUE_RANGE, READ_ONLY, NO_SUB, NO_OBJECT, LOCAL_CONTROL = (
    0x08000022, 0x06090030, 0x06010002, 0x06090011, 0x06020000, 0x08000021)
NA = -32768
SENSOR_IDS = {"FL": 1, "FR": 2, "RL": 3, "RR": 4}


# ------------------------------------------------------------------ the lift controller (canopen + cantools only)
class Capture(can.Listener):
    """Frames the lift controller sees, in order."""

    def __init__(self, ids: set[int]) -> None:
        self.ids = ids
        self.frames: list[tuple[int, bytes]] = []
        self.lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id in self.ids:
            with self.lock:
                self.frames.append((msg.arbitration_id, bytes(msg.data)))

    def snapshot(self) -> list[tuple[int, bytes]]:
        with self.lock:
            return list(self.frames)

    def clear(self) -> None:
        with self.lock:
            self.frames.clear()


class Technician:
    """Does what a prompt says with the simulated sensors' 0x5F00 objects, over the lift controller's own SDO clients."""

    DURATION_S = {1: 1.5, 2: 1.0, 3: 1.5, 4: 2.0, 5: 2.0}  # place, turn, fixture, mount, roll

    def __init__(self, network: canopen.Network, turn_scale: float = 1.0) -> None:
        self.sensors = {}
        for wheel, nid in SENSOR_IDS.items():
            node = canopen.RemoteNode(nid, SIM_EDS)
            network.add_node(node)
            node.sdo.RESPONSE_TIMEOUT = 2.0
            self.sensors[wheel] = node
        self.turn_scale = turn_scale

    def do(self, code: int, mask: int, angle_deg: float) -> None:
        nodes = [self.sensors[w] for i, w in enumerate(WHEELS) if mask & (1 << i)]
        assert nodes, f"prompt {code} names no sensor (mask {mask:#x})"
        angle = angle_deg * (self.turn_scale if code == 2 else 1.0)
        for node in nodes:
            node.sdo[0x5F00][2].raw = angle
            node.sdo[0x5F00][3].raw = self.DURATION_S[code]
            node.sdo[0x5F00][5].raw = 0.0
        for node in nodes:
            node.sdo[0x5F00][1].raw = code  # the prompt codes are the simulation's action codes
        deadline = time.monotonic() + self.DURATION_S[code] + 15
        for node in nodes:
            while (state := node.sdo[0x5F00][4].raw) != 0:
                assert state < 0x80, f"simulated action {code} refused: {state:#x}"
                assert time.monotonic() < deadline, f"simulated action {code} still running"
                time.sleep(0.05)


@dataclass
class Plc:
    """The lift controller: one canopen Network with the master as a RemoteNode from its EDS."""

    network: canopen.Network
    master: canopen.RemoteNode
    capture: Capture
    prompts: list[tuple[int, int, int, float, str]] = field(default_factory=list)
    progress: list[int] = field(default_factory=list)

    def _var(self, index: int, sub: int) -> canopen.sdo.base.Variable:
        obj = self.master.sdo[index]
        return obj if isinstance(obj.od, canopen.objectdictionary.ODVariable) else obj[sub]

    def sdo(self, index: int, sub: int) -> int | float | str:
        return self._var(index, sub).raw

    def write(self, index: int, sub: int, value: int | float) -> None:
        self._var(index, sub).raw = value

    def abort_code(self, index: int, sub: int, value: int | float) -> int:
        with pytest.raises(SdoAbortedError) as exc:
            self.write(index, sub, value)
        return exc.value.code

    def run(self, command: int, technician: Technician | None, wheel: int = 0, timeout_s: float = 150.0) -> int:
        """Start a command and play the technician until the state is done or error."""
        self.write(PROC, WHEEL_SEL, wheel)
        self.write(PROC, CMD, command)
        handled: set[int] = set()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            state = self.sdo(PROC, STATE)
            self.progress.append(self.sdo(PROC, PROGRESS))
            if state == WAITING:
                seq, code = self.sdo(PROMPT, P_SEQ), self.sdo(PROMPT, P_CODE)
                if code == 0x80 and seq not in handled:  # a redo offered after a slip: this PLC declines (ABORT)
                    handled.add(seq)
                    self.write(PROC, CMD, ABORT)
                elif code and seq not in handled:
                    mask, angle, text = self.sdo(PROMPT, P_WHEELS), self.sdo(PROMPT, P_ANGLE), self.sdo(PROMPT, P_TEXT)
                    self.prompts.append((seq, code, mask, angle, text))
                    assert technician is not None, f"unexpected prompt {text!r}"
                    technician.do(code, mask, angle)
                    self.write(PROMPT, P_ACK, seq)
                    handled.add(seq)
            elif state in (DONE, ERROR):
                return state
            time.sleep(0.05)
        raise AssertionError(f"command {command} did not finish in {timeout_s} s (state {self.sdo(PROC, STATE)})")

    def wait_state(self, want: set[int], timeout_s: float = 10.0) -> int:
        deadline = time.monotonic() + timeout_s
        while (state := self.sdo(PROC, STATE)) not in want:
            assert time.monotonic() < deadline, f"state {state:#x}, waited for {sorted(want)}"
            time.sleep(0.02)
        return state


# ------------------------------------------------------------------ the rig: simulation + master + device + lift controller
@dataclass
class Rig:
    master: AlignmentMaster
    device: MasterDevice
    operator: LiftControllerOperator
    plc: Plc
    sims: SimulatedSensors | None


@contextlib.contextmanager
def rig(config: MasterConfig, *, sensors: bool = True, grade: str = "navigation", seed: int = 0,
        echo: bool = True) -> Iterator[Rig]:
    channel = f"test-master-device-{time.monotonic_ns()}"
    stack = contextlib.ExitStack()
    with stack:
        sims = None
        if sensors:
            sims = SimulatedSensors(interface="virtual", channel=channel, grade=grade, seed=seed).start()
            stack.callback(sims.stop)
        network = canopen.Network()
        network.connect(interface="virtual", channel=channel)  # connected first: it sees the device's boot-up
        stack.callback(network.disconnect)
        capture = Capture({0x080, 0x090, 0x190, 0x290, 0x390, 0x710})
        network.notifier.add_listener(capture)
        remote = canopen.RemoteNode(0x10, MASTER_EDS)
        network.add_node(remote)
        remote.sdo.RESPONSE_TIMEOUT = 2.0
        bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=echo)
        master = AlignmentMaster(bus, config=config, own_bus=True)
        stack.callback(master.close)
        master.start(wait=sensors)
        device = MasterDevice(master).start()
        stack.callback(device.stop)
        operator = LiftControllerOperator(device)
        master.operator = operator
        yield Rig(master, device, operator, Plc(network, remote, capture), sims)


def _decode_set(db: cantools.database.Database, frames: list[tuple[int, bytes]], counter: int) -> dict[str, float]:
    """Signals of the TPDO1-3 set whose TPDO3 carries ``counter`` (TPDO1 and TPDO2 are sent just before it)."""
    pdos = [(c, d) for c, d in frames if c in (0x190, 0x290, 0x390)]
    for i in range(len(pdos) - 1, 1, -1):
        cob, data = pdos[i]
        if cob == 0x390 and db.decode_message(cob, data)["ResultCounter"] == counter:
            assert [c for c, _ in pdos[i - 2:i + 1]] == [0x190, 0x290, 0x390], "TPDO1-3 of one set sent together"
            out: dict[str, float] = {}
            for c, d in pdos[i - 2:i + 1]:
                out.update(db.decode_message(c, d, decode_choices=False))
            return out
    raise AssertionError(f"no TPDO3 with counter {counter} seen")


# ------------------------------------------------------------------ the whole job
def test_a_lift_controller_drives_a_whole_alignment_by_sdo() -> None:
    db = cantools.database.load_file(DBC)
    with rig(MasterConfig.quick()) as r:
        plc = r.plc
        assert plc.sdo(PROC, STATE) == IDLE and plc.sdo(PROMPT, P_CODE) == 0
        assert plc.sdo(PROMPT, P_TEXT) == "no prompt"
        assert plc.sdo(0x2003, 0) & 0x0F == 0  # nothing measured yet: no wheel valid
        tech = Technician(plc.network)
        state = plc.run(FULL_CAL, tech)
        assert state == DONE, f"{plc.sdo(PROC, ERR_CODE):#06x} {plc.sdo(PROC, ERR_TEXT)}"
        assert (plc.sdo(PROC, PROGRESS), plc.sdo(PROC, STEP), plc.sdo(PROC, ERR_CODE)) == (100, 5, 0)
        assert plc.progress == sorted(plc.progress) and len({x for x in plc.progress if 0 < x < 100}) >= 5

        # the prompts: place, four turns of +90, fixture, mount, roll 180; numbered 1..8, all four sensors
        turns = list(MasterConfig.quick().calibration.turns_deg)
        assert [(c, a) for _, c, _, a, _ in plc.prompts] == [(1, 0.0)] + [(2, t) for t in turns] + [
            (3, 0.0), (4, 0.0), (5, 180.0)]
        assert [s for s, *_ in plc.prompts] == list(range(1, len(plc.prompts) + 1))
        assert all(mask == 0x0F for _, _, mask, _, _ in plc.prompts)
        assert "platform" in plc.prompts[0][4] and "by +90 deg (counter-clockwise)" in plc.prompts[1][4]
        assert plc.sdo(PROMPT, P_CODE) == 0 and plc.sdo(PROMPT, P_ACK) == len(plc.prompts)

        deadline = time.monotonic() + 5
        while plc.sdo(0x2003, 0) != 0xFF:  # the next set after "done" says "measuring"
            assert time.monotonic() < deadline, f"validity {plc.sdo(0x2003, 0):#x}: every value valid, measuring"
            time.sleep(0.05)
        # one consistent SDO snapshot: the counter the same before and after (slower sets make it easy)
        for n in range(3):
            plc.write(0x1800 + n, 2, 100)
        for _ in range(20):
            c0 = plc.sdo(0x2004, 0)
            sdo = {(i, s): plc.sdo(i, s) for i, subs in ((0x2000, 4), (0x2001, 4), (0x2002, 3), (0x2010, 11),
                                                         (0x2011, 2)) for s in range(1, subs + 1)}
            sdo[(0x2003, 0)] = plc.sdo(0x2003, 0)
            if plc.sdo(0x2004, 0) == c0:
                break
        else:
            raise AssertionError("the result counter kept changing during the SDO reads")
        assert sdo[(0x2003, 0)] == 0xFF, f"validity {sdo[(0x2003, 0)]:#x}"

        # the TPDOs of that set, decoded with cantools and the DBC, carry exactly the same numbers
        time.sleep(0.05)
        tpdo = _decode_set(db, plc.capture.snapshot(), c0)
        names = [((0x2000, i + 1), f"Toe{w}") for i, w in enumerate(WHEELS)] + [
            ((0x2001, i + 1), f"Camber{w}") for i, w in enumerate(WHEELS)] + [
            ((0x2002, 1), "TotalToeFront"), ((0x2002, 2), "TotalToeRear"), ((0x2002, 3), "ThrustAngle")]
        for key, name in names:
            assert round(tpdo[name] / 0.001) == sdo[key], name
        assert all(tpdo[f"Valid{w}"] == 1 for w in WHEELS) and tpdo["Measuring"] == 1

        # … and agree with the master's Python result behind that set, within the 0.001° quantisation
        latched = r.device.result_set(c0)
        assert latched is not None and latched.reading is not None
        res = latched.reading.result
        expect = {**{(0x2000, i + 1): res.toe_deg[w] for i, w in enumerate(WHEELS)},
                  **{(0x2001, i + 1): res.camber_deg[w] for i, w in enumerate(WHEELS)},
                  (0x2002, 1): res.total_toe_deg["front"], (0x2002, 2): res.total_toe_deg["rear"],
                  (0x2002, 3): res.thrust_angle_deg,
                  (0x2010, 1): res.sigma["toe_deg"]["FL"], (0x2010, 11): res.sigma["thrust_angle_deg"],
                  (0x2011, 1): res.toe_thrust_deg["FL"], (0x2011, 2): res.toe_thrust_deg["FR"]}
        for key, value in expect.items():
            assert abs(sdo[key] * 0.001 - value) <= 0.0005 + 1e-12, (key, sdo[key], value)

        # … and with the simulated truth, within the accuracy target (0.02°)
        vehicle = Vehicle.demo()
        truth = truth_result(dict(vehicle.toe_deg), dict(vehicle.camber_deg))
        for i, w in enumerate(WHEELS):
            assert abs(sdo[(0x2000, i + 1)] * 0.001 - truth.toe_deg[w]) <= 0.02, f"toe {w}"
            assert abs(sdo[(0x2001, i + 1)] * 0.001 - truth.camber_deg[w]) <= 0.02, f"camber {w}"
        assert abs(tpdo["TotalToeFront"] - truth.total_toe_deg["front"]) <= 0.02
        assert abs(tpdo["TotalToeRear"] - truth.total_toe_deg["rear"]) <= 0.02
        assert abs(tpdo["ThrustAngle"] - truth.thrust_angle_deg) <= 0.02

        # state of every wheel: alive, configured, calibrated, zeroed, mounted, runout compensated; no frame lost
        for i in range(1, 5):
            assert plc.sdo(WSTATUS, i) & 0x3F == 0x3F, f"wheel {i}: {plc.sdo(WSTATUS, i):#x}"
            assert plc.sdo(WNMT, i) == 0x05 and plc.sdo(WLOST, i) == 0 and plc.sdo(WMALFORMED, i) == 0
        frames, syncs, sets = (plc.sdo(BUSSTATS, s) for s in (1, 2, 3))
        assert frames > 8 * sets > 0 and syncs >= sets
        assert plc.sdo(BUSSTATS, 7) == 0 and plc.sdo(BUSSTATS, 8) == 0

        # RESET takes "done" back to idle; results stay live and measuring until another step starts
        plc.write(PROC, CMD, RESET)
        assert plc.sdo(PROC, STATE) == IDLE and plc.sdo(0x2003, 0) & 0x80


# ------------------------------------------------------------------ refusals, abort, timeout, EMCY
def test_commands_in_the_wrong_state_and_wrong_acknowledgements_are_refused() -> None:
    with rig(MasterConfig.quick(), grade="industrial") as r:
        plc = r.plc
        assert plc.abort_code(PROMPT, P_ACK, 1) == DEVICE_STATE  # no prompt open
        assert plc.abort_code(PROC, CMD, ABORT) == DEVICE_STATE  # nothing to abort
        assert plc.abort_code(PROC, CMD, 0x0F) == VALUE_RANGE  # not a command (0x08 is INTRINSIC)
        assert plc.abort_code(PROC, CMD, 0x13) == VALUE_RANGE  # beyond the EDS limit (0x12 is RETRY)
        assert plc.abort_code(PROC, WHEEL_SEL, 5) == VALUE_RANGE
        assert plc.abort_code(PROC, STATE, 0) == READ_ONLY
        assert plc.abort_code(0x2000, 1, 0) == READ_ONLY

        plc.write(PROC, WHEEL_SEL, 1)
        plc.write(PROC, CMD, CALIBRATE)  # FL: the first prompt comes at once
        assert plc.wait_state({WAITING}) == WAITING
        seq = plc.sdo(PROMPT, P_SEQ)
        assert (plc.sdo(PROMPT, P_CODE), plc.sdo(PROMPT, P_WHEELS), plc.sdo(PROC, STEP)) == (1, 0b0001, 1)
        assert plc.abort_code(PROC, CMD, ZERO) == DEVICE_STATE  # a step is running
        assert plc.abort_code(PROC, CMD, RESET) == DEVICE_STATE
        assert plc.abort_code(PROMPT, P_ACK, seq + 1) == VALUE_RANGE  # not the open prompt
        assert plc.sdo(PROC, STATE) == WAITING and plc.sdo(PROMPT, P_SEQ) == seq  # nothing changed

        plc.write(PROC, CMD, ABORT)
        assert plc.wait_state({ERROR}) == ERROR
        assert plc.sdo(PROC, ERR_CODE) == 0x0001 and "aborted by the lift controller" in plc.sdo(PROC, ERR_TEXT)
        assert plc.sdo(PROMPT, P_CODE) == 0
        assert plc.sdo(0x1001, 0) & 0x81 == 0x81  # generic + manufacturer while in error
        assert plc.abort_code(PROC, CMD, CALIBRATE) == DEVICE_STATE  # in error: RESET first
        plc.write(PROC, CMD, RESET)
        assert (plc.sdo(PROC, STATE), plc.sdo(PROC, ERR_CODE), plc.sdo(PROC, ERR_TEXT)) == (IDLE, 0, "no error")

        # an unanswered prompt times out (0x3001 sub7 seconds)
        plc.write(PROMPT, P_TIMEOUT, 1)
        plc.write(PROC, CMD, CALIBRATE)
        assert plc.wait_state({ERROR}, timeout_s=15) == ERROR
        assert plc.sdo(PROC, ERR_CODE) == 0x0002 and "not acknowledged within 1 s" in plc.sdo(PROC, ERR_TEXT)
        plc.write(PROC, CMD, RESET)

        # a step out of order fails in the master: its error code, not a refusal
        assert plc.run(MOUNT, None) == ERROR
        assert plc.sdo(PROC, ERR_CODE) == 0x0107 and "not zeroed" in plc.sdo(PROC, ERR_TEXT)
        plc.write(PROC, CMD, RESET)

        # the configuration is under local control
        assert plc.sdo(0x1006, 0) == 10000 and plc.sdo(0x1005, 0) == 0x40000080
        assert plc.sdo(0x1016, 4) == 0x0004012C  # RR, 3 heartbeats of 100 ms
        assert plc.abort_code(0x1006, 0, 20000) == LOCAL_CONTROL
        plc.write(0x1006, 0, 10000)

        # a sensor lost: EMCY 0x8130 with its node id, communication bit, history, status bit
        plc.capture.clear()
        r.sims["RR"].stop()  # type: ignore[index]
        deadline = time.monotonic() + 5
        while not any(c == 0x090 for c, _ in plc.capture.snapshot()):
            assert time.monotonic() < deadline, "no EMCY after the sensor stopped"
            time.sleep(0.05)
        emcy = next(d for c, d in plc.capture.snapshot() if c == 0x090)
        code, register, info = struct.unpack("<HB5s", emcy)
        assert (code, register & 0x11, info[0]) == (0x8130, 0x11, 4)
        assert plc.sdo(0x1003, 0) == 1 and plc.sdo(0x1003, 1) == 0x00048130
        assert plc.sdo(WSTATUS, 4) & 0x01 == 0 and plc.sdo(WSTATUS, 1) & 0x01 == 1


def test_a_turn_too_small_is_visible_by_sdo() -> None:
    config = MasterConfig.quick(calibration=CalibrationPlan(turns_deg=(90.0, 90.0), samples_per_capture=50))
    with rig(config, grade="industrial") as r:
        plc = r.plc
        tech = Technician(plc.network, turn_scale=0.02)  # the technician turns 1.8° instead of 90°
        assert plc.run(CALIBRATE, tech, wheel=3) == ERROR
        text = plc.sdo(PROC, ERR_TEXT)
        assert plc.sdo(PROC, ERR_CODE) == 0x0101, text
        assert plc.sdo(PROC, ERR_WHEEL) == 3 and text.startswith("RL: ")
        assert re.search(r"only 1\.[789]\d deg from pose 0; a turn of \+90 deg was expected", text), text
        # found right after the first turn; the prompts named only RL
        assert [c for _, c, *_ in plc.prompts] == [1, 2] and all(m == 0b0100 for _, _, m, _, _ in plc.prompts)
        assert plc.sdo(WSTATUS, 3) & 0x04 == 0  # nothing stored: still not calibrated
        assert r.master.needs_calibration() == WHEELS


# ------------------------------------------------------------------ TPDOs, NMT, SDO rules (no sensors needed)
def _syncs_between(frames: list[tuple[int, bytes]], cob: int) -> list[int]:
    """SYNC frames between consecutive frames ``cob``."""
    counts, n, seen = [], 0, False
    for c, _ in frames:
        if c == 0x080:
            n += 1
        elif c == cob:
            if seen:
                counts.append(n)
            seen, n = True, 0
    return counts


def _every_nth_sync(frames: list[tuple[int, bytes]], cob: int, n: int) -> None:
    """``cob`` follows every n-th SYNC. A TPDO sent late (a loaded machine: the next SYNC overtook it) moves one
    SYNC from one interval to the next, so each interval may be n ± 1 but the intervals add up."""
    gaps = _syncs_between(frames, cob)
    assert len(gaps) >= 2, gaps
    assert all(abs(g - n) <= 1 for g in gaps), gaps
    assert abs(sum(gaps) - n * len(gaps)) <= 1, gaps


def _wait_frames(capture: Capture, cob: int, count: int, timeout_s: float = 10.0) -> list[tuple[int, bytes]]:
    deadline = time.monotonic() + timeout_s
    while sum(1 for c, _ in capture.snapshot() if c == cob) < count:
        assert time.monotonic() < deadline, f"fewer than {count} frames 0x{cob:03X}"
        time.sleep(0.02)
    return capture.snapshot()


def test_result_tpdos_every_nth_sync_with_honest_values_and_a_counter() -> None:
    db = cantools.database.load_file(DBC)
    with rig(MasterConfig.quick(), sensors=False) as r:
        plc = r.plc
        frames = _wait_frames(plc.capture, 0x390, 6)
        assert next(d for c, d in frames if c == 0x710) == b"\x00", "the device's boot-up comes first"
        assert (0x710, b"\x05") in frames  # heartbeat: OPERATIONAL by itself (NMT master)
        _every_nth_sync(frames, 0x390, 10)  # transmission type 10 (the EDS default)
        _every_nth_sync(frames, 0x190, 10)
        pdos = [(c, d) for c, d in frames if c in (0x190, 0x290, 0x390)]
        pdos = pdos[:max(k for k, (c, _) in enumerate(pdos) if c == 0x390) + 1]
        assert [c for c, _ in pdos] == [0x190, 0x290, 0x390] * (len(pdos) // 3), "TPDO1-3 of a set together"
        i = 2
        counters = [db.decode_message(0x390, d)["ResultCounter"] for c, d in frames if c == 0x390]
        assert all((b - a) % 256 == 1 for a, b in zip(counters, counters[1:])), counters
        # no sensors: nothing is valid, and every value says so
        toe = db.decode_message(0x190, pdos[0][1])
        assert all(str(toe[f"Toe{w}"]) == "not available" for w in WHEELS)
        assert pdos[i][1][:7] == bytes.fromhex("0080" "0080" "0080" "00")
        assert plc.sdo(0x2000, 1) == NA and plc.sdo(0x2010, 5) == NA and plc.sdo(0x2003, 0) == 0

        # transmission type 1 for TPDO1: every SYNC; the counter (TPDO3) counts the sets latched meanwhile
        plc.write(0x1800, 2, 1)
        plc.capture.clear()
        frames = _wait_frames(plc.capture, 0x390, 4)
        _every_nth_sync(frames, 0x190, 1)
        _every_nth_sync(frames, 0x390, 10)
        counters = [db.decode_message(0x390, d)["ResultCounter"] for c, d in frames if c == 0x390]
        assert all((b - a) % 256 == 10 for a, b in zip(counters, counters[1:])), counters
        # TPDO2 disabled by bit 31; a COB-ID change without it is refused (CiA 301)
        plc.write(0x1801, 1, 0x80000290)
        assert plc.abort_code(0x1800, 1, 0x191) == VALUE_RANGE
        assert plc.abort_code(0x1800, 2, 0) == VALUE_RANGE  # only synchronous cyclic 1..240
        plc.capture.clear()
        frames = _wait_frames(plc.capture, 0x390, 3)
        assert not any(c == 0x290 for c, _ in frames)

        # PRE-OPERATIONAL: no PDOs, SDO still served, the objects follow the live readings
        plc.master.nmt.send_command(0x80)
        time.sleep(0.3)  # a set latched before the command may still be on its way (a loaded machine)
        plc.capture.clear()
        c0 = plc.sdo(0x2004, 0)
        time.sleep(0.5)
        assert not any(c in (0x190, 0x290, 0x390) for c, _ in plc.capture.snapshot())
        assert (0x710, b"\x7f") in plc.capture.snapshot()
        assert plc.sdo(0x2004, 0) != c0  # latched from the readings (about 10 per second)
        # reset communication: boot-up, the EDS defaults again, OPERATIONAL by itself
        plc.capture.clear()
        plc.master.nmt.send_command(0x82)
        frames = _wait_frames(plc.capture, 0x390, 3)
        # a boot-up; a PRE-OPERATIONAL heartbeat sent just before the reset may precede it
        heartbeats = [d for c, d in frames if c == 0x710]
        assert b"\x00" in heartbeats and set(heartbeats[:heartbeats.index(b"\x00")]) <= {b"\x7f"}, heartbeats
        assert (plc.sdo(0x1800, 2), plc.sdo(0x1801, 1)) == (10, 0x290)
        _every_nth_sync(frames, 0x390, 10)
        # STOPPED: nothing but the heartbeat
        plc.master.nmt.send_command(0x02)
        time.sleep(0.3)
        plc.capture.clear()
        time.sleep(0.6)
        seen = {c for c, _ in plc.capture.snapshot()}
        assert seen <= {0x080, 0x710} and (0x710, b"\x04") in plc.capture.snapshot()
        plc.master.nmt.send_command(0x01)
        _wait_frames(plc.capture, 0x390, 1)


def test_result_tpdos_follow_the_sync_also_where_the_master_cannot_see_its_own_frames() -> None:
    """A bus without receive_own_messages: the master marks its epochs; the device follows those marks."""
    db = cantools.database.load_file(DBC)
    with rig(MasterConfig.quick(), sensors=False, echo=False) as r:
        assert r.master.sync_mode == "marked"
        frames = _wait_frames(r.plc.capture, 0x390, 5)
        _every_nth_sync(frames, 0x390, 10)
        counters = [db.decode_message(0x390, d)["ResultCounter"] for c, d in frames if c == 0x390]
        assert all((b - a) % 256 == 1 for a, b in zip(counters, counters[1:])), counters
        r.device.stop()  # leaves the master's SYNC hook: no more result TPDOs
        r.plc.capture.clear()
        time.sleep(0.3)
        assert not any(c in (0x190, 0x290, 0x390) for c, _ in r.plc.capture.snapshot())


def test_only_the_eds_objects_exist_and_read_only_ones_refuse_writes() -> None:
    with rig(MasterConfig.quick(), sensors=False) as r:
        plc = r.plc
        for index, sub in ((0x2000, 5), (0x3002, 5), (0x3006, 0x14), (0x3000, 11), (0x2010, 12)):
            with pytest.raises(SdoAbortedError) as exc:
                plc.master.sdo.upload(index, sub)
            assert exc.value.code == NO_SUB, (hex(index), sub)
        with pytest.raises(SdoAbortedError) as exc:
            plc.master.sdo.upload(0x3008, 0)  # 0x3007 is the service status (issue 13)
        assert exc.value.code == NO_OBJECT
        assert plc.abort_code(0x3001, P_CODE, 1) == READ_ONLY
        assert plc.abort_code(0x1003, 0, 1) == VALUE_RANGE
        assert plc.sdo(0x1018, 2) == 0x10 and plc.sdo(0x1008, 0) == "toecan alignment master"
        assert plc.sdo(PROC, ERR_TEXT) == "no error" and plc.sdo(PROMPT, P_TIMEOUT) == 600
        assert plc.sdo(WNMT, 1) == 0xFF  # never heard of a sensor here
        # the prompt timeout survives reset communication but not reset node
        plc.write(PROMPT, P_TIMEOUT, 7)
        plc.master.nmt.send_command(0x82)
        time.sleep(0.2)
        assert plc.sdo(PROMPT, P_TIMEOUT) == 7
        plc.master.nmt.send_command(0x81)
        time.sleep(0.2)
        assert plc.sdo(PROMPT, P_TIMEOUT) == 600


def test_canopens_view_of_the_devices_nmt_state_follows_it() -> None:
    """``device.node.nmt.state`` (what canopen code asks) says what the device's own NMT state machine says."""
    with rig(MasterConfig.quick(), sensors=False) as r:
        device, plc = r.device, r.plc

        def in_step(state: p.NmtState) -> None:
            wait_until(lambda: device.nmt_state == state, f"the device in {state.name}")
            assert device.node.nmt.state == state.canopen_name

        in_step(p.NmtState.OPERATIONAL)  # auto_start
        for command, state in ((0x80, p.NmtState.PRE_OPERATIONAL), (0x02, p.NmtState.STOPPED),
                               (0x01, p.NmtState.OPERATIONAL), (0x80, p.NmtState.PRE_OPERATIONAL),
                               (0x82, p.NmtState.OPERATIONAL)):  # reset communication: boot-up, auto_start
            plc.master.nmt.send_command(command)
            in_step(state)
        device.stop()
        assert device.nmt_state == p.NmtState.BOOT_UP and device.node.nmt.state == "INITIALISING"


# ------------------------------------------------------------------ results → objects, by hand
def _reading(toe_deg: float, wheel: str, camber_deg: float, sigma: float = 0.02) -> WheelReading:
    heading = -toe_deg if wheel in ("FL", "RL") else toe_deg  # toe-in positive: left toe = −h, right toe = +h
    return WheelReading(heading, camber_deg, sigma, sigma / 2)


def test_encode_results_by_hand() -> None:
    result = compute_alignment({
        "FL": _reading(0.1234, "FL", -0.6),
        "FR": _reading(0.0702, "FR", -0.4496, sigma=math.nan),
        "RL": WheelReading.missing(),
        "RR": _reading(0.08, "RR", -0.95),
    })
    raw = encode_results(result)
    assert [raw[(0x2000, s)] for s in (1, 2, 3, 4)] == [123, 70, NA, 80]
    assert [raw[(0x2001, s)] for s in (1, 2, 3, 4)] == [-600, -450, NA, -950]  # −449.6 rounds to −450
    # total front 0.1936 → 194; rear and thrust need RL: not available
    assert [raw[(0x2002, s)] for s in (1, 2, 3)] == [194, NA, NA]
    assert [raw[(0x2011, s)] for s in (1, 2)] == [NA, NA]  # against the thrust line: needs the rear too
    # σ: FL 0.02 → 20 (camber 0.01 → 10); FR unknown (NaN) → NA; total front √(0.02² + NaN²) → NA
    assert [raw[(0x2010, s)] for s in (1, 2, 3, 4, 5, 6, 7, 8, 9)] == [20, NA, NA, 20, 10, NA, NA, 10, NA]
    assert raw[(0x2003, 0)] == 0x01 | 0x02 | 0x08 | 0x10
    assert encode_results(result, measuring=True)[(0x2003, 0)] == 0x9B


def test_values_beyond_integer16_are_not_available_never_clamped() -> None:
    ok = {w: _reading(0.1, w, -0.5) for w in WHEELS}
    raw = encode_results(compute_alignment({**ok, "FR": _reading(40.0, "FR", -0.5)}))
    assert raw[(0x2000, 2)] == NA and raw[(0x2001, 2)] == NA  # toe 40° does not fit: the wheel's bit goes
    assert raw[(0x2003, 0)] & 0x02 == 0 and raw[(0x2003, 0)] & 0x0D == 0x0D
    assert raw[(0x2002, 1)] == NA  # total front 40.1° does not fit either
    assert raw[(0x2002, 2)] == 200 and raw[(0x2002, 3)] == 0
    edge = encode_results(compute_alignment({**ok, "RR": _reading(-32.7674, "RR", 32.7674)}))
    assert edge[(0x2000, 4)] == -32767 and edge[(0x2001, 4)] == 32767
    assert encode_results(compute_alignment({**ok, "RR": _reading(-32.768, "RR", 0.0)}))[(0x2000, 4)] == NA
    # the result of truth itself, a round trip within the quantisation
    vehicle = Vehicle.demo()
    truth = truth_result(dict(vehicle.toe_deg), dict(vehicle.camber_deg))
    raw = encode_results(truth)
    assert raw[(0x2003, 0)] == 0x7F
    for i, w in enumerate(WHEELS, start=1):
        assert abs(raw[(0x2000, i)] * 0.001 - vehicle.toe_deg[w]) <= 0.0005


# ------------------------------------------------------------------ the contract's names and codes
def test_procedure_enums_match_the_eds_descriptions_and_sub_indices() -> None:
    od = p.master_od()
    proc, prompt = od[p.MasterObject.PROCEDURE], od[p.MasterObject.PROMPT]
    for enum_, record in ((p.ProcedureSub, proc), (p.PromptSub, prompt), (p.BusStatisticsSub, od[0x3006])):
        assert sorted(s for s in record.subindices if s) == sorted(int(e) for e in enum_), enum_.__name__
    commands = proc[p.ProcedureSub.COMMAND].description
    for c in p.ProcedureCommand:
        if c is not p.ProcedureCommand.NONE:
            number = f"0x{c.value:02X}" if c.value >= 0x10 else str(c.value)
            assert f"{number} {c.name.split('_')[0]}" in commands, c
    assert (proc[p.ProcedureSub.COMMAND].min, proc[p.ProcedureSub.COMMAND].max) == (0, max(p.ProcedureCommand))
    states = proc[p.ProcedureSub.STATE].description
    for s in p.ProcedureState:
        assert f"{f'0x{s.value:02X}' if s >= 0x80 else s.value} {s.name.lower()}" in states, s
    steps = proc[p.ProcedureSub.STEP].description
    assert all(f"{s.value} {s.name.lower()}" in steps for s in p.ProcedureStep)
    codes = proc[p.ProcedureSub.ERROR_CODE].description
    assert all(f"0x{e.value:04X}" in codes for e in p.MasterErrorCode if e)
    prompts = prompt[p.PromptSub.CODE].description
    assert all(f"{f'0x{c.value:02X}' if c >= 0x80 else c.value} " in prompts for c in p.PromptCode)
    actions = [c for c in p.PromptCode if 0 < c < 0x80]  # RETRY_OFFERED (0x80) is no action
    assert [int(c) for c in actions] == [int(p.SimAction[c.name]) for c in actions]
    eds = configparser.RawConfigParser()
    eds.read(MASTER_EDS)
    bits = eds["3002"]["Description"]  # canopen keeps no description for an ARRAY
    assert all(f"bit{f.bit_length() - 1} " in bits for f in p.WheelStatusFlag)
    for index in (0x3002, 0x3003, 0x3004, 0x3005):
        assert [od[index][s].name.split()[-1] for s in range(1, 5)] == list(WHEELS)


def test_every_master_error_has_a_contract_code() -> None:
    classes = [c for c in vars(errors).values() if isinstance(c, type) and issubclass(c, errors.MasterError)]
    missing = sorted({c.code for c in classes} - set(ERROR_CODES) - {"master-error"})
    assert not missing, f"error codes without a 0x3000 sub6 number: {missing}"
    assert len(set(ERROR_CODES.values())) == len(ERROR_CODES)
