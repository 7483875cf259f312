"""The vehicle truth a simulation mounts its sensors on, and the vehicle file that describes it.

A vehicle file is JSON::

    {"toe_deg":    {"FL": 0.05, "FR": 0.07, "RL": 0.12, "RR": 0.08},
     "camber_deg": {"FL": -0.6, "FR": -0.45, "RL": -1.1, "RR": -0.95},
     "runout_deg": {"FL": 0.15, ...},          optional, default 0
     "vehicle_yaw_deg": 0.0,                   optional: vehicle not square on the runway
     "imu_grade": "industrial",                optional: a name in toecan.sim.GRADES
     "caster_deg": {"FL": 5.9, "FR": 5.7},     optional, default 5.0: the front steering axes
     "sai_deg": {"FL": 12.8, "FR": 12.6},      optional, default 12.0
     "toe_out_on_turns_deg": 1.49,             optional, default 1.5: at an inner 20°
     "scrub_offset_mm": {"FL": 10, "FR": 10},  optional, default 10
     "name": "...", "description": "..."}      optional

Angles in degrees, README conventions (toe-in positive, camber positive =
top outward; caster positive when the axis's top leans rearward, SAI when it leans inboard, both
against the vehicle body). Plausibility limits follow what an open-source aligner rejects as implausible:
|toe| ≤ 10°, |camber| ≤ 15°; runout 0…5°, vehicle yaw ±45°; caster −5…15°, SAI 0…25°, toe-out on
turns 0…10°, scrub offset −100…150 mm.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

from toecan.errors import ToecanError
from toecan.jsonfile import JsonFileError, read_json_file
from toecan.sim.grades import GRADES
from toecan.sim.motion import WHEELS

if TYPE_CHECKING:
    from toecan.sim.sensor import SimulatedSensor

__all__ = ["Vehicle", "VehicleFileError"]

_KEYS = {"name", "description", "toe_deg", "camber_deg", "runout_deg", "vehicle_yaw_deg", "imu_grade",
         "caster_deg", "sai_deg", "toe_out_on_turns_deg", "scrub_offset_mm"}
_MAX_FILE_BYTES = 1 << 20
_LIMITS = {"toe_deg": (-10.0, 10.0), "camber_deg": (-15.0, 15.0), "runout_deg": (0.0, 5.0),
           "caster_deg": (-5.0, 15.0), "sai_deg": (0.0, 25.0), "scrub_offset_mm": (-100.0, 150.0)}
FRONT_WHEELS = ("FL", "FR")
#: A generic passenger car's steering, for vehicle files that do not give one.
DEFAULT_CASTER_DEG = 5.0
DEFAULT_SAI_DEG = 12.0
DEFAULT_TOE_OUT_ON_TURNS_DEG = 1.5
DEFAULT_SCRUB_OFFSET_MM = 10.0


class VehicleFileError(ToecanError, ValueError):
    """A vehicle file (or dict) that is missing keys or holds bad values."""


def _finite(v: Any) -> bool:
    """A finite int or float (an integer too large for a float is not)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _wheel_map(key: str, value: Any, where: str, wheels: tuple[str, ...] = WHEELS) -> dict[str, float]:
    if not isinstance(value, Mapping):
        raise VehicleFileError(f"{where}: {key} must be an object keyed {', '.join(wheels)}, got {type(value).__name__}")
    missing = [w for w in wheels if w not in value]
    extra = [w for w in value if w not in wheels]
    if missing:
        raise VehicleFileError(f"{where}: {key} lacks wheel(s) {', '.join(missing)}")
    if extra:
        raise VehicleFileError(f"{where}: {key} has unknown wheel(s) {', '.join(map(str, extra))}; wheels are {', '.join(wheels)}")
    lo, hi = _LIMITS[key]
    out: dict[str, float] = {}
    for w in wheels:
        v = value[w]
        if not _finite(v):
            raise VehicleFileError(f"{where}: {key}.{w} must be a finite number of degrees, got {v!r:.40}")
        if not lo <= v <= hi:
            raise VehicleFileError(f"{where}: {key}.{w} = {v} is outside the plausible range [{lo:g}, {hi:g}]°")
        out[w] = float(v)
    return out


