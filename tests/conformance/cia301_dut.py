"""The client side of the conformance suite: a device under test seen through canopen and raw frames only.

``Dut`` holds what a vendor's test bench has: a canopen ``Network`` with a
``RemoteNode`` built from the device's EDS file, a raw python-can bus that
records every frame and sends hand-made ones, and the EDS's object
dictionary. Nothing here imports toecan: the devices are started by the
fixtures (``conftest.py``), which are the only place toecan code runs.
"""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import canopen
from canopen.sdo import SdoAbortedError

ROOT = Path(__file__).resolve().parents[2]
SENSOR_EDS = str(ROOT / "eds" / "toe_sensor.eds")
MASTER_EDS = str(ROOT / "eds" / "toe_master.eds")

NMT_START, NMT_STOP, NMT_PRE_OPERATIONAL, NMT_RESET_NODE, NMT_RESET_COMMUNICATION = 0x01, 0x02, 0x80, 0x81, 0x82
HB_STOPPED, HB_OPERATIONAL, HB_PRE_OPERATIONAL = 0x04, 0x05, 0x7F

#: A generous bound for anything that must happen: a guard against a hang, never a speed requirement.
TIMEOUT_S = 30.0
#: How long "this does not happen" is watched for (a late answer would make a check pass wrongly, never flake).
QUIET_S = 0.6


def wait_until(predicate: Callable[[], Any], what: str, timeout_s: float = TIMEOUT_S) -> Any:
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(0.01)


class Recorder(can.Listener):
    """Every frame on the bus, in order: (monotonic time, CAN-ID, data)."""

    def __init__(self) -> None:
        self.frames: list[tuple[float, int, bytes]] = []
        self.lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:  # the devices' frames are 11-bit
            return
        with self.lock:
            self.frames.append((time.monotonic(), msg.arbitration_id, bytes(msg.data)))

    def mark(self) -> int:
        with self.lock:
            return len(self.frames)

    def since(self, mark: int, can_id: int | None = None) -> list[tuple[float, int, bytes]]:
        with self.lock:
            return [f for f in self.frames[mark:] if can_id is None or f[1] == can_id]


