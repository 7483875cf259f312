"""Vehicle alignment specifications (JSON) and checking a result against them.

A specification file (``toecan-spec/1``) looks like::

    {
      "format": "toecan-spec/1",
      "name": "Dodge Caravan",
      "source": "where the figures come from",
      "notes": "optional free text",
      "values": {
        "total_toe_deg":    {"front": {"nominal_deg": 0.10, "min_deg": -0.10, "max_deg": 0.30}},
        "thrust_angle_deg": {"nominal_deg": 0.0, "tolerance_deg": 0.30},
        "camber_deg":       {"front": {"nominal_deg": -0.5, "tolerance_deg": 0.75}, "RL": {"max_deg": 0.0}}
      }
    }

``values`` mirrors :meth:`toecan.alignment.AlignmentResult.to_dict`: per-wheel
quantities (``toe_deg``, ``toe_thrust_deg``, ``camber_deg``) take the keys FL,
FR, RL, RR or ``front``/``rear`` (both wheels of that axle); per-axle ones
(``total_toe_deg``, ``cross_camber_deg``) take ``front``/``rear``; single
values (``thrust_angle_deg``, ``steering_wheel_angle_deg``) take the limit
directly. The steering sweep's quantities (``toecan.steeringresult``):
``caster_deg``, ``sai_deg``, ``included_angle_deg`` take FL, FR or ``front``;
``cross_caster_deg``, ``cross_sai_deg`` the limit directly;
``toe_out_on_turns_deg`` (the outer wheel's angle while the inner one is at
20°) the limit directly (both turns) or keyed ``left``/``right`` (turn). A limit is ``nominal_deg`` ± ``tolerance_deg``, or ``min_deg`` and/or
``max_deg`` (with an optional ``nominal_deg``), or a bare ``nominal_deg`` when
the source gives no tolerance. Units are in the key names and are degrees
only: convert millimetres with :func:`toecan.alignment.toe_deg_from_mm` at the
diameter the source states. Anything not listed is "not specified"; nothing
is filled in.

Check statuses: ``in``, ``out`` (limits inclusive, 1e-9° slack for float
rounding; the measured value is compared, its sigma is reported beside it),
``invalid`` (the value is invalid; takes precedence), ``not specified``, and
``no tolerance`` (only a nominal is known: the value is shown against it but
cannot be judged).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any

from toecan.alignment import (
    AXLE_QUANTITIES,
    AXLES,
    QUANTITY_LABELS,
    SCALAR_QUANTITIES,
    WHEEL_QUANTITIES,
    WHEELS,
    AlignmentResult,
    Quantity,
    quantity_paths,
)
from toecan.errors import ToecanError
from toecan.jsonfile import JsonFileError, parse_json
from toecan.steeringresult import (
    FRONT_WHEELS,
    STEERING_LABELS,
    STEERING_SCALAR_QUANTITIES,
    STEERING_TURN_QUANTITIES,
    STEERING_WHEEL_QUANTITIES,
    TURNS,
    SteeringResult,
    steering_paths,
)

__all__ = ["SPEC_FORMAT", "STATUSES", "SpecError", "Limit", "SpecCheck", "VehicleSpec", "check_label"]

SPEC_FORMAT = "toecan-spec/1"
STATUSES = ("in", "out", "invalid", "not specified", "no tolerance")
_SLACK_DEG = 1e-9
_LIMIT_KEYS = ("nominal_deg", "tolerance_deg", "min_deg", "max_deg", "note")
_TOP_KEYS = ("format", "name", "source", "notes", "values")


class SpecError(ToecanError, ValueError):
    """A malformed specification; the message names the file and the key."""


def check_label(name: str, key: str | None) -> str:
    """Human label of a quantity, e.g. ``Total toe front``, ``Camber FL``.

    Rear toe is judged against the geometric centreline: ``toe_thrust_deg.RL``
    holds the centreline value (the thrust line is made by the rear wheels),
    so it is labelled ``Toe (centreline) RL``, never "thrust line".
    """
    if name == "toe_thrust_deg" and key in AXLES["rear"]:
        return f"{QUANTITY_LABELS['toe_deg']} {key}"
    if name in STEERING_TURN_QUANTITIES and key is not None:
        return f"{STEERING_LABELS[name]}, {key} turn"
    base = STEERING_LABELS[name] if name in STEERING_LABELS else QUANTITY_LABELS[name]
    return base if key is None else f"{base} {key}"


@dataclass(frozen=True)
class Limit:
    """A tolerance band in degrees; None where the source gives no figure."""

    nominal_deg: float | None = None
    min_deg: float | None = None
    max_deg: float | None = None
    tolerance_deg: float | None = None  # kept when the source wrote nominal ± tolerance
    note: str | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        if self.nominal_deg is not None:
            out["nominal_deg"] = self.nominal_deg
        if self.tolerance_deg is not None:
            out["tolerance_deg"] = self.tolerance_deg
        else:
            if self.min_deg is not None:
                out["min_deg"] = self.min_deg
            if self.max_deg is not None:
                out["max_deg"] = self.max_deg
        if self.note is not None:
            out["note"] = self.note
        return out


@dataclass(frozen=True)
class SpecCheck:
    """One quantity of a result against its specification."""

    name: str
    key: str | None
    value_deg: float  # NaN when invalid
    sigma_deg: float
    nominal_deg: float | None
    min_deg: float | None
    max_deg: float | None
    status: str

    @property
    def path(self) -> str:
        """``total_toe_deg.front``, ``thrust_angle_deg``."""
        return self.name if self.key is None else f"{self.name}.{self.key}"

    @property
    def label(self) -> str:
        return check_label(self.name, self.key)

    @property
    def valid(self) -> bool:
        return self.status != "invalid"

    def to_dict(self) -> dict[str, Any]:
        def n(x: float | None) -> float | None:
            return None if x is None or math.isnan(x) else x

        return {
            "quantity": self.path,
            "label": self.label,
            "value_deg": n(self.value_deg),
            "sigma_deg": n(self.sigma_deg),
            "nominal_deg": self.nominal_deg,
            "min_deg": self.min_deg,
            "max_deg": self.max_deg,
            "status": self.status,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SpecCheck:
        try:
            name, _, key = str(d["quantity"]).partition(".")
            if d["status"] not in STATUSES:
                raise ValueError(f"unknown status {d['status']!r}")

            def f(x: Any) -> float:
                return math.nan if x is None else float(x)

            def o(x: Any) -> float | None:
                return None if x is None else float(x)

            return cls(name, key or None, f(d["value_deg"]), f(d["sigma_deg"]), o(d["nominal_deg"]),
                       o(d["min_deg"]), o(d["max_deg"]), d["status"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"malformed check {dict(d)!r}: {exc}") from None


def _bundled_dir() -> Any:
    return resources.files("toecan") / "specs"


class VehicleSpec:
    """A vehicle's alignment specification: name, source, limits per quantity.

    Load one with :meth:`load` (a bundled name such as ``"dodge-caravan"`` or a
    path to a JSON file), check a result with :meth:`check`.
    """

    def __init__(
        self,
        name: str,
        source: str,
        entries: Mapping[str, Limit | Mapping[str, Limit]],
        notes: str = "",
        origin: str = "<dict>",
    ) -> None:
        self.name = name
        self.source = source
        self.notes = notes
        self.origin = origin
        self.entries: Mapping[str, Limit | Mapping[str, Limit]] = MappingProxyType(dict(entries))
        self.limits: Mapping[tuple[str, str | None], Limit] = MappingProxyType(self._expand())

    def _expand(self) -> dict[tuple[str, str | None], Limit]:
        """Axle keys of per-wheel quantities become both wheels of the axle."""
        out: dict[tuple[str, str | None], Limit] = {}
        for name, entry in self.entries.items():
            if isinstance(entry, Limit):
                out[(name, None)] = entry
                continue
            for key, limit in entry.items():
                if name in WHEEL_QUANTITIES and key in AXLES:
                    for w in AXLES[key]:
                        out[(name, w)] = limit
                elif name in STEERING_WHEEL_QUANTITIES and key == "front":
                    for w in FRONT_WHEELS:
                        out[(name, w)] = limit
                else:
                    out[(name, key)] = limit
        # toe-out on turns given once: both turns
        for name in STEERING_TURN_QUANTITIES:
            if (name, None) in out:
                limit = out.pop((name, None))
                for t in TURNS:
                    out[(name, t)] = limit
        return out

    def __repr__(self) -> str:
        return f"VehicleSpec({self.name!r}, {len(self.limits)} limits, from {self.origin})"

    # --- loading ---------------------------------------------------------------------------------

    @staticmethod
    def available() -> list[str]:
        """Names of the bundled specifications (``toecan/specs/*.json``)."""
        return sorted(p.name[:-5] for p in _bundled_dir().iterdir() if p.name.endswith(".json"))

    @classmethod
    def load(cls, name_or_path: str | Path) -> VehicleSpec:
        """A bundled spec by name, or a spec file by path (anything ending in .json or containing /)."""
        text_name = str(name_or_path)
        if isinstance(name_or_path, Path) or text_name.endswith(".json") or "/" in text_name:
            path = Path(name_or_path)
            try:
                text = path.read_text(encoding="utf-8")
            except OSError as exc:
                raise SpecError(f"cannot read specification file {path}: {exc.strerror or exc}") from None
            origin = str(path)
        else:
            res = _bundled_dir() / f"{text_name}.json"
            if not res.is_file():
                raise SpecError(
                    f"no bundled specification named {text_name!r}; available: {', '.join(cls.available())} "
                    "(or give the path of a .json file)"
                )
            text = res.read_text(encoding="utf-8")
            origin = f"toecan/specs/{text_name}.json"
        try:
            data = parse_json(text)  # bounded nesting: any content of the file is data (issue 14)
        except JsonFileError as exc:
            raise SpecError(f"{origin}: {exc}") from None
        return cls.from_dict(data, origin=origin)

    @classmethod
    def from_dict(cls, data: Any, origin: str = "<dict>") -> VehicleSpec:
        """Parse the JSON structure; every error names ``origin`` and the offending key."""

        def fail(where: str, msg: str) -> SpecError:
            return SpecError(f"{origin}: {where}: {msg}")

        if not isinstance(data, Mapping):
            raise fail("top level", f"expected an object, got {type(data).__name__}")
        extra = sorted(set(data) - set(_TOP_KEYS))
        if extra:
            raise fail(extra[0], f"unknown key; allowed: {', '.join(_TOP_KEYS)}")
        if data.get("format") != SPEC_FORMAT:
            raise fail("format", f"expected {SPEC_FORMAT!r}, got {data.get('format')!r}")
        for key in ("name", "source"):
            if not isinstance(data.get(key), str) or not data[key].strip():
                raise fail(key, "required, a non-empty string")
        notes = data.get("notes", "")
        if not isinstance(notes, str):
            raise fail("notes", "must be a string")
        values = data.get("values")
        if not isinstance(values, Mapping):
            raise fail("values", "required, an object of quantity → limit")

        known = (WHEEL_QUANTITIES + AXLE_QUANTITIES + SCALAR_QUANTITIES + STEERING_WHEEL_QUANTITIES
                 + STEERING_SCALAR_QUANTITIES + STEERING_TURN_QUANTITIES)
        entries: dict[str, Limit | Mapping[str, Limit]] = {}
        for name, entry in values.items():
            where = f"values.{name}"
            if name not in known:
                raise fail(where, f"unknown quantity; known: {', '.join(known)}")
            if name in SCALAR_QUANTITIES or name in STEERING_SCALAR_QUANTITIES or (
                    name in STEERING_TURN_QUANTITIES and isinstance(entry, Mapping) and not set(entry) & set(TURNS)):
                entries[name] = _parse_limit(entry, where, fail)
                continue
            if name in STEERING_WHEEL_QUANTITIES or name in STEERING_TURN_QUANTITIES:
                allowed_s = FRONT_WHEELS + ("front",) if name in STEERING_WHEEL_QUANTITIES else TURNS
                if not isinstance(entry, Mapping) or not entry:
                    raise fail(where, f"expected an object keyed by {', '.join(allowed_s)}")
                steer: dict[str, Limit] = {}
                for key, lim in entry.items():
                    if key not in allowed_s:
                        raise fail(f"{where}.{key}", f"unknown key; allowed: {', '.join(allowed_s)}")
                    steer[key] = _parse_limit(lim, f"{where}.{key}", fail)
                if "front" in steer and set(steer) & set(FRONT_WHEELS):
                    raise fail(f"{where}.front", "given for the axle and for a wheel: say it once")
                entries[name] = MappingProxyType(steer)
                continue
            if not isinstance(entry, Mapping) or not entry:
                keys = "FL, FR, RL, RR, front, rear" if name in WHEEL_QUANTITIES else "front, rear"
                raise fail(where, f"expected an object keyed by {keys}")
            allowed = (WHEELS + tuple(AXLES)) if name in WHEEL_QUANTITIES else tuple(AXLES)
            sub: dict[str, Limit] = {}
            for key, lim in entry.items():
                if key not in allowed:
                    raise fail(f"{where}.{key}", f"unknown key; allowed: {', '.join(allowed)}")
                sub[key] = _parse_limit(lim, f"{where}.{key}", fail)
            if name in WHEEL_QUANTITIES:
                for a, wheels in AXLES.items():
                    both = [w for w in wheels if w in sub]
                    if a in sub and both:
                        raise fail(f"{where}.{a}", f"given for the axle and for {', '.join(both)}: say it once")
            entries[name] = MappingProxyType(sub)
        return cls(data["name"], data["source"], entries, notes=notes, origin=origin)

    def to_dict(self) -> dict[str, Any]:
        """The JSON structure (``from_dict(to_dict())`` gives an equal spec)."""
        values: dict[str, Any] = {}
        for name, entry in self.entries.items():
            values[name] = entry.to_dict() if isinstance(entry, Limit) else {k: v.to_dict() for k, v in entry.items()}
        out: dict[str, Any] = {"format": SPEC_FORMAT, "name": self.name, "source": self.source}
        if self.notes:
            out["notes"] = self.notes
        out["values"] = values
        return out

    def __eq__(self, other: object) -> bool:
        return isinstance(other, VehicleSpec) and self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]

    # --- checking --------------------------------------------------------------------------------

    def check(self, result: AlignmentResult) -> list[SpecCheck]:
        """Every quantity of ``result`` (display order) against this spec."""
        if not isinstance(result, AlignmentResult):
            raise TypeError(f"check needs an AlignmentResult, got {type(result).__name__}")
        return [self._check_one(name, key, result.quantity(name, key)) for name, key in quantity_paths()]

    def check_steering(self, result: SteeringResult) -> list[SpecCheck]:
        """Every steering-sweep quantity of ``result`` (caster, SAI, … in display order) against this spec.

        Toe-out on turns is left out when the sweep did not measure it (a 10° sweep: ``toot_inner_deg``
        NaN): not measured is not "invalid".
        """
        if not isinstance(result, SteeringResult):
            raise TypeError(f"check_steering needs a SteeringResult, got {type(result).__name__}")
        measured_toot = not math.isnan(result.toot_inner_deg)
        return [self._check_one(name, key, result.quantity(name, key)) for name, key in steering_paths()
                if measured_toot or name not in STEERING_TURN_QUANTITIES]

    def _check_one(self, name: str, key: str | None, q: Quantity) -> SpecCheck:
        limit = self.limits.get((name, key))
        if not q.valid:
            status = "invalid"
        elif limit is None:
            status = "not specified"
        elif limit.min_deg is None and limit.max_deg is None:
            status = "no tolerance"
        else:
            lo = -math.inf if limit.min_deg is None else limit.min_deg - _SLACK_DEG
            hi = math.inf if limit.max_deg is None else limit.max_deg + _SLACK_DEG
            status = "in" if lo <= q.value_deg <= hi else "out"
        return SpecCheck(
            name, key, q.value_deg, q.sigma_deg,
            None if limit is None else limit.nominal_deg,
            None if limit is None else limit.min_deg,
            None if limit is None else limit.max_deg,
            status,
        )


def _parse_limit(entry: Any, where: str, fail: Any) -> Limit:
    if not isinstance(entry, Mapping):
        raise fail(where, f"expected a limit object (nominal_deg, tolerance_deg, min_deg, max_deg), got {entry!r}")
    for key in entry:
        if key not in _LIMIT_KEYS:
            hint = ""
            if not key.endswith("_deg") and key != "note":
                hint = " (values are in degrees only, with the unit in the key name, e.g. min_deg; " \
                       "convert millimetres with toe_deg_from_mm at the stated diameter)"
            raise fail(f"{where}.{key}", f"unknown key; allowed: {', '.join(_LIMIT_KEYS)}{hint}")

    def number(key: str) -> float | None:
        if key not in entry:
            return None
        v = entry[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise fail(f"{where}.{key}", f"expected a finite number of degrees, got {v!r}")
        return float(v)

    nominal, tol, lo, hi = (number(k) for k in ("nominal_deg", "tolerance_deg", "min_deg", "max_deg"))
    note = entry.get("note")
    if note is not None and not isinstance(note, str):
        raise fail(f"{where}.note", "must be a string")
    if nominal is None and tol is None and lo is None and hi is None:
        raise fail(where, "needs nominal_deg (± tolerance_deg) or min_deg/max_deg")
    if tol is not None:
        if nominal is None:
            raise fail(f"{where}.tolerance_deg", "needs nominal_deg beside it")
        if lo is not None or hi is not None:
            raise fail(f"{where}.tolerance_deg", "give either tolerance_deg or min_deg/max_deg, not both")
        if tol < 0:
            raise fail(f"{where}.tolerance_deg", f"must be ≥ 0, got {tol}")
        return Limit(nominal, nominal - tol, nominal + tol, tol, note)
    if lo is not None and hi is not None and lo > hi:
        raise fail(where, f"min_deg {lo} is above max_deg {hi}")
    if nominal is not None and ((lo is not None and nominal < lo) or (hi is not None and nominal > hi)):
        raise fail(f"{where}.nominal_deg", f"{nominal} lies outside [{lo}, {hi}]")
    return Limit(nominal, lo, hi, None, note)
