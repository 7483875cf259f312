"""Wheel readings → toe, total toe, thrust angle, camber (the conventions of README "Conventions").

Conventions (README "Conventions", binding):

- Heading h of a wheel: angle of the housing x-axis on the horizontal plane,
  relative to the reference heading (the zeroing fixture, parallel to the
  runway), positive counter-clockwise seen from above.
- Individual toe, toe-in positive: left wheels ``toe = −h``, right wheels
  ``toe = +h``. So a left wheel pointing right is toe-in, a right wheel
  pointing right is toe-out.
- **Geometric centreline.** toecan cannot see the vehicle body, so it takes
  the runway direction (the zeroing fixture) as the geometric centreline: the
  vehicle is assumed to stand square on the lift. A vehicle standing yawed by
  ε shifts every left toe by +ε and every right toe by −ε against the
  centreline; total toe, toe against the thrust line and the steering-wheel
  angle do not depend on it (their sums cancel ε).
- Thrust angle ``(toe_RL − toe_RR)/2`` (Ford/Mercury sign): positive when the
  thrust line (bisector of the rear wheels) points to the right of the
  centreline, i.e. when the rear wheels point right. Subaru uses the opposite
  sign.
- Toe against the thrust line: front ``toe_FL − thrust``, ``toe_FR + thrust``;
  rear toe is the same as against the centreline (the thrust line is made of
  the rear wheels).
- Total toe per axle ``toe_left + toe_right`` (independent of the reference).
- Camber is taken from the reading (positive when the wheel top leans
  outward); cross camber per axle ``left − right``.
- Steering-wheel angle ``(toe_FL_thrust − toe_FR_thrust)/2`` (aligners print it as
  "(L−R)/2", taken against the thrust line). Worked out it equals
  ``mean rear heading − mean front heading``: the angle by which the front
  wheels on average point to the right of the thrust line, positive when
  they are steered right (clockwise seen from above). It is the toe-side
  figure aligners use for a centred steering wheel, in road-wheel degrees,
  not the steering-wheel rim angle (that needs the steering ratio).

Uncertainties are 1σ, propagated linearly assuming the wheels' errors are
independent (so correlated errors such as a common gyro drift are *not*
credited with cancelling). A NaN input sigma means "unknown" and gives a NaN
sigma for everything that depends on it. Every value carries a validity: it is
valid only when all of its inputs are valid; an invalid value is NaN (``null``
in JSON), never a stale or made-up number.

Unit helpers: decimal degrees ↔ degrees-minutes(-seconds) and toe in
millimetres at a stated reference diameter D (``D·tan τ``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from toecan.geometry import wrap_deg
from toecan.protocol.objects import WHEELS  # the one list of wheels (the v1 contract's order)

__all__ = [
    "WHEELS",
    "LEFT",
    "RIGHT",
    "FRONT",
    "REAR",
    "AXLES",
    "WHEEL_QUANTITIES",
    "AXLE_QUANTITIES",
    "SCALAR_QUANTITIES",
    "QUANTITY_LABELS",
    "quantity_paths",
    "quantity_names",
    "is_left",
    "side",
    "axle",
    "toe_from_heading",
    "heading_from_toe",
    "WheelReading",
    "Quantity",
    "AlignmentResult",
    "compute_alignment",
    "truth_result",
    "deg_to_dms",
    "format_dm",
    "parse_dm",
    "toe_mm",
    "toe_deg_from_mm",
    "reference_diameter_mm",
]

LEFT: tuple[str, ...] = ("FL", "RL")
RIGHT: tuple[str, ...] = ("FR", "RR")
FRONT: tuple[str, ...] = ("FL", "FR")
REAR: tuple[str, ...] = ("RL", "RR")
AXLES: Mapping[str, tuple[str, str]] = MappingProxyType({"front": ("FL", "FR"), "rear": ("RL", "RR")})
"""Axle name → (left wheel, right wheel)."""

# The result's structure, shared by to_dict/from_dict, the spec and the report.
WHEEL_QUANTITIES: tuple[str, ...] = ("toe_deg", "toe_thrust_deg", "camber_deg")
AXLE_QUANTITIES: tuple[str, ...] = ("total_toe_deg", "cross_camber_deg")
SCALAR_QUANTITIES: tuple[str, ...] = ("thrust_angle_deg", "steering_wheel_angle_deg")
QUANTITY_LABELS: Mapping[str, str] = MappingProxyType(
    {
        "toe_deg": "Toe (centreline)",
        "toe_thrust_deg": "Toe (thrust line)",
        "camber_deg": "Camber",
        "total_toe_deg": "Total toe",
        "cross_camber_deg": "Cross camber",
        "thrust_angle_deg": "Thrust angle",
        "steering_wheel_angle_deg": "Steering-wheel angle",
    }
)


def _check_wheel(wheel: str) -> str:
    if wheel not in WHEELS:
        raise ValueError(f"unknown wheel {wheel!r}; wheels are {', '.join(WHEELS)}")
    return wheel


def is_left(wheel: str) -> bool:
    """True for FL and RL."""
    return _check_wheel(wheel) in LEFT


def side(wheel: str) -> str:
    """``"left"`` or ``"right"``."""
    return "left" if is_left(wheel) else "right"


def axle(wheel: str) -> str:
    """``"front"`` or ``"rear"``."""
    return "front" if _check_wheel(wheel) in FRONT else "rear"


def toe_from_heading(wheel: str, heading_deg: float) -> float:
    """Individual toe (toe-in positive) from a heading: left ``−h``, right ``+h``."""
    h = float(heading_deg)
    if not -180.0 < h <= 180.0:  # wrapping only when needed keeps in-range values bit-exact
        h = float(wrap_deg(h))
    return -h if is_left(wheel) else h


def heading_from_toe(wheel: str, toe_deg: float) -> float:
    """Inverse of :func:`toe_from_heading` (the sign flip is its own inverse)."""
    return toe_from_heading(wheel, toe_deg)


def _finite(x: float) -> bool:
    return isinstance(x, (int, float, np.floating, np.integer)) and math.isfinite(float(x))


@dataclass(frozen=True)
class WheelReading:
    """What a per-wheel estimator produces: heading and camber in degrees with 1σ.

    ``heading_deg``: housing x-axis on the horizontal plane against the
    reference heading, positive counter-clockwise from above.
    ``camber_deg``: positive when the wheel top leans outward. A NaN sigma
    means the uncertainty is unknown. ``valid=False`` marks a wheel with no
    trustworthy reading (heartbeat lost, not calibrated, …); its numbers are
    then ignored, so they may be NaN.
    ``camber_common_sigma_deg``: the part of ``camber_sigma_deg`` that every
    camber reading of this wheel shares (camber from gravity: the platform's
    gravity reference), so that combining two readings (runout) averages only
    the rest; NaN = not stated (then a later reading is taken to carry all of
    an earlier one's error, as a gyro's integrated drift does).
    """

    heading_deg: float
    camber_deg: float
    heading_sigma_deg: float = math.nan
    camber_sigma_deg: float = math.nan
    valid: bool = True
    camber_common_sigma_deg: float = math.nan

    def __post_init__(self) -> None:
        for name in ("heading_deg", "camber_deg", "heading_sigma_deg", "camber_sigma_deg"):
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.floating, np.integer)) or isinstance(v, bool):
                raise TypeError(f"WheelReading.{name} must be a number, got {type(v).__name__}")
        if not isinstance(self.valid, (bool, np.bool_)):
            raise TypeError(f"WheelReading.valid must be a bool, got {type(self.valid).__name__}")
        for name in ("heading_sigma_deg", "camber_sigma_deg", "camber_common_sigma_deg"):
            s = float(getattr(self, name))
            if s < 0 or math.isinf(s):
                raise ValueError(f"WheelReading.{name} must be ≥ 0 and finite (or NaN = unknown), got {s}")
        if self.valid:
            for name in ("heading_deg", "camber_deg"):
                if not _finite(getattr(self, name)):
                    raise ValueError(
                        f"WheelReading.{name} is {getattr(self, name)} but the reading is marked valid; "
                        "use WheelReading.missing() for a wheel without a reading"
                    )

    @classmethod
    def missing(cls) -> WheelReading:
        """An invalid reading: a wheel with nothing trustworthy to report."""
        return cls(math.nan, math.nan, math.nan, math.nan, valid=False)


@dataclass(frozen=True)
class Quantity:
    """One value of a result: degrees, 1σ in degrees, validity."""

    value_deg: float
    sigma_deg: float
    valid: bool


def _q(value: float, sigma: float, valid: bool) -> Quantity:
    if not valid:
        return Quantity(math.nan, math.nan, False)
    return Quantity(float(value), float(sigma), True)


def _rss(*terms: float) -> float:
    """√Σ(c·σ)² for already-weighted terms; NaN if any is NaN (unknown)."""
    return math.sqrt(sum(t * t for t in terms))


def _freeze(d: Mapping[str, Any]) -> Mapping[str, Any]:
    return MappingProxyType(dict(d))


def _none_if_nan(x: float) -> float | None:
    return None if math.isnan(x) else x


@dataclass(frozen=True)
class AlignmentResult:
    """Toe, total toe, thrust angle, camber, cross camber, steering-wheel angle.

    Per-wheel mappings are keyed FL, FR, RL, RR; per-axle ones ``front``,
    ``rear``. Values are degrees; ``sigma`` and ``valid`` have the same
    structure as the values (see :meth:`to_dict`). Build it with
    :func:`compute_alignment` or :func:`truth_result`.
    """

    toe_deg: Mapping[str, float]
    toe_thrust_deg: Mapping[str, float]
    camber_deg: Mapping[str, float]
    total_toe_deg: Mapping[str, float]
    cross_camber_deg: Mapping[str, float]
    thrust_angle_deg: float
    steering_wheel_angle_deg: float
    sigma: Mapping[str, Any] = field(repr=False)
    valid: Mapping[str, Any] = field(repr=False)

    @classmethod
    def _from_quantities(cls, q: Mapping[str, Any]) -> AlignmentResult:
        """Build from {name: Quantity | {key: Quantity}} (the to_dict structure)."""
        values: dict[str, Any] = {}
        sigmas: dict[str, Any] = {}
        valids: dict[str, Any] = {}
        for name in WHEEL_QUANTITIES + AXLE_QUANTITIES:
            sub = q[name]
            values[name] = _freeze({k: sub[k].value_deg for k in sub})
            sigmas[name] = _freeze({k: sub[k].sigma_deg for k in sub})
            valids[name] = _freeze({k: sub[k].valid for k in sub})
        for name in SCALAR_QUANTITIES:
            values[name] = q[name].value_deg
            sigmas[name] = q[name].sigma_deg
            valids[name] = q[name].valid
        return cls(**values, sigma=_freeze(sigmas), valid=_freeze(valids))

    def quantity(self, name: str, key: str | None = None) -> Quantity:
        """One value with its sigma and validity, e.g. ``quantity("total_toe_deg", "front")``."""
        if name in SCALAR_QUANTITIES:
            if key is not None:
                raise ValueError(f"{name} is a single value; it takes no key (got {key!r})")
            return Quantity(getattr(self, name), self.sigma[name], self.valid[name])
        if name in WHEEL_QUANTITIES or name in AXLE_QUANTITIES:
            keys = WHEELS if name in WHEEL_QUANTITIES else tuple(AXLES)
            if key not in keys:
                raise ValueError(f"{name} needs a key among {', '.join(keys)}, got {key!r}")
            return Quantity(getattr(self, name)[key], self.sigma[name][key], self.valid[name][key])
        raise ValueError(f"unknown quantity {name!r}; known: {', '.join(quantity_names())}")

    def quantities(self) -> Iterator[tuple[str, str | None, Quantity]]:
        """Every (name, key, Quantity) in a fixed display order."""
        for name, key in quantity_paths():
            yield name, key, self.quantity(name, key)

    @property
    def wheels_valid(self) -> Mapping[str, bool]:
        """Which wheels had a valid reading (the individual toe's validity)."""
        return self.valid["toe_deg"]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready data: values, ``sigma`` and ``valid`` in the same structure; NaN → None."""
        out: dict[str, Any] = {}
        sig: dict[str, Any] = {}
        val: dict[str, Any] = {}
        for name in WHEEL_QUANTITIES + AXLE_QUANTITIES:
            m = getattr(self, name)
            out[name] = {k: _none_if_nan(m[k]) for k in m}
            sig[name] = {k: _none_if_nan(self.sigma[name][k]) for k in m}
            val[name] = {k: bool(self.valid[name][k]) for k in m}
        for name in SCALAR_QUANTITIES:
            out[name] = _none_if_nan(getattr(self, name))
            sig[name] = _none_if_nan(self.sigma[name])
            val[name] = bool(self.valid[name])
        out["sigma"] = sig
        out["valid"] = val
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> AlignmentResult:
        """Inverse of :meth:`to_dict`; ``None`` reads as NaN. Raises ValueError naming a bad key."""
        if not isinstance(data, Mapping):
            raise ValueError(f"alignment result must be a mapping, got {type(data).__name__}")
        for part in ("sigma", "valid"):
            if not isinstance(data.get(part), Mapping):
                raise ValueError(f"alignment result: missing or malformed {part!r} section")
        sig, val = data["sigma"], data["valid"]

        def num(where: str, x: Any) -> float:
            if x is None:
                return math.nan
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise ValueError(f"alignment result: {where} must be a number or null, got {x!r}")
            return float(x)

        def flag(where: str, x: Any) -> bool:
            if not isinstance(x, bool):
                raise ValueError(f"alignment result: {where} must be true or false, got {x!r}")
            return x

        def one(where: str, v: Any, s: Any, ok: Any) -> Quantity:
            ok = flag(f"valid.{where}", ok)
            value, sigma = num(where, v), num(f"sigma.{where}", s)
            if ok and math.isnan(value):
                raise ValueError(f"alignment result: {where} is null but marked valid")
            return _q(value, sigma, ok)

        q: dict[str, Any] = {}
        for name in WHEEL_QUANTITIES + AXLE_QUANTITIES:
            keys = WHEELS if name in WHEEL_QUANTITIES else tuple(AXLES)
            for section, src in ((name, data), (f"sigma.{name}", sig), (f"valid.{name}", val)):
                sub = src.get(name)
                if not isinstance(sub, Mapping) or set(sub) != set(keys):
                    raise ValueError(
                        f"alignment result: {section} must have exactly the keys {', '.join(keys)}, got {sub!r}"
                    )
            q[name] = {k: one(f"{name}.{k}", data[name][k], sig[name][k], val[name][k]) for k in keys}
        for name in SCALAR_QUANTITIES:
            for section, src in ((name, data), (f"sigma.{name}", sig), (f"valid.{name}", val)):
                if name not in src:
                    raise ValueError(f"alignment result: missing {section}")
            q[name] = one(name, data[name], sig[name], val[name])
        return cls._from_quantities(q)


def quantity_paths() -> tuple[tuple[str, str | None], ...]:
    """Every (name, key) of a result in display order."""
    paths: list[tuple[str, str | None]] = []
    for name in ("toe_deg", "toe_thrust_deg", "total_toe_deg", "thrust_angle_deg",
                 "steering_wheel_angle_deg", "camber_deg", "cross_camber_deg"):
        if name in WHEEL_QUANTITIES:
            paths += [(name, w) for w in WHEELS]
        elif name in AXLE_QUANTITIES:
            paths += [(name, a) for a in AXLES]
        else:
            paths.append((name, None))
    return tuple(paths)


def quantity_names() -> tuple[str, ...]:
    return WHEEL_QUANTITIES + AXLE_QUANTITIES + SCALAR_QUANTITIES


def compute_alignment(readings: Mapping[str, WheelReading]) -> AlignmentResult:
    """The alignment of a vehicle from its four wheel readings (README "Conventions").

    ``readings`` must hold exactly FL, FR, RL, RR (use
    :meth:`WheelReading.missing` for a wheel without a reading). See the module
    docstring for every sign convention and the uncertainty model.
    """
    if not isinstance(readings, Mapping):
        raise TypeError(f"readings must be a mapping wheel → WheelReading, got {type(readings).__name__}")
    unknown = sorted(set(readings) - set(WHEELS))
    missing = [w for w in WHEELS if w not in readings]
    if unknown or missing:
        parts = []
        if unknown:
            parts.append(f"unknown wheel(s) {', '.join(map(repr, unknown))}")
        if missing:
            parts.append(f"missing {', '.join(missing)} (pass WheelReading.missing() for a wheel with no reading)")
        raise ValueError("readings must have exactly FL, FR, RL, RR: " + "; ".join(parts))
    for w in WHEELS:
        if not isinstance(readings[w], WheelReading):
            raise TypeError(f"readings[{w!r}] must be a WheelReading, got {type(readings[w]).__name__}")

    ok = {w: bool(readings[w].valid) for w in WHEELS}
    toe = {w: toe_from_heading(w, readings[w].heading_deg) if ok[w] else math.nan for w in WHEELS}
    s_toe = {w: float(readings[w].heading_sigma_deg) for w in WHEELS}
    camber = {w: float(readings[w].camber_deg) for w in WHEELS}
    s_cam = {w: float(readings[w].camber_sigma_deg) for w in WHEELS}

    q: dict[str, Any] = {
        "toe_deg": {w: _q(toe[w], s_toe[w], ok[w]) for w in WHEELS},
        "camber_deg": {w: _q(camber[w], s_cam[w], ok[w]) for w in WHEELS},
    }
    q["total_toe_deg"] = {
        a: _q(toe[l] + toe[r], _rss(s_toe[l], s_toe[r]), ok[l] and ok[r]) for a, (l, r) in AXLES.items()
    }
    q["cross_camber_deg"] = {
        a: _q(camber[l] - camber[r], _rss(s_cam[l], s_cam[r]), ok[l] and ok[r]) for a, (l, r) in AXLES.items()
    }
    rear_ok = ok["RL"] and ok["RR"]
    thrust = (toe["RL"] - toe["RR"]) / 2.0
    q["thrust_angle_deg"] = _q(thrust, 0.5 * _rss(s_toe["RL"], s_toe["RR"]), rear_ok)
    # toe_FL − thrust = toe_FL − toe_RL/2 + toe_RR/2 (and FR with + thrust): three independent terms.
    half_rear = (0.5 * s_toe["RL"], 0.5 * s_toe["RR"])
    q["toe_thrust_deg"] = {
        "FL": _q(toe["FL"] - thrust, _rss(s_toe["FL"], *half_rear), ok["FL"] and rear_ok),
        "FR": _q(toe["FR"] + thrust, _rss(s_toe["FR"], *half_rear), ok["FR"] and rear_ok),
        "RL": q["toe_deg"]["RL"],
        "RR": q["toe_deg"]["RR"],
    }
    # (toe_FL_thrust − toe_FR_thrust)/2 = (toe_FL − toe_FR − toe_RL + toe_RR)/2: each wheel weighs ½.
    swa = (toe["FL"] - toe["FR"]) / 2.0 - thrust
    q["steering_wheel_angle_deg"] = _q(
        swa, 0.5 * _rss(*(s_toe[w] for w in WHEELS)), all(ok.values())
    )
    return AlignmentResult._from_quantities(q)


def truth_result(toe_deg: Mapping[str, float], camber_deg: Mapping[str, float]) -> AlignmentResult:
    """The same derived values from a vehicle truth (toe vs the centreline, camber), sigma 0.

    So the demo's ``{"measured": …, "truth": …}`` have identical structure.
    """
    for what, m in (("toe_deg", toe_deg), ("camber_deg", camber_deg)):
        if not isinstance(m, Mapping) or set(m) != set(WHEELS):
            got = sorted(m) if isinstance(m, Mapping) else type(m).__name__
            raise ValueError(f"truth {what} must have exactly the keys FL, FR, RL, RR, got {got}")
        for w in WHEELS:
            if not _finite(m[w]):
                raise ValueError(f"truth {what}[{w!r}] must be a finite number, got {m[w]!r}")
    return compute_alignment(
        {w: WheelReading(heading_from_toe(w, float(toe_deg[w])), float(camber_deg[w]), 0.0, 0.0) for w in WHEELS}
    )


# --- units -----------------------------------------------------------------------------------------

def deg_to_dms(angle_deg: float) -> tuple[int, int, int, int]:
    """(sign ±1, degrees, minutes, seconds) of an angle, rounded to the nearest second.

    0.17° → (1, 0, 10, 12), i.e. 0°10′12″ (Infiniti's published total toe, ``toecan/specs/infiniti.json``).
    """
    if not _finite(angle_deg):
        raise ValueError(f"cannot convert {angle_deg!r} to degrees-minutes-seconds")
    total = round(abs(float(angle_deg)) * 3600.0)
    d, rest = divmod(total, 3600)
    m, s = divmod(rest, 60)
    sign = -1 if angle_deg < 0 and total else 1
    return sign, int(d), int(m), int(s)


def format_dm(angle_deg: float, seconds: bool = True, plus: bool = False) -> str:
    """Degrees-minutes text: ``0°10′12″`` (``seconds=True``) or ``0°10′`` (rounded to the minute).

    The sign is written once, in front (``-0°05′``). ``plus`` writes ``+`` for positive values.
    """
    if not seconds:
        sign, d, m, s = deg_to_dms(round(float(angle_deg) * 60.0) / 60.0)
    else:
        sign, d, m, s = deg_to_dms(angle_deg)
    text = f"{d}°{m:02d}′" + (f"{s:02d}″" if seconds else "")
    if sign < 0:
        return "-" + text
    return ("+" + text) if plus and (d or m or (seconds and s)) else text


_DM = re.compile(
    r"""^\s*(?P<sign>[+\-−])?\s*
        (?P<d>\d+(?:\.\d+)?)\s*°\s*
        (?:(?P<m>\d+(?:\.\d+)?)\s*['′]\s*)?
        (?:(?P<s>\d+(?:\.\d+)?)\s*(?:"|″|'')\s*)?$""",
    re.VERBOSE,
)


def parse_dm(text: str) -> float:
    """Decimal degrees from ``0°10′12″``, ``-0°10'``, ``0°10.2′`` or ``1.5°`` (ASCII ' and " accepted)."""
    if not isinstance(text, str):
        raise TypeError(f"parse_dm needs a string, got {type(text).__name__}")
    m = _DM.match(text)
    if not m:
        raise ValueError(f"not a degrees-minutes angle: {text!r} (expected e.g. 0°10′12″ or -0°10')")
    mins = float(m["m"]) if m["m"] else 0.0
    secs = float(m["s"]) if m["s"] else 0.0
    if mins >= 60 or secs >= 60:
        raise ValueError(f"minutes and seconds must be below 60 in {text!r}")
    value = float(m["d"]) + mins / 60.0 + secs / 3600.0
    return -value if m["sign"] in ("-", "−") else value


def _diameter(diameter_mm: float) -> float:
    if not _finite(diameter_mm) or diameter_mm <= 0:
        raise ValueError(f"reference diameter must be a positive number of millimetres, got {diameter_mm!r}")
    return float(diameter_mm)


def toe_mm(toe_deg: float, diameter_mm: float) -> float:
    """Toe as a length: ``D·tan τ`` at the reference diameter D (state D wherever you show it)."""
    if not _finite(toe_deg) or abs(toe_deg) >= 90:
        raise ValueError(f"toe must be a finite angle below 90°, got {toe_deg!r}")
    return _diameter(diameter_mm) * math.tan(math.radians(toe_deg))


def toe_deg_from_mm(toe_length_mm: float, diameter_mm: float) -> float:
    """Inverse of :func:`toe_mm`: ``atan(t / D)`` in degrees."""
    if not _finite(toe_length_mm):
        raise ValueError(f"toe length must be a finite number of millimetres, got {toe_length_mm!r}")
    return math.degrees(math.atan(toe_length_mm / _diameter(diameter_mm)))


def reference_diameter_mm(toe_length_mm: float, toe_deg: float) -> float:
    """The D a spec implies when it quotes a toe both in mm and in degrees: ``t / tan τ``."""
    if not _finite(toe_deg) or toe_deg == 0 or not _finite(toe_length_mm):
        raise ValueError("need a finite length and a non-zero finite angle to infer the diameter")
    d = toe_length_mm / math.tan(math.radians(toe_deg))
    if d <= 0:
        raise ValueError(f"length {toe_length_mm} mm and angle {toe_deg}° have opposite signs")
    return d


def significant_decimals(x: float, digits: int = 2, minimum: int = 0, maximum: int = 8) -> int:
    """Decimals that show ``|x|`` with ``digits`` significant digits, within [minimum, maximum].

    For uncertainties: a navigation-grade 1σ of 0.00047° needs 5 decimals
    (``0.00047``), where a fixed 3 would print ``0.000`` and say nothing.
    """
    x = abs(float(x))
    if not math.isfinite(x) or x == 0.0:
        return minimum
    return max(minimum, min(maximum, digits - 1 - math.floor(math.log10(x))))


def format_sigma(sigma_deg: float, digits: int = 2, minimum: int = 3) -> str:
    """A 1σ in degrees with ``digits`` significant digits and at least ``minimum`` decimals: ``0.00047``."""
    return f"{sigma_deg:.{significant_decimals(sigma_deg, digits, minimum)}f}"
