"""The caster sweep step (issue 15): its slips on the simulator, and a lift controller driving it by SDO.

The sweep's accuracy against the truth is asserted on the demo's shared run (tests/test_demo.py); here one
rig is set up once (calibrate, zero, mount, runout) and swept with a technician who slips in each way the
step must catch, and a second rig runs the sweep as a PLC does: command 9, the prompts, 0x3027's live
"stop, you are there", the results in 0x3020-0x3026 and in TPDO4 (0x490).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import cantools
import pytest

from test_master_device import DBC, NA, Technician, rig
from test_master_rig import Rig
from toecan import protocol as p
from toecan.master import (
    CasterPlan,
    Instruction,
    MasterConfig,
    NotCentredError,
    SensorMovedError,
    SettleTimeoutError,
    SimOperator,
    TurnTooSmallError,
)
from toecan.master.device import ERROR_CODES
from toecan.master.operator import Action
from toecan.testing import wait_until

pytestmark = pytest.mark.slow

PLAN = CasterPlan(rest_timeout_s=6.0)


@pytest.fixture(scope="module")
def mounted(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    """Calibrated, zeroed, mounted and runout-compensated once for the module's sweeps."""
    r = Rig(tmp_path_factory.mktemp("caster"))
    try:
        r.master.run_procedure()
        yield r
    finally:
        r.close()


def _operator(r: Rig, **kw: object) -> SimOperator:
    op = SimOperator(r.master, turn_s=0.5, transfer_s=0.5, mount_s=0.5, roll_s=0.5, steer_s=0.6, head_s=0.2,
                     **kw)  # type: ignore[arg-type]
    r.master.operator = op
    return op


def test_a_turn_too_small_names_the_inner_wheel(mounted: Rig) -> None:
    op = _operator(mounted, steer_short_deg=3.0)  # stops each turn at 7° of the 10° asked
    with pytest.raises(TurnTooSmallError, match=r"left turn reached \+[67]\.\d+° at FL; \+10° was asked") as exc:
        mounted.master.caster(PLAN)
    assert exc.value.wheel == "FL" and ERROR_CODES[exc.value.code] == p.MasterErrorCode.TURN_TOO_SMALL
    assert [i.action for i in op.performed[:3]] == [Action.LOCK_BRAKE, Action.LOCK_HEADS, Action.STEER]
    assert mounted.master.procedure.sweep_state.phase == p.SweepPhase.FAILED
    _recentre(mounted)


def test_a_sweep_that_does_not_return_to_centre(mounted: Rig) -> None:
    _operator(mounted, centre_miss_deg=2.0)
    with pytest.raises(NotCentredError, match=r"ended \+[12]\.\d+° from its centre pose") as exc:
        mounted.master.caster(PLAN)
    assert exc.value.wheel == "FL" and ERROR_CODES[exc.value.code] == p.MasterErrorCode.NOT_CENTRED
    _recentre(mounted)


def test_rear_sensors_that_moved_end_the_sweep(mounted: Rig) -> None:
    class Bumps(SimOperator):
        def perform(self, instruction: Instruction) -> None:
            super().perform(instruction)
            if instruction.action is Action.STEER and instruction.angle_deg > 0:
                m = mounted.master
                m.sdo_write("RL", p.SimObject.ACTION, p.SimActionSub.ANGLE, "f", 0.3)
                m.sdo_write("RL", p.SimObject.ACTION, p.SimActionSub.DURATION, "f", 0.3)
                m.sdo_write("RL", p.SimObject.ACTION, p.SimActionSub.ACTION, "B", int(p.SimAction.BUMP))
                time.sleep(0.5)

    mounted.master.operator = Bumps(mounted.master, steer_s=0.6, head_s=0.2)
    with pytest.raises(SensorMovedError, match="rear sensor's heading changed by .* the vehicle moved") as exc:
        mounted.master.caster(PLAN)
    assert exc.value.wheel == "RL" and ERROR_CODES[exc.value.code] == p.MasterErrorCode.SENSOR_MOVED
    _recentre(mounted)


