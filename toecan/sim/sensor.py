"""A simulated wheel sensor: a world (where its housing is) and an IMU (what it reports), on one clock.

``SimulatedSensor`` composes ``toecan.sim.world.World`` (places, the
technician's actions, the wheel's truth) with ``toecan.sim.imu.ImuModel``
(misalignment, biases, ARW, scale factor, accelerometer, quantisation,
faults); see those modules for each side's model.

Time. Samples lie on a fixed grid ``t = k / rate_hz`` (k = 1, 2, …). ``read``
and ``read_until`` return grid samples; ``advance`` lets time pass without any.
Random numbers come from separate seeded streams per quantity, so reading the
same span in different chunk sizes gives the same samples, and the world's
choices never shift the IMU's noise.
"""

from __future__ import annotations

import functools
import math
import threading
from typing import Any, Callable, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toecan.geometry import matrix_to_euler
from toecan.sim.grades import ImuGrade, get_grade
from toecan.sim.imu import ImuModel
from toecan.sim.motion import Place, PlatformPlace, heading_deg_of, place_from_dict, rotvec_to_matrix
from toecan.sim.samples import SampleBlock
from toecan.sim.world import World, WheelTruth, check_number

__all__ = ["SimulatedSensor"]

Array = NDArray[np.float64]
_T = TypeVar("_T")


