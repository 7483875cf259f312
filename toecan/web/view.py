"""What the technician's screen shows, as JSON-ready data: live readings, events, the top view's drawing.

Pure functions (no threads, no HTTP): a ``LiveReading`` becomes gauges
(per wheel, per axle, single values) against the specification with
nominal, tolerance band, in/out status and 1σ, already written in the
display units the way the report writes them (``toecan.report``); the
page only places them. The gauge list is data-driven: every per-wheel
quantity of ``toecan.alignment.WHEEL_QUANTITIES`` except centreline toe
(the page shows toe as the report does: front against the thrust line,
rear against the centreline; front against the centreline, and labelled so,
while the rear wheels are invalid), so a quantity added there (caster)
appears without a change here.

Wheel health comes from the master's own reasons (``WheelLive.reasons``:
"lost", "not calibrated", "moving", …): a wheel that is not valid has no
number (``null``), never its last value.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from toecan.alignment import (
    AXLE_QUANTITIES,
    AXLES,
    SCALAR_QUANTITIES,
    WHEEL_QUANTITIES,
    WHEELS,
    AlignmentResult,
    heading_from_toe,
    toe_mm,
)
from toecan.master import LiveReading, MasterEvent
from toecan.report import DRAW_CLAMP_DEG, DRAW_FACTOR, STATUS_COLOURS, UNITS, AlignmentReport
from toecan.spec import SpecCheck, VehicleSpec

__all__ = ["Units", "wheel_gauge_names", "reading_view", "result_view", "event_view", "top_view_state", "health_text"]

_TOE_LIKE = ("toe_deg", "toe_thrust_deg", "total_toe_deg")
_NO_SPEC = VehicleSpec("no specification", "none", {}, origin="<none>")


class Units:
    """The display units (``deg``, ``dm`` or ``mm`` at the reference diameter D), as the report takes them."""

    def __init__(self, units: str = "deg", rim_diameter_mm: float | None = None) -> None:
        if units not in UNITS:
            raise ValueError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
        self.units, self.d_mm = AlignmentReport._units(units, rim_diameter_mm)

    def text(self, name: str, value: float | None, sigma_deg: float | None = None) -> str | None:
        """A value as the report writes it ("+0.052°", "+0°03′07″", "+0.37 mm"); None when invalid/absent."""
        if value is None or not math.isfinite(value):
            return None
        return AlignmentReport._fmt(name, value, self.units, self.d_mm, sigma_deg=sigma_deg)

    def sigma_text(self, name: str, sigma_deg: float) -> str | None:
        if not math.isfinite(sigma_deg):
            return None
        return "±" + AlignmentReport._fmt(name, sigma_deg, self.units, self.d_mm, sigma=True)

    def number(self, name: str, value: float | None) -> float | None:
        """A value as a number in the unit the gauge's scale uses: mm for toe with ``mm``, degrees otherwise."""
        if value is None or not math.isfinite(value):
            return None
        if self.units == "mm" and name in _TOE_LIKE:
            assert self.d_mm is not None
            return toe_mm(value, self.d_mm)
        return float(value)

    def unit(self, name: str) -> str:
        return "mm" if self.units == "mm" and name in _TOE_LIKE else "°"

    def note(self) -> str:
        if self.units == "mm":
            return f"toe and total toe in mm at D = {self.d_mm:g} mm (D·tan τ), other angles in degrees"
        return "degrees-minutes-seconds" if self.units == "dm" else "decimal degrees"


def wheel_gauge_names() -> tuple[str, ...]:
    """The per-wheel quantities with a gauge: toe (thrust line front, centreline rear), camber, and any added one."""
    return tuple(n for n in WHEEL_QUANTITIES if n != "toe_deg")


def health_text(valid: bool, reasons: tuple[str, ...] | list[str]) -> str:
    """A wheel's health in words: "live", or the master's reasons ("lost", "moving, not zeroed")."""
    if valid:
        return "live"
    return ", ".join(reasons) if reasons else "no reading"


_SHORT = {"toe_thrust_deg": "Toe", "toe_deg": "Toe (centreline)", "camber_deg": "Camber",
          "total_toe_deg": "Total toe", "cross_camber_deg": "Cross camber", "thrust_angle_deg": "Thrust angle",
          "steering_wheel_angle_deg": "Steering-wheel angle"}