def test_a_wheel_not_at_rest_in_time(mounted: Rig) -> None:
    class KeepsTurning(SimOperator):
        def perform(self, instruction: Instruction) -> None:
            if instruction.action is not Action.STEER:
                return super().perform(instruction)
            for w in ("FL", "FR"):  # a slow turn: the wheels are still moving when they should be at rest
                m = mounted.master
                m.sdo_write(w, p.SimObject.STEERING, p.SteeringSub.STEERED_WHEEL, "B", 1)
                m.sdo_write(w, p.SimObject.ACTION, p.SimActionSub.ANGLE, "f", 10.0)
                m.sdo_write(w, p.SimObject.ACTION, p.SimActionSub.DURATION, "f", 12.0)
                m.sdo_write(w, p.SimObject.ACTION, p.SimActionSub.ACTION, "B", int(p.SimAction.STEER))
            # let go in the fast part of the minimum-jerk motion (~0.9°/s at 3 s): its slow start keeps a
            # 1.5 s window "still" for its first ~1 s, and a reading published late under load showed that
            # moment as rest, a pose 0.07° from the centre (TurnTooSmallError instead of this timeout)
            time.sleep(3.0)
            return None

    mounted.master.operator = KeepsTurning(mounted.master, steer_s=0.6, head_s=0.2)
    # (not reached: no reading ever showed them at rest; not held: one did, and the window the pose was
    # to be taken from was in motion again — a slow turn passes through a moment that looks still)
    with pytest.raises(SettleTimeoutError,
                       match=r"the wheels at rest \(left\) not (reached|held for a pose) within 2 s") as exc:
        mounted.master.caster(CasterPlan(rest_timeout_s=2.0))
    assert ERROR_CODES[exc.value.code] == p.MasterErrorCode.NOT_STILL
    assert "FL: " in str(exc.value) and "FR: " in str(exc.value)
    # and it was true: the wheels were still on their way when the step gave up
    assert mounted.master.sdo_read("FL", p.SimObject.ACTION, p.SimActionSub.STATE, "B") == p.SimActionState.MOVING
    _recentre(mounted, wait_s=25.0)


def _recentre(r: Rig, wait_s: float = 2.0) -> None:
    """Steer back to straight ahead and unlock the heads, as the technician does after a failed sweep."""
    op = SimOperator(r.master, steer_s=0.5, head_s=0.2, timeout_margin_s=wait_s + 10.0)
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:  # a motion still running: the sim refuses a new one until it ends
        try:
            op.perform(Instruction(Action.STEER, ("FL", "FR"), 0.0))
            break
        except Exception:
            time.sleep(0.5)
    op.perform(Instruction(Action.UNLOCK_HEADS, ("FL", "FR"), 0.0))


# ------------------------------------------------------------------ a lift controller drives it
class SweepTechnician(Technician):
    """The PLC's technician for the sweep's prompts too: steering (13), heads (14, 15), brakes (0x18)."""

    def __init__(self, network: object, plc: object) -> None:
        super().__init__(network)  # type: ignore[arg-type]
        self.plc = plc
        self.at_target: list[tuple[float, float, int]] = []

    def do(self, code: int, mask: int, angle_deg: float) -> None:
        if code == p.PromptCode.LOCK_BRAKE:
            return  # the simulated wheels do not roll
        if code in (p.PromptCode.LOCK_HEAD, p.PromptCode.UNLOCK_HEAD):
            for w in ("FL", "FR"):
                node = self.sensors[w]
                node.sdo[0x5F00][3].raw = 0.3
                node.sdo[0x5F00][1].raw = code
            self._wait(("FL", "FR"))
            return
        if code == p.PromptCode.STEER:
            named = 1 if mask & 1 else 2
            for w in ("FL", "FR"):
                node = self.sensors[w]
                node.sdo[0x5F06][5].raw = named
                node.sdo[0x5F00][2].raw = angle_deg
                node.sdo[0x5F00][3].raw = 1.0
            for w in ("FL", "FR"):
                self.sensors[w].sdo[0x5F00][1].raw = code
            self._wait(("FL", "FR"))
            # the PLC watches 0x3027 sub5 until it says "stop, you are there" (the live steer angle lags the bus)
            deadline = time.monotonic() + 10.0
            while self.plc.sdo(0x3027, 5) != 1 and time.monotonic() < deadline:  # type: ignore[attr-defined]
                time.sleep(0.05)
            live = self.plc.sdo(0x3027, 3 if named == 1 else 4)  # type: ignore[attr-defined]
            self.at_target.append((angle_deg, live, self.plc.sdo(0x3027, 5)))  # type: ignore[attr-defined]
            return
        super().do(code, mask, angle_deg)

    def _wait(self, wheels: tuple[str, ...]) -> None:
        deadline = time.monotonic() + 15
        for w in wheels:
            while (state := self.sensors[w].sdo[0x5F00][4].raw) != 0:
                assert state < 0x80 and time.monotonic() < deadline, f"simulated action refused or stuck: {state:#x}"
                time.sleep(0.05)