def _rotation(name: str, R: ArrayLike) -> Array:
    try:
        M = np.array(R, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 3×3 rotation matrix") from None
    if M.shape != (3, 3) or not np.isfinite(M).all():
        raise ValueError(f"{name} must be a finite 3×3 rotation matrix, got shape {M.shape}")
    if np.abs(M.T @ M - np.eye(3)).max() > 1e-6 or np.linalg.det(M) < 0:
        raise ValueError(f"{name} is not a proper rotation matrix (RᵀR ≠ I or det < 0)")
    return M


def _seed_sequence(seed: "int | np.random.SeedSequence | None", rng: "np.random.Generator | None") -> np.random.SeedSequence:
    if seed is not None and rng is not None:
        raise ValueError("give seed or rng, not both")
    if rng is not None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy Generator, got {type(rng).__name__}")
        return np.random.SeedSequence(rng.integers(0, 2**63, size=4).tolist())
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return np.random.SeedSequence(None if seed is None else int(seed))


def _locked(method: Callable[..., _T]) -> Callable[..., _T]:
    """Serialise a public method: a node may act (SDO thread) and sample (timer thread) concurrently."""

    @functools.wraps(method)
    def wrapper(self: "SimulatedSensor", *args: Any, **kwargs: Any) -> _T:
        with self._lock:
            return method(self, *args, **kwargs)

    return wrapper


class SimulatedSensor:
    """One simulated wheel sensor (housing + gyro/accelerometer + fusion output), seeded.

    Starts at time 0 lying level on the platform, heading 0, powered on. See
    ``toecan.sim.imu`` for the error model. All angles in degrees, times in
    seconds (simulated time: the caller maps wall clock to it).
    """

    def __init__(
        self,
        grade: "str | ImuGrade" = "consumer",
        *,
        seed: "int | np.random.SeedSequence | None" = None,
        rng: "np.random.Generator | None" = None,
        R_SG: ArrayLike | None = None,
        misalignment_deg: float | None = None,
        scale_factor_matrix: ArrayLike | None = None,
        accel_matrix: ArrayLike | None = None,
        rate_hz: float | None = None,
        quantize: bool = True,
        latitude_deg: float | None = None,
        place: Place | None = None,
        name: str = "sensor",
    ) -> None:
        self._lock = threading.RLock()
        self.grade: ImuGrade = get_grade(grade)
        self.name = str(name)
        self.rate_hz = check_number("rate_hz", self.grade.rate_hz if rate_hz is None else rate_hz, lo=1e-3)
        self.quantize = bool(quantize)
        self.latitude_deg = None if latitude_deg is None else check_number("latitude_deg", latitude_deg, lo=-90, hi=90)
        ss = _seed_sequence(seed, rng)
        c_construct, c_power, c_gyro, c_output, c_accel, c_actions = ss.spawn(6)
        rc = np.random.default_rng(c_construct)

        # Physical properties of this unit: fixed at manufacture, survive power cycles.
        mis = self.grade.misalignment_deg if misalignment_deg is None else check_number("misalignment_deg", misalignment_deg, lo=0)
        draw = rc.standard_normal(3)  # drawn even when given, so other draws don't shift
        R_SG_unit = _rotation("R_SG", R_SG) if R_SG is not None else rotvec_to_matrix(np.deg2rad(mis * draw))
        m_draw = rc.standard_normal((3, 3))
        if scale_factor_matrix is not None:
            M = np.array(scale_factor_matrix, dtype=float)
            if M.shape != (3, 3) or not np.isfinite(M).all():
                raise ValueError("scale_factor_matrix must be a finite 3×3 matrix (dimensionless, e.g. 1e-4 = 100 ppm)")
        else:
            sigma = np.full((3, 3), self.grade.cross_axis_ppm)
            np.fill_diagonal(sigma, self.grade.scale_factor_ppm)
            M = 1e-6 * sigma * m_draw
        ma_draw = rc.standard_normal((3, 3))  # after the others: adding the accelerometer shifted none of them
        if accel_matrix is not None:
            M_a = np.array(accel_matrix, dtype=float)
            if M_a.shape != (3, 3) or not np.isfinite(M_a).all():
                raise ValueError("accel_matrix must be a finite 3×3 matrix (dimensionless, e.g. 1e-4 = 100 ppm)")
        else:
            sigma_a = np.full((3, 3), self.grade.accel_cross_axis_ppm)
            np.fill_diagonal(sigma_a, self.grade.accel_scale_ppm)
            M_a = 1e-6 * sigma_a * ma_draw

        self._imu = ImuModel(
            self.grade, rate_hz=self.rate_hz, R_SG=R_SG_unit, M=M, M_a=M_a, quantize=self.quantize,
            latitude_deg=self.latitude_deg, rng_power=np.random.default_rng(c_power),
            rng_gyro=np.random.default_rng(c_gyro), rng_output=np.random.default_rng(c_output),
            rng_accel=np.random.default_rng(c_accel), name=self.name,
        )
        self._world = World(
            place if place is not None else PlatformPlace(), np.random.default_rng(c_actions), name=self.name,
            timing=self._motion_timing, annotate=self._imu.annotate,
        )
        self.time_s = 0.0
        self._next_k = 1
        self.power_on()

    # ------------------------------------------------------------------ truth

    @property
    def R_SG(self) -> Array:
        """Gyro axes in housing coordinates (columns): ``v_S = R_SG · v_G``."""
        return self._imu.R_SG.copy()

    @property
    def k_true(self) -> Array:
        """The housing z-axis in gyro coordinates, ``R_SGᵀ·e_z`` (what the calibration estimates)."""
        return self._imu.R_SG[2, :].copy()

    @property
    def i_true(self) -> Array:
        """The housing x-axis in gyro coordinates, ``R_SGᵀ·e_x``."""
        return self._imu.R_SG[0, :].copy()

    @property
    def misalignment_angle_deg(self) -> float:
        """Angle between the gyro z-axis and the housing z-axis (degrees)."""
        k = self._imu.R_SG[2, :]
        return float(np.degrees(np.arctan2(np.hypot(k[0], k[1]), k[2])))

    @property
    def scale_factor_matrix(self) -> Array:
        """Gyro scale-factor/cross-axis error matrix M (dimensionless): measured rate = (I + M)·true rate."""
        return self._imu.M.copy()

    @property
    def accel_matrix(self) -> Array:
        """Accelerometer scale-factor/cross-axis error matrix M_a: measured specific force = (I + M_a)·true."""
        return self._imu.M_a.copy()

    @property
    def R_WS(self) -> Array:
        """Housing orientation in the world now (housing axes in W as columns)."""
        return self._world.pose_at(np.array([self.time_s]))[0]

    @property
    def R_WG0(self) -> Array:
        """The gyro frame at the last power-on, in W."""
        return self._imu.R_WG0.copy()

    @property
    def heading_deg(self) -> float:
        """True housing heading now (housing x projected on the horizontal, CCW from the runway axis)."""
        return float(heading_deg_of(self.R_WS))

    @property
    def place(self) -> Place:
        """Where the sensor rests once any queued motion is over."""
        return self._world.place

    @property
    def wheel_truth(self) -> WheelTruth | None:
        """The wheel the sensor is (or is being) mounted on, with runout at the current α; None off a wheel."""
        return self._world.wheel_truth()

    @property
    def placement(self) -> str:
        """Where the sensor is now: "hand" (being carried between places), "platform", "fixture" or "wheel"."""
        return self._world.placement_at(self.time_s)

    @property
    def stationary(self) -> bool:
        """Truth: is the housing at rest now?"""
        return not bool(self._world.moving_at(np.array([self.time_s]))[0])

    @property
    def busy_until_s(self) -> float:
        """Simulated time at which the last queued motion ends."""
        return self._world.busy_until_s

    @property
    def faulted(self) -> bool:
        return self._imu.faulted

    @property
    def gyro_bias_deg_per_h(self) -> Array:
        """True gyro bias (turn-on + random walk) at the error state's time, in G, °/h."""
        return self._imu.gyro_bias_deg_per_h

    @property
    def accel_bias_g(self) -> Array:
        """True accelerometer bias (in G, g) since the last power-on."""
        return self._imu.accel_bias.copy()

    @property
    def error_rotvec_deg(self) -> Array:
        """The accumulated gyro error ``Exp(E)·R_sf`` (rotation vector in G0, degrees) at the error state's time."""
        return np.rad2deg(self._imu.error_rotvec)

    @_locked
    def true_euler_deg(self, t_s: float | None = None) -> Array:
        """The error-free Euler set of G relative to G0 at ``t_s`` (default now)."""
        t = self.time_s if t_s is None else check_number("t_s", t_s)
        R_WG = self._world.pose_at(np.array([t]))[0] @ self._imu.R_SG
        return matrix_to_euler(self._imu.R_WG0.T @ R_WG)

    # ------------------------------------------------------ technician actions

    @_locked
    def place_on_platform(
        self, heading_deg: float = 0.0, tilt_deg: float = 0.0, *, tilt_azimuth_deg: float = 0.0, duration_s: float = 2.0
    ) -> None:
        """Lay the sensor flat on the platform (normal tilted ``tilt_deg`` towards ``tilt_azimuth_deg``)."""
        self._world.place_on_platform(heading_deg, tilt_deg, tilt_azimuth_deg, duration_s)

    @_locked
    def place_in_fixture(self, *, duration_s: float = 2.0) -> None:
        """Put the sensor in the zeroing fixture: housing level, x parallel to the runway (heading 0)."""
        self._world.place_in_fixture(duration_s)

    @_locked
    def turn(self, angle_deg: float, duration_s: float = 1.0, wobble_deg: float = 0.0) -> None:
        """Turn the sensor on the platform about its normal (+ = counter-clockwise from above).

        ``wobble_deg`` leaves it resting tilted by that much about a random
        horizontal axis afterwards (uneven surface, lifted edge); the next turn
        with wobble 0 lays it flat again.
        """
        self._world.turn(angle_deg, duration_s, wobble_deg)

    @_locked
    def tip(self, support_rotvec_deg: "tuple[float, float, float] | list[float]", duration_s: float = 2.0) -> None:
        """Tip the sensor over on the platform onto another support (a face, a wedge): see ``World.tip``."""
        self._world.tip(support_rotvec_deg, duration_s)

    @_locked
    def mount(
        self,
        wheel: str,
        toe_deg: float,
        camber_deg: float,
        runout_deg: float = 0.0,
        vehicle_yaw_deg: float = 0.0,
        *,
        runout_phase_deg: float | None = None,
        duration_s: float = 3.0,
        caster_deg: float = 0.0,
        sai_deg: float = 0.0,
        toe_out_on_turns_deg: float = 0.0,
        scrub_offset_m: float = 0.0,
    ) -> None:
        """Clamp the sensor on a wheel: heading ∓toe (+vehicle yaw), roll ∓camber (upper sign: left wheels).

        ``runout_phase_deg`` (φ0) is drawn from the seed when not given; the
        wheel angle α starts at 0. A front wheel steers about the axis of ``caster_deg``/``sai_deg``
        (against the vehicle body), the other front wheel following by ``toe_out_on_turns_deg``.
        """
        self._world.mount(wheel, toe_deg, camber_deg, runout_deg, vehicle_yaw_deg, runout_phase_deg, duration_s,
                          caster_deg=caster_deg, sai_deg=sai_deg, toe_out_on_turns_deg=toe_out_on_turns_deg,
                          scrub_offset_m=scrub_offset_m)

    @_locked
    def steer(self, named_wheel: str, steer_deg: float, duration_s: float = 3.0) -> None:
        """Steer until ``named_wheel`` is at ``steer_deg`` (left +); this front wheel follows (``World.steer``)."""
        self._world.steer(named_wheel, steer_deg, duration_s)

    @_locked
    def lock_head(self, duration_s: float = 1.0) -> None:
        """Lock the pendulum head to its clamp where it hangs (``World.lock_head``)."""
        self._world.lock_head(duration_s)

    @_locked
    def unlock_head(self, duration_s: float = 1.0) -> None:
        """Free the pendulum head: it swings level (``World.unlock_head``)."""
        self._world.unlock_head(duration_s)

    @_locked
    def roll_wheel(self, angle_deg: float = 180.0, duration_s: float = 3.0) -> None:
        """Roll the vehicle so the wheel turns by ``angle_deg`` (forward positive); runout moves with it."""
        self._world.roll_wheel(angle_deg, duration_s)

    @_locked
    def adjust_toe(self, delta_toe_deg: float, duration_s: float = 10.0) -> None:
        """Turn the mounted wheel's tie rod: its toe by ``delta_toe_deg`` (toe-in +) at a steady rate over
        ``duration_s``; the sensor turns with the wheel about its steering axis (``World.adjust_toe``)."""
        self._world.adjust_toe(delta_toe_deg, duration_s)

    @_locked
    def true_toe_deg(self, t_s: float | None = None) -> float | None:
        """The true toe of the wheel the sensor is on at ``t_s`` (default now), mid-adjustment included; None
        off a wheel."""
        angles = self._world.wheel_angles_at(self.time_s if t_s is None else check_number("t_s", t_s))
        return None if angles is None else angles[0]

    @_locked
    def true_camber_deg(self, t_s: float | None = None) -> float | None:
        """The true camber of the wheel the sensor is on at ``t_s`` (default now), mid-adjustment included
        (a front wheel's camber changes with its toe, by caster); None off a wheel."""
        angles = self._world.wheel_angles_at(self.time_s if t_s is None else check_number("t_s", t_s))
        return None if angles is None else angles[1]

    @_locked
    def bump(self, magnitude_deg: float = 0.05, duration_s: float = 0.2) -> None:
        """A knock: a short jolt (about 1° peak, not still) that leaves a permanent offset of ``magnitude_deg``.

        On the platform or in the fixture the sensor slips in heading by
        ±magnitude; on a wheel the head is knocked about a random axis.
        """
        self._world.bump(magnitude_deg, duration_s)

    @_locked
    def set_fault(self, on: bool) -> None:
        """Switch an IMU fault on or off (samples flagged ``fault``, values frozen at the last good sample)."""
        self._imu.set_fault(bool(on), self.time_s)

    @_locked
    def power_on(self) -> None:
        """Power cycle: G0 becomes the gyro frame now; biases are redrawn, accumulated drift restarts.

        The physical pose, the misalignment and the scale-factor matrix persist.
        """
        t = self.time_s
        ta = np.array([t])
        self._imu.power_on(t, self._world.pose_at(ta)[0], self._imu.sf_at(self._world.segment_groups(ta), ta)[0])
        self._next_k = max(self._next_k, int(math.floor(t * self.rate_hz + 1e-9)) + 1)

    # ------------------------------------------------------------- sampling

    @_locked
    def read(self, n: int) -> SampleBlock:
        """The next ``n`` samples at the output rate; simulated time moves to the last one."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"n must be a non-negative integer, got {n!r}")
        if n == 0:
            return SampleBlock.empty()
        times = np.arange(self._next_k, self._next_k + int(n)) / self.rate_hz
        self._next_k += int(n)
        self.time_s = max(self.time_s, float(times[-1]))
        return self._generate(times)

    @_locked
    def read_until(self, t_s: float) -> SampleBlock:
        """All samples up to simulated time ``t_s`` not yet read (empty if none); time moves to ``t_s``.

        For a real-time node: map the wall clock to simulated time and call this
        at any pace. A ``t_s`` earlier than now returns an empty block.
        """
        t = check_number("t_s", t_s)
        k_last = int(math.floor(t * self.rate_hz + 1e-9))
        block = SampleBlock.empty()
        if k_last >= self._next_k:
            times = np.arange(self._next_k, k_last + 1) / self.rate_hz
            self._next_k = k_last + 1
            block = self._generate(times)
        self.time_s = max(self.time_s, t)
        return block

    @_locked
    def advance(self, dt_s: float) -> None:
        """Let ``dt_s`` seconds pass without producing samples (exact in distribution while still)."""
        dt = check_number("dt_s", dt_s, lo=0)
        t_new = self.time_s + dt
        times = self._world.motion_times(self._imu.t_state, t_new, self.rate_hz)
        if times.size:
            self._propagate(times)
        self.time_s = t_new
        self._next_k = max(self._next_k, int(math.floor(t_new * self.rate_hz + 1e-9)) + 1)

    # ------------------------------------------------------- sampling state

    @_locked
    def sampling_state(self) -> dict[str, Any]:
        """What reading (``read``, ``read_until``, ``advance``) changes, for ``restore_sampling_state``.

        A reader that generates samples ahead of its clock (``toecan.simnode.SimSource``) winds the
        sensor back with it before a technician action, so the action happens at the reader's "now".
        Only valid while no action happens in between (actions change the motion plan, not this).
        """
        return {"time_s": self.time_s, "next_k": self._next_k, **self._imu.sampling_state()}

    @_locked
    def restore_sampling_state(self, state: dict[str, Any]) -> None:
        """Go back to a ``sampling_state``: the samples after it are generated again, the same ones."""
        self.time_s, self._next_k = state["time_s"], state["next_k"]
        self._imu.restore_sampling_state(state)

    # ----------------------------------------------------------- world state

    @_locked
    def world_state(self) -> dict:
        """Where the sensor physically is (JSON-able), for a restarted node process to restore.

        A motion in progress is taken as completed; the electronic state
        (G0, biases, drift) is not included: it restarts with the electronics.
        """
        place = self._world.place
        return {
            "version": 1,
            "name": self.name,
            "grade": self.grade.name,
            "rate_hz": self.rate_hz,
            "R_SG": self._imu.R_SG.tolist(),
            "scale_factor_matrix": self._imu.M.tolist(),
            "accel_matrix": self._imu.M_a.tolist(),
            "place": place.to_dict(),
            "fault": self.faulted,
            "R_WS": place.pose().tolist(),
        }

    @classmethod
    def from_world_state(
        cls,
        state: dict,
        *,
        grade: "str | ImuGrade | None" = None,
        seed: "int | np.random.SeedSequence | None" = None,
        rng: "np.random.Generator | None" = None,
        quantize: bool = True,
        latitude_deg: float | None = None,
        name: str | None = None,
    ) -> "SimulatedSensor":
        """A freshly powered-on sensor resting where ``state`` (from ``world_state``) says, same unit."""
        if not isinstance(state, dict):
            raise ValueError(f"world state must be a dict, got {type(state).__name__}")
        if state.get("version") != 1:
            raise ValueError(f"unsupported world state version {state.get('version')!r} (expected 1)")
        missing = [k for k in ("grade", "rate_hz", "R_SG", "scale_factor_matrix", "place") if k not in state]
        if missing:
            raise ValueError(f"world state lacks {', '.join(missing)}")
        if grade is None:
            try:
                grade = get_grade(state["grade"])
            except ValueError as exc:
                raise ValueError(f"{exc}; pass grade= to restore a sensor of a custom grade") from None
        sensor = cls(
            grade,
            seed=seed,
            rng=rng,
            R_SG=state["R_SG"],
            scale_factor_matrix=state["scale_factor_matrix"],
            accel_matrix=state.get("accel_matrix"),  # absent in files written before it was modelled
            rate_hz=state["rate_hz"],
            quantize=quantize,
            latitude_deg=latitude_deg,
            place=place_from_dict(state["place"]),
            name=state.get("name", "sensor") if name is None else name,
        )
        if state.get("fault"):
            sensor.set_fault(True)
        return sensor

    # -------------------------------------------------------------- internals

    def _motion_timing(self) -> tuple[float, float]:
        """When the world may start a new motion, and the IMU error state's time (see ``World``).

        On the sample grid, at the last sample time reached (the path's u = 0 is the pose that sample
        shows): a node acts between its ticks, at any fraction of a sample period after a sample, and that
        fraction must not change the truth or the noise. Never before the error state's time.
        """
        t_grid = math.floor(self.time_s * self.rate_hz + 1e-9) / self.rate_hz
        return max(t_grid, self._imu.t_state), self._imu.t_state

    def _rest_pose(self, t_a: float, t_b: float) -> Array | None:
        """R_WS if the housing rests, unmoved, over all of [t_a, t_b]; else None (the fast path's test)."""
        return self._world.rest_pose(t_a, t_b)

    def _propagate(self, times: Array) -> tuple[Array, Array, Array, bool]:
        """The IMU's error state carried to ``times`` along the world's motion (see ``ImuModel.propagate``)."""
        imu = self._imu
        R_rest = self._rest_pose(imu.t_state, float(times[-1]))
        if R_rest is not None:
            return imu.propagate(times, R_rest, None, None)
        all_t = np.concatenate([[imu.t_state], times])
        Om = imu.sf_at(self._world.segment_groups(times), times) if imu.has_sf else None
        return imu.propagate(times, None, self._world.pose_at(all_t), Om)

    def _generate(self, times: Array) -> SampleBlock:
        frames = self._propagate(times)
        rest = frames[3]
        accel_motion = None if rest else self._world.accel_motion_at(times)
        euler, accel, fault = self._imu.report(times, frames, accel_motion)
        stationary = np.ones(times.shape[0], dtype=bool) if rest else ~self._world.moving_at(times)
        return SampleBlock(times, euler, accel, fault, stationary)
