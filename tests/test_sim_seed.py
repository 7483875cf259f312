"""--seed reproduces the simulation: the unit, the noise and the truth are a function of the seed, not of thread timing.

A real-time node reads its simulator at tick times and the technician acts
when an SDO request arrives, so the same seeded job reads the same span in
other chunks and moves each action by a fraction of a sample period. That may
move a sample (which one a motion starts at), never the unit, the truth or
the noise: these tests replay one job with different chunking and action
jitter and compare.
"""

from __future__ import annotations

import numpy as np
import pytest

from toecan.sim import SampleBlock, SimulatedSensor, Vehicle
from toecan.simnode import SimulatedSensorNode

def job(grade: str, seed: int, chunk_s: float, jitter_s: float) -> tuple[SimulatedSensor, SampleBlock]:
    """Platform, two turns, fixture, mount, roll; read in chunks of ``chunk_s``, each action ``jitter_s`` late."""
    s = SimulatedSensor(grade, seed=np.random.SeedSequence([seed, 1]))
    blocks: list[SampleBlock] = []
    t = 0.0

    def read_to(until: float) -> None:
        nonlocal t
        while t < until - 1e-12:
            t = min(until, t + chunk_s)
            blocks.append(s.read_until(t))

    v = Vehicle.demo()
    for at, act in ((0.5, lambda: s.place_on_platform(0.0, duration_s=1.0)),
                    (3.0, lambda: s.turn(90.0, 1.0)),
                    (6.0, lambda: s.turn(-180.0, 1.0)),
                    (9.0, lambda: s.place_in_fixture(duration_s=1.0)),
                    (12.0, lambda: v.mount(s, "FL", duration_s=1.0)),
                    (15.0, lambda: s.roll_wheel(180.0, 1.0))):
        read_to(at + jitter_s)
        act()
    read_to(19.0)
    return s, SampleBlock.concat(blocks)


@pytest.mark.parametrize("grade", ["navigation", "industrial", "consumer"])
def test_the_same_seed_gives_the_same_unit_truth_and_noise_whatever_the_chunks(grade: str) -> None:
    a, ra = job(grade, 3, chunk_s=0.04, jitter_s=0.0)
    b, rb = job(grade, 3, chunk_s=0.07, jitter_s=0.0)  # another node's tick times
    assert np.array_equal(a.R_SG, b.R_SG) and np.array_equal(a.scale_factor_matrix, b.scale_factor_matrix)
    assert np.array_equal(a.accel_bias_g, b.accel_bias_g)
    assert a.wheel_truth == b.wheel_truth
    assert np.array_equal(ra.t_s, rb.t_s)
    assert np.abs(ra.euler_deg - rb.euler_deg).max() < 1e-9
    assert np.abs(ra.accel_g - rb.accel_g).max() < 1e-12


@pytest.mark.parametrize("grade", ["navigation", "industrial", "consumer"])
def test_acting_a_fraction_of_a_sample_period_later_changes_nothing(grade: str) -> None:
    """A node acts between its ticks: 0.4 sample periods after a sample is that sample's time, for truth and noise."""
    a, ra = job(grade, 3, chunk_s=0.04, jitter_s=0.0)
    b, rb = job(grade, 3, chunk_s=0.07, jitter_s=0.004)
    assert np.array_equal(ra.t_s, rb.t_s) and np.array_equal(ra.stationary_truth, rb.stationary_truth)
    assert np.abs(ra.euler_deg - rb.euler_deg).max() < 1e-9
    assert np.abs(ra.accel_g - rb.accel_g).max() < 1e-12
    assert np.allclose(a.error_rotvec_deg, b.error_rotvec_deg, rtol=0, atol=1e-12)


# the physical effect of acting 1.37 samples later: the gyro bias is integrated in the old orientation that much
# longer at each of the six actions (b·Δt·|ΔR|); the turn-on bias 1σ of each grade bounds it
@pytest.mark.parametrize(("grade", "bound_deg"), [("navigation", 2e-5), ("industrial", 1e-3), ("consumer", 3e-3)])
def test_a_late_action_moves_the_samples_by_physics_alone(grade: str, bound_deg: float,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    original = SimulatedSensor.__init__

    def unquantised(self: SimulatedSensor, *args: object, **kw: object) -> None:
        kw["quantize"] = False
        original(self, *args, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(SimulatedSensor, "__init__", unquantised)
    a, ra = job(grade, 3, chunk_s=0.04, jitter_s=0.0)
    b, rb = job(grade, 3, chunk_s=0.07, jitter_s=0.0137)  # other tick times, every action 1.37 samples later
    # the unit and the truth do not move
    assert np.array_equal(a.R_SG, b.R_SG) and np.array_equal(a.accel_bias_g, b.accel_bias_g)
    assert a.wheel_truth == b.wheel_truth and np.allclose(a.R_WS, b.R_WS, atol=1e-12)
    # the noise does not either: at rest between the motions the samples agree but for that small physics
    rest = ra.stationary_truth & rb.stationary_truth
    diff = np.abs(ra.euler_deg[rest] - rb.euler_deg[rest])
    diff[:, [0, 2]] = np.minimum(diff[:, [0, 2]], 360.0 - diff[:, [0, 2]])
    assert diff.max() < bound_deg, diff.max()
    assert np.abs(ra.accel_g[rest] - rb.accel_g[rest]).max() < 1e-12


def test_another_seed_gives_another_unit_and_noise() -> None:
    a, ra = job("industrial", 3, 0.04, 0.0)
    b, rb = job("industrial", 4, 0.04, 0.0)
    assert not np.array_equal(a.R_SG, b.R_SG)
    assert not np.array_equal(ra.euler_deg, rb.euler_deg)


def test_a_simulated_node_draws_its_unit_from_seed_and_node_id_only() -> None:
    n1 = SimulatedSensorNode(1, "FL", grade="industrial", seed=5, sample_thread=False)
    n2 = SimulatedSensorNode(1, "FL", grade="industrial", seed=5, sample_thread=False)
    n3 = SimulatedSensorNode(2, "FL", grade="industrial", seed=5, sample_thread=False)
    assert np.array_equal(n1.sensor.R_SG, n2.sensor.R_SG)
    assert np.array_equal(n1.sensor.gyro_bias_deg_per_h, n2.sensor.gyro_bias_deg_per_h)
    assert not np.array_equal(n1.sensor.R_SG, n3.sensor.R_SG)