@dataclass
class Dut:
    """A device under test on ``bus_kwargs``: ``kind`` "sensor" or "master", node ``node_id``, its ``eds``."""

    kind: str
    node_id: int
    eds: str
    bus_kwargs: dict[str, str]
    state_dir: Path | None = None  # where the device keeps its non-volatile memory (a fault can be injected there)

    def __post_init__(self) -> None:
        self.network = canopen.Network()
        self.network.NOTIFIER_CYCLE = 0.1
        self.network.connect(**self.bus_kwargs)
        self.node: canopen.RemoteNode = self.network.add_node(self.node_id, self.eds)
        self.node.sdo.RESPONSE_TIMEOUT = 5.0
        self.od = self.node.object_dictionary
        self.raw = can.Bus(**self.bus_kwargs)
        self.rec = Recorder()
        self._notifier = can.Notifier(self.raw, [self.rec], timeout=0.1)
        self._client_answers = 0  # SDO answers the client network has seen (the recorder must catch up)
        self.network.subscribe(0x580 + self.node_id, self._count_answer)

    def _count_answer(self, can_id: int, data: bytearray, timestamp: float) -> None:
        self._client_answers += 1

    def _catch_up(self) -> None:
        """Wait until the recorder has every SDO answer the client saw: a late one must not pass for the next."""
        tx = 0x580 + self.node_id
        wait_until(lambda: len(self.rec.since(0, tx)) >= self._client_answers, "the recorder to catch up")

    def close(self) -> None:
        self._notifier.stop(1.0)
        self.raw.shutdown()
        self.network.disconnect()

    # ---------------------------------------------------------------- frames
    @property
    def hb_cob(self) -> int:
        return 0x700 + self.node_id

    def send(self, can_id: int, data: bytes) -> None:
        self.raw.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

    def send_29bit(self, can_id: int, data: bytes) -> None:
        """A CAN 2.0B frame whose 29-bit id has the value of a CANopen COB-ID (another protocol's frame)."""
        self.raw.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=True))

    def nmt(self, command: int, target: int | None = None) -> None:
        self.send(0x000, bytes([command, self.node_id if target is None else target]))

    def wait_frame(self, mark: int, can_id: int, what: str, match: Callable[[bytes], bool] = lambda d: True,
                   timeout_s: float = TIMEOUT_S) -> tuple[float, int, bytes]:
        return wait_until(lambda: next((f for f in self.rec.since(mark, can_id) if match(f[2])), None), what, timeout_s)

    def wait_state(self, state: int, what: str = "") -> None:
        """A heartbeat with ``state`` after now."""
        mark = self.rec.mark()
        self.wait_frame(mark, self.hb_cob, what or f"a heartbeat with state 0x{state:02X}", lambda d: d == bytes([state]))

    def set_state(self, command: int, state: int) -> None:
        self.nmt(command)
        self.wait_state(state)

    def reset_node(self, *, communication: bool = False) -> int:
        """NMT reset (node or communication); returns the mark before it, after the boot-up and the first heartbeat."""
        mark = self.rec.mark()
        self.nmt(NMT_RESET_COMMUNICATION if communication else NMT_RESET_NODE)
        t_boot = self.wait_frame(mark, self.hb_cob, "the boot-up frame", lambda d: d == b"\x00")[0]
        wait_until(lambda: [f for f in self.rec.since(mark, self.hb_cob) if f[0] >= t_boot and f[2] != b"\x00"],
                   "a heartbeat after the boot-up")
        return mark

    @property
    def default_state(self) -> int:
        """The state after a reset: PRE-OPERATIONAL; the master enters OPERATIONAL by itself (it is NMT master)."""
        return HB_OPERATIONAL if self.kind == "master" else HB_PRE_OPERATIONAL

    def settle_default(self) -> None:
        """Reset node and wait until the device is in its state after a reset."""
        self.reset_node()
        if self.kind == "master":
            self.wait_state(HB_OPERATIONAL)

    # ---------------------------------------------------------------- raw SDO
    def sdo_raw(self, request: bytes, *, answer: bool = True) -> bytes | None:
        """Send one 8-byte (or shorter, to test that) request; the server's next frame, or None if ``answer`` is False
        and none came within QUIET_S."""
        self._catch_up()
        mark = self.rec.mark()
        self.send(0x600 + self.node_id, request)
        tx = 0x580 + self.node_id
        if not answer:
            time.sleep(QUIET_S)
            got = self.rec.since(mark, tx)
            return got[0][2] if got else None
        return self.wait_frame(mark, tx, f"the SDO answer to {request.hex()}")[2]

    def sdo_frames(self, request: bytes, count: int) -> list[bytes]:
        """Send a request that is answered by a block of up to ``count`` segments (the last has bit 7 set)."""
        self._catch_up()
        mark = self.rec.mark()
        self.send(0x600 + self.node_id, request)
        tx = 0x580 + self.node_id

        def block() -> list[bytes] | None:
            got = [f[2] for f in self.rec.since(mark, tx)]
            for k, frame in enumerate(got[:count]):
                if frame[0] & 0x80 or k + 1 == count:
                    return got[:k + 1]
            return None

        return wait_until(block, f"a block of up to {count} segments after {request.hex()}")

    @staticmethod
    def abort_of(frame: bytes | None) -> int | None:
        """The abort code of an SDO abort frame (None if it is something else)."""
        if frame is None or len(frame) != 8 or frame[0] != 0x80:
            return None
        return struct.unpack_from("<L", frame, 4)[0]

    # ---------------------------------------------------------------- SDO via canopen, by index
    def var(self, index: int, sub: int = 0) -> Any:
        # the client's queue must hold no late answer to a raw request: it would take it for its own
        tx = 0x580 + self.node_id
        wait_until(lambda: self._client_answers >= len(self.rec.since(0, tx)), "the client to catch up")
        obj = self.node.sdo[index]
        return obj if isinstance(obj.od, canopen.objectdictionary.ODVariable) else obj[sub]

    def read(self, index: int, sub: int = 0) -> Any:
        return self.var(index, sub).raw

    def write(self, index: int, sub: int, value: Any) -> None:
        self.var(index, sub).raw = value

    def abort_code(self, fn: Callable[[], object]) -> int:
        try:
            fn()
        except SdoAbortedError as exc:
            return int(exc.code)
        raise AssertionError("no SDO abort")

    def default(self, index: int, sub: int = 0) -> Any:
        obj = self.od[index]
        var = obj if isinstance(obj, canopen.objectdictionary.ODVariable) else obj[sub]
        return var.default

    def tpdo_comm(self) -> list[int]:
        """The TPDO communication-parameter objects the EDS has."""
        return [i for i in range(0x1800, 0x1A00) if i in self.od]