def test_a_lift_controller_drives_the_caster_sweep_by_sdo() -> None:
    db = cantools.database.load_file(DBC)
    # 10 heartbeat periods before a wheel is lost: a loaded 2-core machine stalls processes for up to a second
    config = MasterConfig.quick(lost_after_periods=10.0)
    with rig(config) as r:
        plc = r.plc
        assert plc.sdo(0x3020, 1) == NA and plc.sdo(0x3026, 0) == 0 and plc.sdo(0x3027, 8) == 0
        tech = SweepTechnician(plc.network, plc)
        assert plc.run(0x06, tech) == 3, f"{plc.sdo(0x3000, 6):#06x} {plc.sdo(0x3000, 9)}"  # FULL first
        plc.prompts.clear()
        plc.write(0x3027, 6, 12)  # the next sweep ±12°
        assert plc.run(p.ProcedureCommand.CASTER, tech) == 3, f"{plc.sdo(0x3000, 6):#06x} {plc.sdo(0x3000, 9)}"
        assert (plc.sdo(0x3000, 4), plc.sdo(0x3000, 5)) == (p.ProcedureStep.CASTER, 100)
        codes = [(c, mask, a) for _, c, mask, a, _ in plc.prompts]
        assert codes == [(0x18, 0b11, 0.0), (14, 0b11, 0.0), (13, 0b01, 12.0), (13, 0b10, -12.0), (13, 0b11, 0.0),
                         (15, 0b11, 0.0)]
        # "stop, you are there": after each turn 0x3027 said so, with the live steer angle of the named wheel
        assert [(a, s) for a, _, s in tech.at_target] == [(12.0, 1), (-12.0, 1), (0.0, 1)]
        assert all(abs(live - a) < 0.5 for a, live, _ in tech.at_target), tech.at_target
        assert (plc.sdo(0x3027, 1), plc.sdo(0x3027, 7), plc.sdo(0x3027, 8)) == (p.SweepPhase.DONE, 2, 1)
        # the results: SDO, TPDO4 and the Python result agree; valid, near the demo vehicle's truth
        assert plc.sdo(0x3026, 0) == 0xFF  # caster, SAI, included angle, cross: valid; toe-out on turns: not at 12°
        caster = r.master.procedure.last_caster
        assert caster is not None
        s = caster.steering
        for sub, w in ((1, "FL"), (2, "FR")):
            assert plc.sdo(0x3020, sub) == round(s.value("caster_deg", w) / 0.001)
            assert plc.sdo(0x3021, sub) == round(s.value("sai_deg", w) / 0.001)
            assert plc.sdo(0x3022, sub) == round(s.value("included_angle_deg", w) / 0.001)
            assert 0 < plc.sdo(0x3025, sub) < 500  # 1σ under 0.5°
        assert plc.sdo(0x3020, 1) == pytest.approx(5900, abs=100) and plc.sdo(0x3021, 2) == pytest.approx(12500, abs=100)
        assert plc.sdo(0x3023, 1) == pytest.approx(plc.sdo(0x3020, 1) - plc.sdo(0x3020, 2), abs=1)
        assert plc.sdo(0x3024, 1) == NA and plc.sdo(0x3025, 9) == NA
        time.sleep(0.3)
        frames = [d for c, d in plc.capture.snapshot() if c == 0x490]
        tpdo = db.decode_message(0x490, frames[-1], decode_choices=False)
        assert round(tpdo["CasterFL"] / 0.001) == plc.sdo(0x3020, 1) and round(tpdo["SaiFR"] / 0.001) == plc.sdo(0x3021, 2)
        # a new sweep clears the results until it is done; an abort leaves them not available
        plc.write(0x3000, 1, p.ProcedureCommand.CASTER)
        plc.wait_state({2})  # the brake prompt
        wait_until(lambda: plc.sdo(0x3026, 0) == 0, "the steering validity cleared (the next result set)", 5.0)
        assert plc.sdo(0x3020, 1) == NA and plc.sdo(0x3027, 1) == p.SweepPhase.PREPARING
        plc.write(0x3000, 1, 0x10)
        assert plc.wait_state({0x80}) == 0x80 and plc.sdo(0x3000, 6) == p.MasterErrorCode.ABORTED
        assert plc.sdo(0x3027, 1) == p.SweepPhase.FAILED and plc.sdo(0x3020, 1) == NA
        assert threading.active_count() < 100