def _short_label(name: str) -> str:
    if name in _SHORT:
        return _SHORT[name]
    base = name[:-4] if name.endswith("_deg") else name
    return base.replace("_", " ").capitalize()


def _gauge(c: SpecCheck, units: Units) -> dict[str, Any]:
    valid = c.status != "invalid" and math.isfinite(c.value_deg)
    return {
        "id": c.path,
        "quantity": c.name,
        "key": c.key,
        "label": c.label,
        "short": _short_label(c.name),
        "status": c.status,
        "valid": valid,
        "value_deg": c.value_deg if valid else None,
        "sigma_deg": c.sigma_deg if valid and math.isfinite(c.sigma_deg) else None,
        "value": units.number(c.name, c.value_deg) if valid else None,
        "text": units.text(c.name, c.value_deg, c.sigma_deg) if valid else None,
        "sigma_text": units.sigma_text(c.name, c.sigma_deg) if valid else None,
        "nominal": units.number(c.name, c.nominal_deg),
        "min": units.number(c.name, c.min_deg),
        "max": units.number(c.name, c.max_deg),
        "nominal_text": units.text(c.name, c.nominal_deg),
        "min_text": units.text(c.name, c.min_deg),
        "max_text": units.text(c.name, c.max_deg),
        "unit": units.unit(c.name),
    }


def top_view_state(checks: Mapping[str, SpecCheck], units: Units) -> dict[str, Any]:
    """What changes in the report's top view (``toecan.report``'s SVG, ids ``after-…``) from one reading.

    Angles are the drawn ones (×``DRAW_FACTOR``, clamped at ``DRAW_CLAMP_DEG``; SVG rotate() is clockwise on
    screen), colours the report's; texts are plain strings the page sets with ``textContent``.
    """

    def clamp(a: float) -> float:
        return max(-DRAW_CLAMP_DEG, min(DRAW_CLAMP_DEG, a))

    def colour(status: str) -> str:
        return STATUS_COLOURS[status]

    out: dict[str, Any] = {"wheels": {}, "axles": {}}
    for w in WHEELS:
        toe_c, toe_l, cam = checks[f"toe_thrust_deg.{w}"], checks[f"toe_deg.{w}"], checks[f"camber_deg.{w}"]
        statuses = [toe_c.status, toe_l.status]
        toe_status = next((s for s in ("out", "in", "invalid", "no tolerance") if s in statuses), "not specified")
        invalid = toe_c.status == "invalid" and toe_l.status == "invalid"
        toe_value = toe_c.value_deg if math.isfinite(toe_c.value_deg) else toe_l.value_deg
        angle = 0.0 if not math.isfinite(toe_value) else -clamp(DRAW_FACTOR * heading_from_toe(w, toe_value))
        lean = 0.0 if not math.isfinite(cam.value_deg) else clamp(DRAW_FACTOR * cam.value_deg)
        lean = -lean if w in ("FL", "RL") else lean
        name = "toe_thrust_deg" if math.isfinite(toe_c.value_deg) else "toe_deg"
        toe_txt = units.text(name, toe_value, (toe_c if name == "toe_thrust_deg" else toe_l).sigma_deg)
        cam_txt = units.text("camber_deg", cam.value_deg, cam.sigma_deg)
        out["wheels"][w] = {
            "angle": round(angle, 2), "lean": round(lean, 2), "invalid": invalid,
            "toe_status": toe_status, "toe_fill": colour(toe_status),
            "camber_status": cam.status, "camber_fill": colour(cam.status),
            "toe_text": "invalid" if invalid or toe_txt is None else f"toe {toe_txt}",
            "camber_text": "no reading" if cam_txt is None else f"camber {cam_txt}",
        }
    for a in AXLES:
        tt, cc = checks[f"total_toe_deg.{a}"], checks[f"cross_camber_deg.{a}"]
        out["axles"][a] = {
            "total_toe_text": f"total toe {units.text('total_toe_deg', tt.value_deg, tt.sigma_deg) or 'invalid'}",
            "total_toe_status": tt.status,
            "cross_camber_text":
                f"cross camber {units.text('cross_camber_deg', cc.value_deg, cc.sigma_deg) or 'invalid'}",
            "cross_camber_status": cc.status,
        }
    th, swa = checks["thrust_angle_deg"], checks["steering_wheel_angle_deg"]
    out["thrust"] = {
        "valid": math.isfinite(th.value_deg),
        "angle": round(clamp(DRAW_FACTOR * th.value_deg), 3) if math.isfinite(th.value_deg) else 0.0,
        "status": th.status,
        "stroke": colour(th.status) if th.status in ("in", "out") else "#555",
        "text": f"thrust angle {units.text('thrust_angle_deg', th.value_deg, th.sigma_deg) or 'invalid'}",
        "swa_text": "steering-wheel angle "
                    f"{units.text('steering_wheel_angle_deg', swa.value_deg, swa.sigma_deg) or 'invalid'}",
        "swa_status": swa.status,
    }
    return out


