"""The master as a standing service on a lift (``run_service``, issue 13): what a lift sees, from the PLC's side.

The bus going away and coming back, the PLC's heartbeat lost mid-step, a
sensor replaced, and toecan as a managed device under a PLC that is NMT
master. The PLC is plain canopen (``test_master_device``'s ``Plc`` and
``Technician``) on the virtual bus; the service runs ``run_service`` in a
thread as ``toecan master --operator lift-controller`` does.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import can
import canopen
import pytest

from test_master_device import (
    CALIBRATE, CMD, DONE, ERR_CODE, ERROR, FULL, FULL_CAL, IDLE, LOCAL_CONTROL, MASTER_EDS, MEASURE, NA, PROC, PROMPT, P_ACK,
    P_CODE, P_SEQ, P_WHEELS, P_ANGLE, RESET, STATE, WAITING, WSTATUS, Capture, Plc, Technician,
)
from test_master_rig import fast_config
from toecan.alignment import WHEELS
from toecan.master import MasterConfig
from toecan.master.events import EventKind, MasterEvent
from toecan.masterrun import run_service, sim_truth
from toecan.simnode import SimulatedSensors
from toecan.testing import wait_until

SERVICE = 0x3007
BUS_STATE, RECONNECTIONS, PLC_STATE, NMT_PRE, NMT_OP = 1, 2, 3, 4, 5
BUS_LOST, PLC_LOST, NMT_NOT_GRANTED = 0x0203, 0x0204, 0x0205
PLC_ID = 0x20


@dataclass
class Service:
    device: Any
    plc: Plc
    sims: dict[str, SimulatedSensors]  # "FL" and "others": FL's sensor can be swapped for a new one
    events: list[MasterEvent]
    channel: str = ""
    lines: list[str] = field(default_factory=list)

    @property
    def master(self) -> Any:
        return self.device.master

    def kinds(self) -> list[EventKind]:
        return [e.kind for e in list(self.events)]


@contextlib.contextmanager
def service(config: MasterConfig, *, plc_starts_nodes: bool = False) -> Iterator[Service]:
    """Simulated sensors, the PLC's network, and ``run_service`` in a thread; stopped as SIGTERM would."""
    channel = f"test-master-service-{time.monotonic_ns()}"
    with contextlib.ExitStack() as stack:
        sims = {"FL": SimulatedSensors(interface="virtual", channel=channel, wheels="FL", grade="navigation",
                                       seed=3).start(),
                "others": SimulatedSensors(interface="virtual", channel=channel, wheels="FR,RL,RR",
                                           grade="navigation", seed=4).start()}
        stack.callback(lambda: [x.stop() for x in sims.values()])
        network = canopen.Network()
        network.connect(interface="virtual", channel=channel)
        stack.callback(network.disconnect)
        capture = Capture({0x000, 0x080, 0x190, 0x290, 0x390, 0x710})
        network.notifier.add_listener(capture)
        remote = canopen.RemoteNode(0x10, MASTER_EDS)
        network.add_node(remote)
        remote.sdo.RESPONSE_TIMEOUT = 2.0
        stop = threading.Event()
        events: list[MasterEvent] = []
        lines: list[str] = []
        devices: list[Any] = []
        failures: list[BaseException] = []

        def serve() -> None:
            try:
                run_service("virtual", channel, config=config, stop=stop, on_event=events.append,
                            on_line=lines.append, on_ready=devices.append)
            except BaseException as exc:  # handed to the test
                failures.append(exc)

        thread = threading.Thread(target=serve, name="test-service", daemon=True)
        thread.start()
        plc = NmtMasterPlc(network, remote, capture) if plc_starts_nodes else Plc(network, remote, capture)
        if plc_starts_nodes:  # the managed set-up: the PLC starts every node once the service is up
            wait_until(lambda: any(m == 0x710 for m, _ in capture.snapshot()) or failures,
                       "the master device's heartbeat", timeout_s=30)
            network.send_message(0, bytes([0x01, 0]))

        def ready() -> bool:
            if plc_starts_nodes:  # an NMT master PLC grants the master's requests from the start
                assert isinstance(plc, NmtMasterPlc)
                plc.grant()
            return bool(devices or failures)

        wait_until(ready, "the service ready (four sensors configured)", timeout_s=60, poll_s=0.2)
        assert not failures, failures
        try:
            yield Service(devices[0], plc, sims, events, lines=lines, channel=channel)
        finally:
            stop.set()
            thread.join(timeout=60)
            assert not thread.is_alive(), "the service did not stop"
            assert not failures, failures


