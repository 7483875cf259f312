#!/usr/bin/env python3
"""A lift controller (PLC) side, in Python: a whole alignment through toecan's master device, node 0x10.

It uses only canopen (python-can underneath) and ``eds/toe_master.eds``:
what a PLC programmer does with the same EDS in the PLC's own tools. The
sequence is the README's ("On a lift"):

1. wait until node 0x10 answers and 0x3002 sub1-4 show every sensor alive
   and configured (bits 0 and 1); if its state (0x3000 sub3) is 0x80 from
   before (e.g. the bus was lost), read the error and RESET (0x11);
2. write the wheel selector 0x3000 sub2 = 0, then the command 0x3000 sub1
   (7 FULL with calibration by default, 6 FULL);
3. poll 0x3000 sub3: in state 2 read 0x3001 sub4; a new number: read sub1
   (code), sub2 (wheels), sub3 (angle), sub6 (text), have it done, write the
   number to 0x3001 sub5; code 0x80 (a redo offered) is answered with
   RETRY (0x3000 sub1 = 0x12);
4. state 3: read the results (0x2004 before and after for one set) and take
   TPDO1-3 (0x190/0x290/0x390, decoded by the EDS's mappings) of one SYNC,
   both with validity 0x2003 = 0xFF (measuring, every value valid);
5. state 0x80: read 0x3000 sub6, sub7, sub9, write RESET (0x11), exit 1.

Where the master is a managed device (``toecan master --nmt managed``) this
script can be the NMT master (``--nmt-master``): it starts all nodes and
answers the master's NMT requests (0x3007 sub4/sub5). ``--heartbeat-node-id``
makes it produce a heartbeat, which the master consumes with
``--plc-heartbeat-ms``.

SIMULATION ONLY: with ``--simulate`` it also plays the technician on
*simulated* sensors (``toecan sim``) through their simulation objects
0x5F00 (code, angle, duration; poll the state). Real sensors have no 0x5F00:
there a person does what the prompt text says and the HMI acknowledges.
The simulated technician uses the sensors' default SDO channel, which is
the master's too: it does so only while a prompt is open, when the master
waits for the acknowledgement and leaves the sensors alone (it retries a
transfer that timed out: a loaded simulation answers late).

Prints the results as one JSON object on stdout (``sdo``, ``pdo``, the
elapsed time); exit 0 done, 1 the command failed, 2 bad arguments.

    toecan sim -i udp_multicast -c 239.74.163.2 --vehicle examples/car.json &
    toecan master -i udp_multicast -c 239.74.163.2 --operator lift-controller --quick &
    python examples/lift_controller.py -i udp_multicast -c 239.74.163.2 --simulate
"""

from __future__ import annotations

import argparse
import json
import logging
import struct
import sys
import threading
import time
from pathlib import Path
from typing import Any

import canopen

EDS = Path(__file__).resolve().parents[1] / "eds" / "toe_master.eds"
MASTER = 0x10
PROC, PROMPT, SERVICE = 0x3000, 0x3001, 0x3007
CMD, WHEEL_SEL, STATE, STEP, PROGRESS, ERR_CODE, ERR_WHEEL, ERR_TEXT = 1, 2, 3, 4, 5, 6, 7, 9
P_CODE, P_WHEELS, P_ANGLE, P_SEQ, P_ACK, P_TEXT = 1, 2, 3, 4, 5, 6
IDLE, BUSY, WAITING, DONE, ERROR = 0x00, 0x01, 0x02, 0x03, 0x80
ABORT, RESET, RETRY = 0x10, 0x11, 0x12
RETRY_OFFERED = 0x80
WHEELS = ("FL", "FR", "RL", "RR")
NMT_START, NMT_PRE_OPERATIONAL = 0x01, 0x80
SIM_ACTION = 0x5F00  # SIMULATION ONLY: the simulated sensors' technician object
SIM_DURATION_S = {1: 1.5, 2: 1.0, 3: 1.5, 4: 2.0, 5: 2.0}
ALL_VALID = 0xFF  # 0x2003: bit0-3 wheels, 4 total toe front, 5 rear, 6 thrust angle, 7 measuring
RESULT_WAIT_S = 120.0  # for a valid result set after "done" (a stopped master, not a slow one)


def log(text: str) -> None:
    print(f"lift controller: {text}", file=sys.stderr, flush=True)


