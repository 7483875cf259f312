"""An IMU fault during a step (issue 14): the step fails at once, naming the wheel and the reason, not after its
timeout; a RETRY while the fault lasts fails again at once, a RETRY once it has cleared goes on.

The lift controller and the technician are plain canopen ``RemoteNode``s built from eds/toe_master.eds and
eds/toe_sensor_sim.eds (the fault is switched on and off with the simulation's 0x5F00 sub1 = 7 / 8); toecan code
only sets up the simulated sensors and the master.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from dataclasses import dataclass

import can
import canopen

from test_master_device import (
    ABORT, CMD, DONE, ERR_CODE, ERR_TEXT, ERR_WHEEL, ERROR, MASTER_EDS, MOUNT, P_ACK, P_CODE, P_SEQ, P_TEXT,
    P_WHEELS, PROC, PROMPT, RESET, STATE, WAITING, WHEEL_SEL, ZERO, Capture, Plc, Technician,
)
from test_master_rig import fast_config
from toecan.calibration import sensor_frame
from toecan.master import AlignmentMaster
from toecan.master.device import MasterDevice
from toecan.master.liftcontroller import LiftControllerOperator
from toecan.sim import GRADES
from toecan.simnode import SimulatedSensors
from toecan.testing import wait_until

STEP_TIMEOUT_S = 300.0  # far beyond every wait below: a step that waits its timeout out fails this test
PROMPT_WAIT_S = 60.0  # a generous guard for "at once" on a loaded machine, still well inside the step timeout
RETRY, IMU_FAULT_CODE, RETRY_OFFERED = 0x12, 0x010A, 0x80
INJECT_FAULT, CLEAR_FAULT = 7, 8
FR_SUB, FR_BIT = 2, 0b0010


@dataclass
class Lift:
    master: AlignmentMaster
    plc: Plc
    tech: Technician

    def fault(self, on: bool) -> None:
        self.tech.sensors["FR"].sdo[0x5F00][1].raw = INJECT_FAULT if on else CLEAR_FAULT

    def prompt(self, after_seq: int, timeout_s: float = PROMPT_WAIT_S) -> tuple[int, int, int, str]:
        """The next open prompt after ``after_seq``: sequence, code, wheels, text."""
        def open_prompt() -> tuple[int, int, int, str] | None:
            if self.plc.sdo(PROC, STATE) != WAITING:
                return None
            seq = self.plc.sdo(PROMPT, P_SEQ)
            if seq <= after_seq or not self.plc.sdo(PROMPT, P_CODE):
                return None
            return seq, self.plc.sdo(PROMPT, P_CODE), self.plc.sdo(PROMPT, P_WHEELS), self.plc.sdo(PROMPT, P_TEXT)
        return wait_until(open_prompt, f"a prompt after {after_seq}", timeout_s, poll_s=0.05)

    def start_mount_with_fr_faulted(self) -> int:
        """MOUNT all four; while the technician mounts them FR's IMU fails; returns the prompt sequence acked."""
        before = int(self.plc.sdo(PROMPT, P_SEQ))
        self.plc.write(PROC, WHEEL_SEL, 0)
        self.plc.write(PROC, CMD, MOUNT)
        seq, code, mask, _ = self.prompt(before)
        assert code == 4, code  # mount
        self.tech.do(code, mask, 0.0)
        self.fault(True)
        wait_until(lambda: "IMU fault" in self.master.reading().wheels["FR"].reasons, "FR refused as IMU fault", 30)
        self.plc.write(PROMPT, P_ACK, seq)
        return seq


@contextlib.contextmanager
def lift() -> Iterator[Lift]:
    channel = f"test-imu-fault-{time.monotonic_ns()}"
    g = GRADES["navigation"]
    config = fast_config(arw_deg_per_rt_h=g.arw_deg_per_rt_h, bias_prior_deg_per_h=g.turn_on_bias_deg_per_h,
                         sdo_timeout_s=5.0, step_timeout_s=STEP_TIMEOUT_S, sync_hz=25.0)
    with contextlib.ExitStack() as stack:
        sims = SimulatedSensors(interface="virtual", channel=channel, grade="navigation", seed=0).start()
        stack.callback(sims.stop)
        network = canopen.Network()
        network.connect(interface="virtual", channel=channel)
        stack.callback(network.disconnect)
        tech = Technician(network)
        for w, node in tech.sensors.items():  # each sensor holds its true calibration, as after a calibration
            frame = sensor_frame(sims.sensor(w).k_true)
            for sub, v in enumerate([*frame.k, *frame.i, 0.001], start=1):
                node.sdo[0x2200][sub].raw = float(v)
            node.sdo[0x2200][8].raw = 1
        remote = canopen.RemoteNode(0x10, MASTER_EDS)
        remote.sdo.RESPONSE_TIMEOUT = 2.0
        network.add_node(remote)
        bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=True)
        master = AlignmentMaster(bus, config=config, own_bus=True)
        stack.callback(master.close)
        master.start()
        device = MasterDevice(master).start()
        stack.callback(device.stop)
        master.operator = LiftControllerOperator(device)
        plc = Plc(network, remote, Capture(set()))
        yield Lift(master, plc, tech)


def test_an_imu_fault_during_a_step_fails_it_at_once_and_a_retry_after_it_cleared_goes_on() -> None:
    with lift() as lf:
        plc = lf.plc
        assert plc.run(ZERO, lf.tech) == DONE, plc.sdo(PROC, ERR_TEXT)

        # 1. the fault while the master waits for valid readings: a redo offer at once, naming FR and why
        seq = lf.start_mount_with_fr_faulted()
        seq, code, mask, text = lf.prompt(seq)
        assert code == RETRY_OFFERED and mask == FR_BIT, (code, mask, text)
        assert text.startswith("FR: IMU fault during the wait for valid readings") and "status bit 3" in text, text
        assert plc.sdo(PROC, STATE) == WAITING
        # RETRY while the fault lasts: offered again at once (it does not wait for the step timeout either)
        plc.write(PROC, CMD, RETRY)
        seq, code, mask, text = lf.prompt(seq)
        assert code == RETRY_OFFERED and mask == FR_BIT and text.startswith("FR: IMU fault"), (code, text)
        # ABORT: the command ends in error 0x010A, wheel FR, the text saying so
        plc.write(PROC, CMD, ABORT)
        assert plc.wait_state({DONE, ERROR}, PROMPT_WAIT_S) == ERROR
        assert (plc.sdo(PROC, ERR_CODE), plc.sdo(PROC, ERR_WHEEL)) == (IMU_FAULT_CODE, FR_SUB)
        assert plc.sdo(PROC, ERR_TEXT).startswith("FR: IMU fault"), plc.sdo(PROC, ERR_TEXT)
        plc.write(PROC, CMD, RESET)
        lf.fault(False)

        # 2. the same fault, cleared while the offer is open: RETRY goes on and the step ends done
        seq = lf.start_mount_with_fr_faulted()
        seq, code, mask, _ = lf.prompt(seq)
        assert code == RETRY_OFFERED and mask == FR_BIT
        lf.fault(False)
        wait_until(lambda: not lf.master._engine.tracks["FR"].fault, "FR's samples without the fault bit", 30)
        plc.write(PROC, CMD, RETRY)
        assert plc.wait_state({DONE, ERROR}, STEP_TIMEOUT_S / 2) == DONE, plc.sdo(PROC, ERR_TEXT)
        assert plc.sdo(PROC, ERR_CODE) == 0
        assert lf.master.reading().wheels["FR"].valid