def _results(plc: Plc) -> dict[str, float | None]:
    out: dict[str, float | None] = {}
    for index, name in ((0x2000, "toe"), (0x2001, "camber")):
        for sub, w in enumerate(WHEELS, start=1):
            raw = plc.sdo(index, sub)
            out[f"{name} {w}"] = None if raw == NA else raw * 0.001
    return out


def _valid_snapshot(plc: Plc, timeout_s: float = 30.0) -> dict[str, float | None]:
    """One result set read whole (0x2004 the same before and after) with every value valid (0x2003 = 0xFF):
    under load a wheel may turn invalid for a moment (a late sample), which is right, but not what is checked."""
    deadline = time.monotonic() + timeout_s
    while True:
        c0 = plc.sdo(0x2004, 0)
        got, validity = _results(plc), plc.sdo(0x2003, 0)
        if plc.sdo(0x2004, 0) == c0 and validity == 0xFF:
            return got
        assert time.monotonic() < deadline, f"no whole valid result set within {timeout_s} s: {validity:#x} {got}"
        time.sleep(0.05)


def _assert_truth(plc: Plc, master: Any) -> None:
    truth = sim_truth(master)
    assert truth is not None
    got = _valid_snapshot(plc)
    for w in WHEELS:
        assert got[f"toe {w}"] == pytest.approx(truth.toe_deg[w], abs=0.02), got
        assert got[f"camber {w}"] == pytest.approx(truth.camber_deg[w], abs=0.02), got


def _wait_measuring(plc: Plc) -> None:
    wait_until(lambda: plc.sdo(0x2003, 0) == 0xFF, "every value valid and measuring (0x2003 = 0xFF)",
               timeout_s=20)


# ------------------------------------------------------------------ the bus goes away and comes back
@pytest.mark.slow
def test_the_bus_going_away_and_coming_back_leaves_nothing_valid_meanwhile_and_the_master_reconnects() -> None:
    config = fast_config(reconnect_min_s=0.2, reconnect_max_s=1.0)
    with service(config) as s:
        plc, master, device = s.plc, s.master, s.device
        assert plc.run(FULL_CAL, Technician(plc.network)) == DONE, plc.sdo(PROC, ERR_CODE)
        _wait_measuring(plc)
        assert (plc.sdo(SERVICE, BUS_STATE), plc.sdo(SERVICE, RECONNECTIONS)) == (0, 0)

        real, attempts = master.reopen, []

        def unplugged_for_two_attempts() -> can.BusABC:  # the adapter is still out for the first two
            attempts.append(time.monotonic())
            if len(attempts) <= 2:
                raise can.CanInitializationError("no such device (the adapter is unplugged)")
            return real()

        master.reopen = unplugged_for_two_attempts
        seen_valid_after_loss: list[str] = []
        lost_at: list[float] = []

        def watch(reading: Any) -> None:  # every live reading published while the bus is gone
            if lost_at and not master.bus_ok and reading.t_s > lost_at[0] + config.stale_s + 0.5:
                seen_valid_after_loss.extend(w for w, lw in reading.wheels.items() if lw.valid)

        remove = master.on_reading(watch)
        master.bus.shutdown()  # the adapter unplugged: python-can raises on every receive and send
        wait_until(lambda: EventKind.BUS_LOST in s.kinds(), "the bus-lost event", timeout_s=20)
        lost_at.append(time.time())
        # at once: the result objects hold "not available", nothing valid, not measuring
        raw = device.last_result_set.raw
        assert raw[(0x2003, 0)] == 0 and all(raw[(0x2000, i)] == NA and raw[(0x2001, i)] == NA for i in (1, 2, 3, 4))
        assert not master.bus_ok
        wait_until(lambda: EventKind.BUS_RESTORED in s.kinds(), "the bus back", timeout_s=60)
        remove()
        assert len(attempts) >= 3 and attempts[2] - attempts[0] >= 0.2 + 0.4 - 0.05  # backoff 0.2 s, then 0.4 s
        assert not seen_valid_after_loss, seen_valid_after_loss
        assert master.bus_ok and master.reconnections == 1

        # the PLC sees what happened once the bus is back: error 0x0203 (RESET), one reconnection, bus ok
        assert plc.sdo(SERVICE, RECONNECTIONS) == 1 and plc.sdo(SERVICE, BUS_STATE) == 0
        assert plc.sdo(PROC, STATE) == ERROR and plc.sdo(PROC, ERR_CODE) == BUS_LOST
        assert plc.sdo(0x2003, 0) & 0x80 == 0, "measuring must not survive a lost bus"
        plc.write(PROC, CMD, RESET)
        assert plc.sdo(PROC, STATE) == IDLE
        # the wheels come back (heartbeats through the new bus) and a new MEASURE gives the truth again
        wait_until(lambda: all(plc.sdo(WSTATUS, i) & 0x01 for i in (1, 2, 3, 4)), "the wheels alive again",
                   timeout_s=30)
        assert plc.run(MEASURE, None) == DONE, (plc.sdo(PROC, ERR_CODE), plc.sdo(PROC, 9))
        _wait_measuring(plc)
        _assert_truth(plc, master)
    assert [k for k in s.kinds() if k in (EventKind.BUS_LOST, EventKind.BUS_RESTORED)] == [
        EventKind.BUS_LOST, EventKind.BUS_RESTORED]