class SimulatedTechnician:
    """SIMULATION ONLY: does what a prompt says on simulated sensors via their 0x5F00 (raw SDO, no sensor EDS)."""

    def __init__(self, network: canopen.Network, sensor_ids: list[int]) -> None:
        self.nodes = []
        for nid in sensor_ids:
            node = canopen.RemoteNode(nid, canopen.ObjectDictionary())
            node.sdo.RESPONSE_TIMEOUT = 3.0
            network.add_node(node)
            self.nodes.append(node)

    @staticmethod
    def _sdo(fn: Any, *args: Any, attempts: int = 4) -> Any:
        """One SDO transfer, again on a timeout (a loaded simulation answers late; the writes are idempotent)."""
        for attempt in range(attempts):
            try:
                return fn(*args)
            except canopen.SdoCommunicationError:
                if attempt == attempts - 1:
                    raise
                time.sleep(0.2)

    def do(self, code: int, mask: int, angle_deg: float) -> None:
        nodes = [n for i, n in enumerate(self.nodes) if mask & (1 << i)]
        for node in nodes:  # sub2 angle, sub3 duration, sub5 wobble (REAL32), then sub1 the code (UNSIGNED8)
            self._sdo(node.sdo.download, SIM_ACTION, 2, struct.pack("<f", angle_deg))
            self._sdo(node.sdo.download, SIM_ACTION, 3, struct.pack("<f", SIM_DURATION_S.get(code, 1.0)))
            self._sdo(node.sdo.download, SIM_ACTION, 5, struct.pack("<f", 0.0))
        for node in nodes:
            self._sdo(node.sdo.download, SIM_ACTION, 1, bytes([code]))
        deadline = time.monotonic() + SIM_DURATION_S.get(code, 1.0) + 30.0
        for node in nodes:
            while (state := self._sdo(node.sdo.upload, SIM_ACTION, 4)[0]) != 0:
                if state >= 0x80:
                    raise RuntimeError(f"simulated action {code} refused by node {node.id}: 0x{state:02X}")
                if time.monotonic() > deadline:
                    raise RuntimeError(f"simulated action {code} still running on node {node.id}")
                time.sleep(0.05)


class LiftController:
    """The PLC's side of node 0x10: SDO through the EDS, the result TPDOs by the EDS's mappings."""

    def __init__(self, network: canopen.Network, sdo_timeout_s: float) -> None:
        self.network = network
        self.master = canopen.RemoteNode(MASTER, str(EDS))
        self.master.sdo.RESPONSE_TIMEOUT = sdo_timeout_s
        network.add_node(self.master)
        self.master.tpdo.read(from_od=True)  # the mappings from the EDS: no SDO needed
        self._pdo_lock = threading.Condition()
        self.pdo: dict[int, dict[str, float | int]] = {}  # the latest frame per COB-ID
        self._partial: dict[int, dict[str, float | int]] = {}  # TPDO1/2 since the last TPDO3
        #: the last complete result set: TPDO1, TPDO2 and the TPDO3 sent after them on one SYNC
        self.last_set: dict[int, dict[str, float | int]] | None = None
        self.sets = 0
        for n in (1, 2, 3):
            self.master.tpdo[n].add_callback(self._on_pdo)

    def _on_pdo(self, pdo_map: Any) -> None:
        """A result TPDO. The device sends TPDO1, TPDO2, TPDO3 of one set together, in that order; a set whose
        TPDO1 or TPDO2 did not arrive (a frame lost, a datagram dropped) is incomplete and not taken."""
        values = {f"0x{v.index:04X}sub{v.subindex}": v.raw for v in pdo_map.map}
        cob = pdo_map.cob_id
        with self._pdo_lock:
            self.pdo[cob] = values
            if cob == 0x390:
                if 0x190 in self._partial and 0x290 in self._partial:
                    self.last_set = {**self._partial, 0x390: values}
                    self.sets += 1
                    self._pdo_lock.notify_all()
                self._partial = {}
            else:
                self._partial[cob] = values

    def pdo_snapshot(self) -> dict[int, dict[str, float | int]]:
        with self._pdo_lock:
            return {k: dict(v) for k, v in self.pdo.items()}

    def wait_for_set(self, wanted: Any, deadline: float) -> dict[int, dict[str, float | int]] | None:
        """The first complete result set from now on for which ``wanted(set)`` holds; None at the deadline
        (``time.monotonic()``). Sets come every n-th SYNC, however late this process is scheduled."""
        with self._pdo_lock:
            seen = self.sets
            while True:
                if self.sets != seen and self.last_set is not None:
                    seen = self.sets
                    if wanted(self.last_set):
                        return {k: dict(v) for k, v in self.last_set.items()}
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._pdo_lock.wait(left)

    def _var(self, index: int, sub: int) -> Any:
        obj = self.master.sdo[index]
        return obj if isinstance(obj.od, canopen.objectdictionary.ODVariable) else obj[sub]

    def read(self, index: int, sub: int = 0) -> Any:
        return self._var(index, sub).raw

    def write(self, index: int, sub: int, value: int | float) -> None:
        self._var(index, sub).raw = value

    def wait_for_master(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.read(PROC, STATE)
                return
            except (canopen.SdoCommunicationError, canopen.SdoAbortedError) as exc:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"node 0x10 did not answer within {timeout_s:g} s: {exc}") from None
                time.sleep(0.5)

    def wait_for_sensors(self, timeout_s: float, while_waiting: Any = None) -> None:
        """0x3002 sub1-4: bit0 alive and bit1 configured for all four wheels (``while_waiting()`` each poll)."""
        deadline = time.monotonic() + timeout_s
        while not all(self.read(0x3002, s) & 0x03 == 0x03 for s in (1, 2, 3, 4)):
            if while_waiting is not None:
                while_waiting()
            if time.monotonic() > deadline:
                raise RuntimeError(f"the sensors were not all configured within {timeout_s:g} s "
                                   f"(0x3002: {[self.read(0x3002, s) for s in (1, 2, 3, 4)]})")
            time.sleep(0.5)

    def error(self) -> dict[str, Any]:
        return {"code": f"0x{self.read(PROC, ERR_CODE):04X}", "wheel": self.read(PROC, ERR_WHEEL),
                "text": self.read(PROC, ERR_TEXT)}

    def results(self) -> dict[str, Any]:
        """One consistent set by SDO: the result counter 0x2004 equal before and after the reads."""
        od = self.master.object_dictionary
        for _ in range(20):
            c0 = self.read(0x2004)
            values: dict[str, Any] = {}
            for index, subs in ((0x2000, 4), (0x2001, 4), (0x2002, 3), (0x2010, 11), (0x2011, 2)):
                for sub in range(1, subs + 1):
                    var = od[index][sub]
                    raw = self.read(index, sub)
                    values[var.name] = None if raw == -32768 else raw * var.factor  # -32768: not available
            values["validity"] = self.read(0x2003)
            if self.read(0x2004) == c0:
                values["counter"] = c0
                return values
        raise RuntimeError("the result counter kept changing during the reads")