@dataclass(frozen=True)
class Vehicle:
    """Per-wheel toe, camber and runout truth (degrees), keyed FL, FR, RL, RR; the front steering axes."""

    toe_deg: Mapping[str, float]
    camber_deg: Mapping[str, float]
    runout_deg: Mapping[str, float] = field(default_factory=lambda: {w: 0.0 for w in WHEELS})
    vehicle_yaw_deg: float = 0.0
    imu_grade: str | None = None
    name: str = "vehicle"
    description: str = ""
    caster_deg: Mapping[str, float] = field(default_factory=lambda: {w: DEFAULT_CASTER_DEG for w in FRONT_WHEELS})
    sai_deg: Mapping[str, float] = field(default_factory=lambda: {w: DEFAULT_SAI_DEG for w in FRONT_WHEELS})
    toe_out_on_turns_deg: float = DEFAULT_TOE_OUT_ON_TURNS_DEG
    scrub_offset_mm: Mapping[str, float] = field(
        default_factory=lambda: {w: DEFAULT_SCRUB_OFFSET_MM for w in FRONT_WHEELS})

    def __post_init__(self) -> None:
        where = f"vehicle {self.name!r}"
        object.__setattr__(self, "toe_deg", _wheel_map("toe_deg", self.toe_deg, where))
        object.__setattr__(self, "camber_deg", _wheel_map("camber_deg", self.camber_deg, where))
        object.__setattr__(self, "runout_deg", _wheel_map("runout_deg", self.runout_deg, where))
        for key in ("caster_deg", "sai_deg", "scrub_offset_mm"):
            object.__setattr__(self, key, _wheel_map(key, getattr(self, key), where, FRONT_WHEELS))
        t = self.toe_out_on_turns_deg
        if not _finite(t) or not 0.0 <= t <= 10.0:
            raise VehicleFileError(f"{where}: toe_out_on_turns_deg must be a finite number in [0, 10]°, got {t!r:.40}")
        object.__setattr__(self, "toe_out_on_turns_deg", float(t))
        y = self.vehicle_yaw_deg
        if not _finite(y) or abs(y) > 45:
            raise VehicleFileError(f"{where}: vehicle_yaw_deg must be a finite number within ±45°, got {y!r:.40}")
        object.__setattr__(self, "vehicle_yaw_deg", float(y))
        if self.imu_grade is not None and not isinstance(self.imu_grade, str):
            raise VehicleFileError(f"{where}: imu_grade must be a grade name (a string), got {self.imu_grade!r:.40}; "
                                   f"known: {', '.join(sorted(GRADES))}")
        if self.imu_grade is not None and self.imu_grade not in GRADES:
            raise VehicleFileError(f"{where}: unknown imu_grade {self.imu_grade!r}; known: {', '.join(sorted(GRADES))}")

    @classmethod
    def from_json(cls, source: "str | Path | Mapping[str, Any]") -> "Vehicle":
        """A vehicle from a JSON file path or an already parsed dict, with clear errors."""
        if isinstance(source, Mapping):
            data, where = source, "vehicle dict"
        else:
            path = Path(source)
            where = str(path)
            try:
                data = read_json_file(path, max_bytes=_MAX_FILE_BYTES)  # bounded: any content is data
            except FileNotFoundError:
                raise VehicleFileError(f"vehicle file {where} not found") from None
            except IsADirectoryError:
                raise VehicleFileError(f"vehicle file {where} is a directory, not a JSON file") from None
            except OSError as exc:
                raise VehicleFileError(f"cannot read vehicle file {where}: {exc.strerror or exc}") from None
            except JsonFileError as exc:
                raise VehicleFileError(f"{where}: {exc}; a vehicle file is JSON in UTF-8") from None
        if not isinstance(data, Mapping):
            raise VehicleFileError(f"{where}: must hold a JSON object, got {type(data).__name__}")
        for key in ("toe_deg", "camber_deg"):
            if key not in data:
                raise VehicleFileError(f"{where}: missing required key {key!r}")
        unknown = sorted(set(data) - _KEYS)
        if unknown:
            raise VehicleFileError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(_KEYS))}")
        name = data.get("name", Path(where).stem if not isinstance(source, Mapping) else "vehicle")
        for key, value in (("name", name), ("description", data.get("description", ""))):
            if not isinstance(value, str):
                raise VehicleFileError(f"{where}: {key} must be a string, got {value!r}")
        return cls(
            toe_deg=_wheel_map("toe_deg", data["toe_deg"], where),
            camber_deg=_wheel_map("camber_deg", data["camber_deg"], where),
            runout_deg=_wheel_map("runout_deg", data.get("runout_deg", {w: 0.0 for w in WHEELS}), where),
            vehicle_yaw_deg=data.get("vehicle_yaw_deg", 0.0),
            imu_grade=data.get("imu_grade"),
            name=str(name),
            description=str(data.get("description", "")),
            caster_deg=_wheel_map("caster_deg", data.get("caster_deg", {w: DEFAULT_CASTER_DEG for w in FRONT_WHEELS}),
                                  where, FRONT_WHEELS),
            sai_deg=_wheel_map("sai_deg", data.get("sai_deg", {w: DEFAULT_SAI_DEG for w in FRONT_WHEELS}), where,
                               FRONT_WHEELS),
            toe_out_on_turns_deg=data.get("toe_out_on_turns_deg", DEFAULT_TOE_OUT_ON_TURNS_DEG),
            scrub_offset_mm=_wheel_map("scrub_offset_mm",
                                       data.get("scrub_offset_mm", {w: DEFAULT_SCRUB_OFFSET_MM for w in FRONT_WHEELS}),
                                       where, FRONT_WHEELS),
        )

    @classmethod
    def demo(cls) -> "Vehicle":
        """The demo vehicle shipped as package data (toecan/vehicles/demo.json)."""
        text = resources.files("toecan").joinpath("vehicles/demo.json").read_text(encoding="utf-8")
        return cls.from_json(json.loads(text))

    def to_dict(self) -> dict[str, Any]:
        """The vehicle-file form (JSON-able); ``from_json(v.to_dict()) == v``."""
        d: dict[str, Any] = {
            "name": self.name,
            "toe_deg": dict(self.toe_deg),
            "camber_deg": dict(self.camber_deg),
            "runout_deg": dict(self.runout_deg),
            "vehicle_yaw_deg": self.vehicle_yaw_deg,
            "caster_deg": dict(self.caster_deg),
            "sai_deg": dict(self.sai_deg),
            "toe_out_on_turns_deg": self.toe_out_on_turns_deg,
            "scrub_offset_mm": dict(self.scrub_offset_mm),
        }
        if self.description:
            d["description"] = self.description
        if self.imu_grade is not None:
            d["imu_grade"] = self.imu_grade
        return d

    def mount_kwargs(self, wheel: str) -> dict[str, Any]:
        """Keyword arguments of ``SimulatedSensor.mount`` for this vehicle's ``wheel`` (front: its steering too)."""
        if wheel not in WHEELS:
            raise ValueError(f"unknown wheel {wheel!r}; wheels are {', '.join(WHEELS)}")
        kw: dict[str, Any] = {
            "wheel": wheel,
            "toe_deg": self.toe_deg[wheel],
            "camber_deg": self.camber_deg[wheel],
            "runout_deg": self.runout_deg[wheel],
            "vehicle_yaw_deg": self.vehicle_yaw_deg,
        }
        if wheel in FRONT_WHEELS:
            kw.update(caster_deg=self.caster_deg[wheel], sai_deg=self.sai_deg[wheel],
                      toe_out_on_turns_deg=self.toe_out_on_turns_deg,
                      scrub_offset_m=self.scrub_offset_mm[wheel] / 1000.0)
        return kw

    @property
    def thrust_angle_deg(self) -> float:
        """The true thrust angle ``(toe_RL − toe_RR)/2`` (README conventions)."""
        return (self.toe_deg["RL"] - self.toe_deg["RR"]) / 2.0

    def steering_truth(self, wheel: str) -> tuple[float, float]:
        """(caster_deg, sai_deg) of a front wheel as toecan reports them: against the thrust line."""
        from toecan.sim.knuckle import against_thrust_line

        if wheel not in FRONT_WHEELS:
            raise ValueError(f"caster and SAI belong to the front wheels FL, FR, got {wheel!r}")
        return against_thrust_line(wheel, self.caster_deg[wheel], self.sai_deg[wheel], self.thrust_angle_deg)

    def mount(self, sensor: "SimulatedSensor", wheel: str, *, duration_s: float = 3.0) -> None:
        """Clamp ``sensor`` on this vehicle's ``wheel``."""
        sensor.mount(**self.mount_kwargs(wheel), duration_s=duration_s)