# ------------------------------------------------------------------ the PLC restarts mid-step
def _answer_prompts_until(plc: Plc, tech: Technician, code_wanted: int, timeout_s: float = 60.0) -> int:
    """Play the technician for the prompts before the first one with ``code_wanted``; return its sequence number."""
    handled: set[int] = set()
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if plc.sdo(PROC, STATE) == WAITING:
            seq, code = plc.sdo(PROMPT, P_SEQ), plc.sdo(PROMPT, P_CODE)
            if seq not in handled and code == code_wanted:
                return seq
            if seq not in handled and code:
                tech.do(code, plc.sdo(PROMPT, P_WHEELS), plc.sdo(PROMPT, P_ANGLE))
                plc.write(PROMPT, P_ACK, seq)
                handled.add(seq)
        assert plc.sdo(PROC, STATE) != ERROR, plc.sdo(PROC, 9)
        time.sleep(0.05)
    raise AssertionError(f"no prompt {code_wanted} within {timeout_s} s")


@pytest.mark.slow
def test_the_plc_lost_mid_calibration_ends_the_step_with_nothing_stored_and_the_master_waits() -> None:
    config = fast_config(plc_node_id=PLC_ID, plc_heartbeat_ms=500)
    with service(config) as s:
        plc, master = s.plc, s.master
        assert plc.sdo(0x1016, 5) == PLC_ID << 16 | 500
        assert plc.sdo(SERVICE, PLC_STATE) == 1  # supervised, not heard yet: not "lost"
        heartbeat = plc.network.send_periodic(0x700 + PLC_ID, bytes([0x05]), 0.1)
        wait_until(lambda: plc.sdo(SERVICE, PLC_STATE) == 2, "the PLC's heartbeat heard", timeout_s=10)
        before = {w: int(master.sdo_read(w, 0x2200, 8, "B")) for w in WHEELS}
        plc.write(PROC, 2, 0)
        plc.write(PROC, CMD, 1)  # CALIBRATE all four
        _answer_prompts_until(plc, Technician(plc.network), code_wanted=2)  # placed; now the first turn is asked
        heartbeat.stop()  # the PLC restarts: its heartbeat stops for a while
        wait_until(lambda: EventKind.PLC_LOST in s.kinds(), "the plc-lost event", timeout_s=15)
        wait_until(lambda: s.device.state == ERROR,
                   "the step ended", timeout_s=30)
        # nothing half stored: every sensor's stored calibration flag is what it was, the master agrees
        assert {w: int(master.sdo_read(w, 0x2200, 8, "B")) for w in WHEELS} == before
        assert set(master.needs_calibration()) == {w for w, v in before.items() if v != 1}
        heartbeat = plc.network.send_periodic(0x700 + PLC_ID, bytes([0x05]), 0.1)  # the PLC is back
        try:
            wait_until(lambda: plc.sdo(SERVICE, PLC_STATE) == 2, "the PLC's heartbeat back", timeout_s=10)
            assert plc.sdo(PROC, STATE) == ERROR and plc.sdo(PROC, ERR_CODE) == PLC_LOST
            assert plc.sdo(0x2003, 0) & 0x80 == 0
            plc.write(PROC, CMD, RESET)
            assert plc.sdo(PROC, STATE) == IDLE  # waiting for the next command
        finally:
            heartbeat.stop()
    assert EventKind.PLC_RETURNED in s.kinds()


# ------------------------------------------------------------------ a PLC that is NMT master
@dataclass
class NmtMasterPlc(Plc):
    """The PLC as the network's NMT master: it answers the managed toecan master's requests (0x3007 sub4/5)."""

    sensor_ids: tuple[int, ...] = (1, 2, 3, 4)
    granted: list[tuple[int, int]] = field(default_factory=list)

    def grant(self) -> None:
        pre, start = super().sdo(SERVICE, NMT_PRE), super().sdo(SERVICE, NMT_OP)
        for i, nid in enumerate(self.sensor_ids):
            if pre & (1 << i):
                self.network.send_message(0, bytes([0x80, nid]))
                self.granted.append((0x80, nid))
            elif start & (1 << i):
                self.network.send_message(0, bytes([0x01, nid]))
                self.granted.append((0x01, nid))

    def sdo(self, index: int, sub: int) -> Any:
        value = super().sdo(index, sub)
        if (index, sub) == (PROC, STATE):  # in the poll loop: grant what the master asks for
            self.grant()
        return value


