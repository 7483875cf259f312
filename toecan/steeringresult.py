"""The steering sweep's results for the front axle: caster, SAI, included angle, cross values, toe-out on turns.

What the reports, the spec check and the bus carry from one caster sweep
(the math that finds the steering axis is ``toecan.steering``). The
structure mirrors :class:`toecan.alignment.AlignmentResult`: values in
degrees, and ``sigma`` (1σ) and ``valid`` in the same shape, so the JSON
``measured`` object holds both side by side:

- ``caster_deg``, ``sai_deg``, ``included_angle_deg``: keyed FL, FR.
  Caster is the steering axis's tilt in the side view, positive when its top
  leans rearward, referenced to the thrust line; SAI its tilt in the front
  view, positive when its top leans inward; the included angle is SAI +
  camber (camber of the sweep's centre pose).
- ``cross_caster_deg``, ``cross_sai_deg``: left − right (FL − FR).
- ``toe_out_on_turns_deg``: keyed ``left`` (left turn: FR, the outer wheel,
  while FL, the inner one, is at ``toot_inner_deg``) and ``right`` (FL outer,
  FR inner); steer angles as magnitudes. Valid only when the sweep reached
  the toe-out-on-turns angle (20°).

An invalid value is NaN (``null`` in JSON), never a stale number. Errors of
the two wheels are taken as independent (cross values add their variances).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from toecan.alignment import Quantity

__all__ = [
    "FRONT_WHEELS",
    "TURNS",
    "STEERING_WHEEL_QUANTITIES",
    "STEERING_TURN_QUANTITIES",
    "STEERING_SCALAR_QUANTITIES",
    "STEERING_LABELS",
    "SteeringResult",
    "steering_paths",
    "steering_names",
]

FRONT_WHEELS: tuple[str, ...] = ("FL", "FR")
TURNS: tuple[str, ...] = ("left", "right")
STEERING_WHEEL_QUANTITIES: tuple[str, ...] = ("caster_deg", "sai_deg", "included_angle_deg")
STEERING_TURN_QUANTITIES: tuple[str, ...] = ("toe_out_on_turns_deg",)
STEERING_SCALAR_QUANTITIES: tuple[str, ...] = ("cross_caster_deg", "cross_sai_deg")
STEERING_LABELS: Mapping[str, str] = MappingProxyType({
    "caster_deg": "Caster",
    "sai_deg": "SAI",
    "included_angle_deg": "Included angle",
    "cross_caster_deg": "Cross caster",
    "cross_sai_deg": "Cross SAI",
    "toe_out_on_turns_deg": "Toe-out on turns (outer wheel)",
})


def steering_names() -> tuple[str, ...]:
    return STEERING_WHEEL_QUANTITIES + STEERING_SCALAR_QUANTITIES + STEERING_TURN_QUANTITIES


def steering_paths() -> tuple[tuple[str, str | None], ...]:
    """Every (name, key) of a steering result in display order."""
    paths: list[tuple[str, str | None]] = []
    for name in ("caster_deg", "cross_caster_deg", "sai_deg", "cross_sai_deg", "included_angle_deg",
                 "toe_out_on_turns_deg"):
        if name in STEERING_WHEEL_QUANTITIES:
            paths += [(name, w) for w in FRONT_WHEELS]
        elif name in STEERING_TURN_QUANTITIES:
            paths += [(name, t) for t in TURNS]
        else:
            paths.append((name, None))
    return tuple(paths)


def _keys(name: str) -> tuple[str, ...] | None:
    if name in STEERING_WHEEL_QUANTITIES:
        return FRONT_WHEELS
    if name in STEERING_TURN_QUANTITIES:
        return TURNS
    if name in STEERING_SCALAR_QUANTITIES:
        return None
    raise ValueError(f"unknown steering quantity {name!r}; known: {', '.join(steering_names())}")


def _q(value: float, sigma: float, valid: bool) -> Quantity:
    if not valid or not math.isfinite(value):
        return Quantity(math.nan, math.nan, False)
    return Quantity(float(value), float(sigma), True)


def _n(x: float) -> float | None:
    return None if math.isnan(x) else x


@dataclass(frozen=True)
class SteeringResult:
    """One sweep's front-axle results (see the module docstring); build with :meth:`from_wheels`.

    ``quantities`` maps each name to a ``Quantity`` (scalars) or to
    ``{key: Quantity}``. ``method`` names the estimator of caster and SAI
    (``"direct"`` or ``"camber_change"``, ``toecan.steering``); ``sweep_deg`` the sweep's
    angle each way; ``toot_inner_deg`` the inner wheel's angle of the
    toe-out-on-turns values (NaN when not measured).
    """

    quantities: Mapping[str, Any] = field(repr=False)
    method: str = "camber_change"
    sweep_deg: float = 10.0
    toot_inner_deg: float = math.nan

    def __post_init__(self) -> None:
        for name in steering_names():
            keys = _keys(name)
            q = self.quantities.get(name)
            if keys is None:
                if not isinstance(q, Quantity):
                    raise ValueError(f"SteeringResult: {name} must be a Quantity, got {q!r}")
            elif not isinstance(q, Mapping) or set(q) != set(keys):
                raise ValueError(f"SteeringResult: {name} must have exactly the keys {', '.join(keys)}, got {q!r}")

    @classmethod
    def from_wheels(
        cls,
        caster: Mapping[str, Quantity],
        sai: Mapping[str, Quantity],
        camber: Mapping[str, Quantity],
        *,
        toe_out_on_turns: Mapping[str, Quantity] | None = None,
        toot_inner_deg: float = math.nan,
        method: str = "camber_change",
        sweep_deg: float = 10.0,
    ) -> SteeringResult:
        """Per front wheel caster, SAI and camber (centre pose) → every result with its 1σ and validity.

        Included angle = SAI + camber (σ added in quadrature); cross caster and
        cross SAI = FL − FR. ``toe_out_on_turns``: ``{"left": .., "right": ..}``
        (missing: not measured).
        """
        def get(m: Mapping[str, Quantity], w: str) -> Quantity:
            q = m.get(w)
            return q if isinstance(q, Quantity) else Quantity(math.nan, math.nan, False)

        c = {w: get(caster, w) for w in FRONT_WHEELS}
        s = {w: get(sai, w) for w in FRONT_WHEELS}
        k = {w: get(camber, w) for w in FRONT_WHEELS}

        def combine(a: Quantity, b: Quantity, sign: float) -> Quantity:
            return _q(a.value_deg + sign * b.value_deg, math.hypot(a.sigma_deg, b.sigma_deg), a.valid and b.valid)

        toot = toe_out_on_turns or {}
        q: dict[str, Any] = {
            "caster_deg": {w: _q(c[w].value_deg, c[w].sigma_deg, c[w].valid) for w in FRONT_WHEELS},
            "sai_deg": {w: _q(s[w].value_deg, s[w].sigma_deg, s[w].valid) for w in FRONT_WHEELS},
            "included_angle_deg": {w: combine(s[w], k[w], +1.0) for w in FRONT_WHEELS},
            "cross_caster_deg": combine(c["FL"], c["FR"], -1.0),
            "cross_sai_deg": combine(s["FL"], s["FR"], -1.0),
            "toe_out_on_turns_deg": {t: _q(get(toot, t).value_deg, get(toot, t).sigma_deg, get(toot, t).valid)
                                     for t in TURNS},
        }
        return cls(MappingProxyType(q), method=method, sweep_deg=float(sweep_deg), toot_inner_deg=float(toot_inner_deg))

    @classmethod
    def missing(cls) -> SteeringResult:
        """No sweep: every value invalid."""
        return cls.from_wheels({}, {}, {})

    def quantity(self, name: str, key: str | None = None) -> Quantity:
        """One value with its 1σ and validity, e.g. ``quantity("caster_deg", "FL")``."""
        keys = _keys(name)
        if keys is None:
            if key is not None:
                raise ValueError(f"{name} is a single value; it takes no key (got {key!r})")
            return self.quantities[name]
        if key not in keys:
            raise ValueError(f"{name} needs a key among {', '.join(keys)}, got {key!r}")
        return self.quantities[name][key]

    def value(self, name: str, key: str | None = None) -> float:
        return self.quantity(name, key).value_deg

    def items(self) -> Iterator[tuple[str, str | None, Quantity]]:
        """Every (name, key, Quantity) in display order."""
        for name, key in steering_paths():
            yield name, key, self.quantity(name, key)

    @property
    def any_valid(self) -> bool:
        return any(q.valid for _, _, q in self.items())

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: values, ``sigma`` and ``valid`` in the same structure as ``AlignmentResult.to_dict``."""
        out: dict[str, Any] = {}
        sig: dict[str, Any] = {}
        val: dict[str, Any] = {}
        for name in steering_names():
            keys = _keys(name)
            if keys is None:
                q = self.quantity(name)
                out[name], sig[name], val[name] = _n(q.value_deg), _n(q.sigma_deg), q.valid
            else:
                out[name] = {k: _n(self.quantity(name, k).value_deg) for k in keys}
                sig[name] = {k: _n(self.quantity(name, k).sigma_deg) for k in keys}
                val[name] = {k: self.quantity(name, k).valid for k in keys}
        out["sigma"] = sig
        out["valid"] = val
        return out

    def meta(self) -> dict[str, Any]:
        """How the values were measured: method, sweep angle, the toe-out-on-turns inner angle."""
        return {"method": self.method, "sweep_deg": self.sweep_deg, "toot_inner_deg": _n(self.toot_inner_deg)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], meta: Mapping[str, Any] | None = None) -> SteeringResult:
        """Inverse of :meth:`to_dict` (the steering keys of a ``measured`` object; others are ignored)."""
        if not isinstance(data, Mapping) or not isinstance(data.get("sigma"), Mapping) \
                or not isinstance(data.get("valid"), Mapping):
            raise ValueError("steering result: expected values with 'sigma' and 'valid' sections")
        sig, val = data["sigma"], data["valid"]

        def one(where: str, v: Any, s: Any, ok: Any) -> Quantity:
            if not isinstance(ok, bool):
                raise ValueError(f"steering result: valid.{where} must be true or false, got {ok!r}")
            for what, x in ((where, v), (f"sigma.{where}", s)):
                if x is not None and (isinstance(x, bool) or not isinstance(x, (int, float))):
                    raise ValueError(f"steering result: {what} must be a number or null, got {x!r}")
            if ok and v is None:
                raise ValueError(f"steering result: {where} is null but marked valid")
            return _q(math.nan if v is None else float(v), math.nan if s is None else float(s), ok)

        q: dict[str, Any] = {}
        try:
            for name in steering_names():
                keys = _keys(name)
                if keys is None:
                    q[name] = one(name, data[name], sig[name], val[name])
                else:
                    q[name] = {k: one(f"{name}.{k}", data[name][k], sig[name][k], val[name][k]) for k in keys}
        except (KeyError, TypeError) as exc:
            raise ValueError(f"steering result: missing or malformed {exc}") from None
        m = dict(meta or {})
        inner = m.get("toot_inner_deg")
        return cls(MappingProxyType(q), method=str(m.get("method", "camber_change")),
                   sweep_deg=float(m.get("sweep_deg", 10.0)),
                   toot_inner_deg=math.nan if inner is None else float(inner))