_sent: dict[tuple[int, int], float] = {}


def grant_nmt_requests(lc: LiftController, sensor_ids: list[int]) -> None:
    """As the network's NMT master: answer a managed toecan master's requests (0x3007 sub4/sub5).

    A request stays until the node's next heartbeat shows the state: the same command to the same node
    is repeated at most once a second."""
    pre, start = lc.read(SERVICE, 4), lc.read(SERVICE, 5)
    for i, nid in enumerate(sensor_ids):
        if pre & (1 << i):
            command, what = NMT_PRE_OPERATIONAL, f"NMT enter PRE-OPERATIONAL to node {nid} (asked by 0x3007 sub4)"
        elif start & (1 << i):
            command, what = NMT_START, f"NMT start to node {nid} (asked by 0x3007 sub5)"
        else:
            continue
        if time.monotonic() - _sent.get((command, nid), -1e9) >= 1.0:
            _sent[(command, nid)] = time.monotonic()
            log(what)
            lc.network.send_message(0, bytes([command, nid]))


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.ERROR)  # canopen warns on every SDO timeout while node 0x10 is not up
    sensor_ids = [int(x, 0) for x in args.sensor_ids.split(",")]
    if len(sensor_ids) != 4:
        print("lift controller: --sensor-ids needs four node ids (FL,FR,RL,RR)", file=sys.stderr)
        return 2
    network = canopen.Network()
    kwargs: dict[str, Any] = {}
    if args.interface:
        kwargs["interface"] = args.interface
    if args.channel:
        kwargs["channel"] = args.channel
    network.connect(**kwargs)
    heartbeat = None
    try:
        if args.heartbeat_node_id:  # the PLC's own heartbeat (state OPERATIONAL), consumed by the master
            heartbeat = network.send_periodic(0x700 + args.heartbeat_node_id, bytes([0x05]),
                                              args.heartbeat_ms / 1000.0)
        lc = LiftController(network, args.sdo_timeout)
        tech = SimulatedTechnician(network, sensor_ids) if args.simulate else None
        if args.nmt_master:  # the managed set-up: this PLC starts the nodes (all, node 0x10 included)
            log("NMT start all nodes")
            network.send_message(0, bytes([NMT_START, 0]))
        lc.wait_for_master(args.timeout)
        # managed: a sensor started before toecan could configure it is asked back to PRE-OPERATIONAL
        lc.wait_for_sensors(args.timeout, (lambda: grant_nmt_requests(lc, sensor_ids)) if args.nmt_master else None)
        t0 = time.monotonic()
        if lc.read(PROC, STATE) == ERROR:
            log(f"node 0x10 is in error from before: {lc.error()}; RESET")
            lc.write(PROC, CMD, RESET)
        lc.write(PROC, WHEEL_SEL, 0)
        lc.write(PROC, CMD, args.command)
        log(f"command {args.command} accepted")
        handled: set[int] = set()
        deadline = time.monotonic() + args.timeout
        state = BUSY
        while time.monotonic() < deadline:
            if args.nmt_master:
                grant_nmt_requests(lc, sensor_ids)
            state = lc.read(PROC, STATE)
            if state == WAITING:
                seq = lc.read(PROMPT, P_SEQ)
                if seq not in handled:
                    code, mask = lc.read(PROMPT, P_CODE), lc.read(PROMPT, P_WHEELS)
                    angle, text = lc.read(PROMPT, P_ANGLE), lc.read(PROMPT, P_TEXT)
                    handled.add(seq)
                    log(f"prompt {seq} (code {code}, wheels 0x{mask:X}, {angle:g} deg): {text}")
                    if code == RETRY_OFFERED:
                        lc.write(PROC, CMD, RETRY if tech is not None else ABORT)
                        continue
                    if tech is None:
                        input(f"{text} -- Enter when done ")  # a person at the HMI
                    else:
                        tech.do(code, mask, angle)
                    lc.write(PROMPT, P_ACK, seq)
            elif state in (DONE, ERROR):
                break
            time.sleep(0.1)
        elapsed = time.monotonic() - t0
        if state == ERROR:
            err = lc.error()
            log(f"the command failed: {err}; RESET")
            lc.write(PROC, CMD, RESET)
            print(json.dumps({"state": "error", "error": err, "elapsed_s": round(elapsed, 1)}), flush=True)
            return 1
        if state != DONE:
            log(f"no result within {args.timeout:g} s: ABORT")
            lc.write(PROC, CMD, ABORT)
            return 1
        # The results: a complete TPDO set (TPDO1-3 of one SYNC) and an SDO set whose validity 0x2003 says
        # "measuring" with every value valid. A set after "done" may have a value invalid for a moment (a
        # sensor settling again); the next ones come every n-th SYNC. Waited for as events, with a deadline
        # for a master that stopped sending, not as a time the sets must come within.
        deadline = time.monotonic() + RESULT_WAIT_S
        pdo_set = lc.wait_for_set(lambda s: s[0x390]["0x2003sub0"] == ALL_VALID, deadline)
        sdo = lc.results()
        while sdo["validity"] != ALL_VALID and time.monotonic() < deadline:
            time.sleep(0.1)
            sdo = lc.results()
        if pdo_set is None or sdo["validity"] != ALL_VALID:
            log(f"no set with every value valid within {RESULT_WAIT_S:g} s (SDO validity 0x{sdo['validity']:02X}, "
                f"{lc.sets} complete TPDO sets)")
        pdo = pdo_set if pdo_set is not None else (lc.last_set or lc.pdo_snapshot())
        print(json.dumps({"state": "done", "elapsed_s": round(elapsed, 1), "sdo": sdo,
                          "pdo": {f"0x{c:03X}": v for c, v in sorted(pdo.items())}}), flush=True)
        log(f"done in {elapsed:.1f} s")
        return 0
    finally:
        if heartbeat is not None:
            heartbeat.stop()
        network.disconnect()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("-i", "--interface", help="python-can interface (default: python-can's configuration)")
    p.add_argument("-c", "--channel", help="python-can channel")
    p.add_argument("--command", type=lambda t: int(t, 0), default=7,
                   help="0x3000 sub1: 7 FULL with calibration (default), 6 FULL (calibrate only where none is stored)")
    p.add_argument("--sensor-ids", default="1,2,3,4", help="node ids of FL,FR,RL,RR (default 1,2,3,4)")
    p.add_argument("--simulate", action="store_true",
                   help="SIMULATION ONLY: play the technician on simulated sensors through their 0x5F00")
    p.add_argument("--nmt-master", action="store_true",
                   help="be the NMT master (toecan master --nmt managed): start all nodes, grant 0x3007 requests")
    p.add_argument("--heartbeat-node-id", type=int, default=0, help="produce a heartbeat as this node id")
    p.add_argument("--heartbeat-ms", type=int, default=200, help="its period (default 200)")
    p.add_argument("--timeout", type=float, default=600.0,
                   help="seconds to wait for node 0x10, and for the whole command (default 600)")
    p.add_argument("--sdo-timeout", type=float, default=3.0, help="seconds per SDO answer (default 3)")
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