@pytest.mark.slow
def test_a_managed_master_sends_no_nmt_and_a_plc_that_is_nmt_master_runs_a_whole_alignment() -> None:
    config = fast_config(nmt_startup=0)
    with service(config, plc_starts_nodes=True) as s:
        plc = s.plc
        assert isinstance(plc, NmtMasterPlc)
        plc.granted.clear()
        assert plc.sdo(0x1F80, 0) == 0
        assert plc.abort_code(0x1F80, 0, 1) == LOCAL_CONTROL  # the role is the service's configuration
        wait_until(lambda: all(plc.sdo(0x3003, i) == 0x05 for i in (1, 2, 3, 4)), "the PLC started the sensors",
                   timeout_s=20)
        assert plc.run(FULL_CAL, Technician(plc.network), timeout_s=240) == DONE, plc.sdo(PROC, 9)
        _wait_measuring(plc)
        _assert_truth(plc, s.master)
        # storing the calibrations needed PRE-OPERATIONAL: the master asked, the PLC granted, and back
        assert {nid for cmd, nid in plc.granted if cmd == 0x80} == {1, 2, 3, 4}
        assert {nid for cmd, nid in plc.granted if cmd == 0x01} == {1, 2, 3, 4}
        assert (plc.sdo(SERVICE, NMT_PRE), plc.sdo(SERVICE, NMT_OP)) == (0, 0)
        # the master never sent an NMT command (the PLC's own are not echoed to it on this bus)
        nmt = [d for c, d in plc.capture.snapshot() if c == 0x000]
        assert nmt == [], nmt
        # and node 0x10 waited for the PLC's NMT start: its first heartbeats said PRE-OPERATIONAL
        hb = [d[0] for c, d in plc.capture.snapshot() if c == 0x710 and len(d) == 1]
        assert hb[0] in (0x00, 0x7F) and 0x7F in hb and hb[-1] == 0x05


def test_a_managed_master_refuses_nmt_calls_of_its_own() -> None:
    from toecan.master import AlignmentMaster
    from toecan.master.errors import ConfigError

    bus = can.Bus(interface="virtual", channel=f"test-managed-{time.monotonic_ns()}")
    master = AlignmentMaster(bus, config=fast_config(nmt_startup=0), own_bus=True)
    try:
        master.start(wait=False)
        with pytest.raises(ConfigError, match="managed device"):
            master.nmt_start()
    finally:
        master.close()


def test_nmt_startup_other_than_bit_0_is_refused_not_ignored() -> None:
    from toecan.master.errors import ConfigError

    for bad in (2, 0x0F, -1, True):
        with pytest.raises(ConfigError, match="0x1F80"):
            MasterConfig(nmt_startup=bad)
    assert MasterConfig().nmt_master and not MasterConfig(nmt_startup=0).nmt_master


# ------------------------------------------------------------------ a sensor replaced
@pytest.mark.slow
def test_a_replaced_sensor_is_configured_again_and_counts_as_not_calibrated() -> None:
    with service(fast_config()) as s:
        plc, master = s.plc, s.master
        # the four calibrated first (the calibration step alone: the measurement after it is not what this is about)
        assert plc.run(CALIBRATE, Technician(plc.network)) == DONE, plc.sdo(PROC, 9)
        assert plc.sdo(WSTATUS, 1) & 0x06 == 0x06  # configured, calibrated
        assert master.needs_calibration() == ()
        boots = master.node("FL").boots
        # FL's sensor swapped for a new one (its own memory: no calibration); it boots on the same node id
        s.sims["FL"].stop()
        s.sims["FL"] = SimulatedSensors(interface="virtual", channel=s.channel, wheels="FL", grade="navigation",
                                        seed=5).start()
        wait_until(lambda: master.node("FL").boots > boots and master.node("FL").configured,
                   "FL booted and configured again", timeout_s=30)
        status: list[int] = []
        try:
            wait_until(lambda: status.append(plc.sdo(WSTATUS, 1)) or status[-1] & 0x07 == 0x03,
                       "FL alive, configured, not calibrated", timeout_s=20)
        except AssertionError as exc:
            raise AssertionError(f"{exc}: 0x3002 sub1 read {sorted(set(status))}") from None
        assert master.needs_calibration() == ("FL",)
        # FULL calibrates only the new sensor: its prompts name FL alone (bit 0)
        plc.prompts.clear()
        assert plc.run(FULL, Technician(plc.network)) == DONE, plc.sdo(PROC, 9)
        place = [mask for _, code, mask, _, _ in plc.prompts if code == 1]
        assert place == [0x01], plc.prompts