def _view(result: AlignmentResult, wheel_state: Mapping[str, dict[str, Any]], spec: VehicleSpec | None,
          units: Units) -> dict[str, Any]:
    checks = (spec or _NO_SPEC).check(result)
    by_path = {c.path: c for c in checks}
    wheels: dict[str, Any] = {}
    per_wheel = wheel_gauge_names()
    for w in WHEELS:
        gauges = []
        for n in per_wheel:
            c = by_path.get(f"{n}.{w}")
            if c is None:
                continue
            fallback = by_path.get(f"toe_deg.{w}")
            centreline = n == "toe_thrust_deg" and c.status == "invalid" and fallback is not None \
                and fallback.status != "invalid"
            g = _gauge(fallback if centreline else c, units)  # type: ignore[arg-type]  # fallback is set then
            g["slot"] = f"{n}.{w}"  # the same place on the page whichever toe it shows
            if centreline:
                g["short"] = "Toe (centreline: rear invalid)"
            gauges.append(g)
        wheels[w] = {**wheel_state[w], "gauges": gauges}
    axles = {a: [_gauge(by_path[f"{n}.{a}"], units) for n in AXLE_QUANTITIES if f"{n}.{a}" in by_path]
             for a in AXLES}
    single = [_gauge(by_path[n], units) for n in SCALAR_QUANTITIES if n in by_path]
    for g in [g for gs in axles.values() for g in gs] + single:
        g["slot"] = g["id"]
    return {"wheels": wheels, "axles": axles, "single": single, "top_view": top_view_state(by_path, units)}


def reading_view(reading: LiveReading, spec: VehicleSpec | None, units: Units) -> dict[str, Any]:
    """One live reading for the page: per-wheel health and gauges, axle and single gauges, the top view."""
    state: dict[str, dict[str, Any]] = {}
    for w in WHEELS:
        lw = reading.wheels.get(w)
        valid = bool(lw is not None and lw.valid)
        reasons = list(lw.reasons) if lw is not None else ["no reading"]
        state[w] = {"valid": valid, "health": health_text(valid, reasons), "reasons": reasons,
                    "alive": bool(lw.alive) if lw is not None else False,
                    "reanchored": bool(lw.reanchored) if lw is not None else False}
    return {"type": "reading", "epoch": reading.epoch, "t_s": reading.t_s, "valid": reading.valid,
            **_view(reading.result, state, spec, units)}


def result_view(result: AlignmentResult, spec: VehicleSpec | None, units: Units) -> dict[str, Any]:
    """The procedure's final result in the same shape (health "result": the report's values, not live ones)."""
    state: dict[str, dict[str, Any]] = {
        w: {"valid": bool(result.wheels_valid[w]), "health": "result" if result.wheels_valid[w] else "invalid",
            "reasons": [], "alive": False, "reanchored": False} for w in WHEELS}
    return {"type": "result", **_view(result, state, spec, units)}


def event_view(ev: MasterEvent) -> dict[str, Any]:
    """An event as the terminal prints it (``[kind] WHEEL message``), with its parts."""
    who = f"{ev.wheel} " if ev.wheel else ""
    fraction = ev.data.get("fraction")
    return {
        "type": "event",
        "kind": ev.kind.value,
        "wheel": ev.wheel,
        "message": ev.message,
        "line": f"[{ev.kind.value}] {who}{ev.message}",
        "t_s": ev.t_s,
        "step": ev.data.get("step"),
        "fraction": float(fraction) if isinstance(fraction, (int, float)) and math.isfinite(fraction) else None,
    }