def test_a_socketcan_reconnect_waits_for_the_interface_to_exist_and_be_up(tmp_path: Any) -> None:
    import errno

    from toecan.master.core import require_link_up

    with pytest.raises(OSError) as exc:
        require_link_up("can9", str(tmp_path))
    assert exc.value.errno == errno.ENODEV
    (tmp_path / "can0").mkdir()
    (tmp_path / "can0" / "flags").write_text("0x80\n")  # IFF_NOARP, not IFF_UP
    with pytest.raises(OSError) as exc:
        require_link_up("can0", str(tmp_path))
    assert exc.value.errno == errno.ENETDOWN
    (tmp_path / "can0" / "flags").write_text("0xc1\n")  # IFF_UP | IFF_RUNNING | IFF_NOARP
    require_link_up("can0", str(tmp_path))


def test_a_send_that_finds_the_bus_gone_reports_it_once() -> None:
    from toecan.master import AlignmentMaster

    bus = can.Bus(interface="virtual", channel=f"test-send-lost-{time.monotonic_ns()}")
    master = AlignmentMaster(bus, config=fast_config(), own_bus=True)
    events: list[MasterEvent] = []
    master.on_event(events.append)
    try:
        master.bus_failed(can.CanOperationError("transmit buffer full"))  # a passing error: not a lost bus
        assert master.bus_ok
        master.bus_failed(can.CanOperationError("Cannot operate on a closed bus"))
        master.bus_failed(OSError(19, "No such device"))
        assert not master.bus_ok
        assert [e.kind for e in events] == [EventKind.BUS_LOST]
    finally:
        master.close()


@pytest.mark.parametrize("exc,gone", [
    (can.CanOperationError("Failed to receive: Network is down", 100), True),  # socketcan, interface down
    (can.CanOperationError("Failed to transmit: No such device", 19), True),  # adapter unplugged
    (can.CanOperationError("Failed to transmit: No buffer space available", 105), False),  # a full queue
    (can.CanOperationError("Cannot operate on a closed bus"), True),
])
def test_python_cans_wrapped_socket_errors_say_whether_the_bus_is_gone(exc: Exception, gone: bool) -> None:
    from toecan.master.ingest import Ingest

    assert Ingest._bus_gone(exc) is gone


@pytest.mark.parametrize("changes,text", [
    ({"plc_heartbeat_ms": 500}, "needs plc_node_id"),
    ({"plc_node_id": 1, "plc_heartbeat_ms": 500}, "wheel sensor's or the master's"),
    ({"plc_node_id": 0x10, "plc_heartbeat_ms": 500}, "wheel sensor's or the master's"),
    ({"reconnect_min_s": 5.0, "reconnect_max_s": 1.0}, "must not exceed"),
])
def test_service_settings_are_checked(changes: dict[str, Any], text: str) -> None:
    from toecan.master.errors import ConfigError

    with pytest.raises(ConfigError, match=text):
        MasterConfig(**changes)


def test_sensors_running_before_the_master_are_adopted_even_when_the_first_probe_goes_unanswered(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A service started after the sensors gets no boot-up from them; an SDO probe answered late (UML, a loaded
    machine) used to leave them unconfigured for good. Their heartbeats now bring the adoption back."""
    from toecan.master import AlignmentMaster
    from toecan.master.supervision import NodeLink

    channel = f"test-adopt-{time.monotonic_ns()}"
    with SimulatedSensors(interface="virtual", channel=channel, grade="navigation", seed=1):
        time.sleep(0.5)  # booted and heard before the master exists
        probes: list[str] = []
        monkeypatch.setattr(NodeLink, "probe", lambda self, timeout_s=0.3: probes.append(self.wheel) or False)
        master = AlignmentMaster(can.Bus(interface="virtual", channel=channel), config=fast_config(), own_bus=True)
        try:
            master.start(wait=True, timeout_s=30)  # NodeNotFoundError before: no boot-up was coming
            assert len(probes) <= len(WHEELS)  # at most one unanswered probe each (heard: no probe at all)
            assert all(master.node(w).configured for w in WHEELS)
        finally:
            master.close()
