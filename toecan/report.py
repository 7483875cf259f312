"""Alignment reports against a vehicle specification: terminal text, JSON, HTML with an SVG top view.

A report holds the result after adjustment (``after``, the ``measured`` of the
JSON contract), optionally the result before adjustment, the vehicle truth
(simulations) and the specification, and checks both results against it
(:meth:`toecan.spec.VehicleSpec.check`). Without a specification every value
is "not specified". Nothing here computes alignment: it only formats results.
A steering sweep's results (``toecan.steeringresult.SteeringResult``: caster,
SAI, included angle, cross caster/SAI, toe-out on turns) join them when given:
in ``measured`` (and ``truth``/``before``) beside the other quantities, with
their ``sigma`` and ``valid``, in the checks, the tables and the top view
(caster and SAI beside each front wheel).

The report leads with the verdict (in / out of tolerance / incomplete, before
and after), the vehicle and the job (:class:`Job`: make, model, VIN or
plate, technician, shop, date), then the values per angle. Uncertainties are
written with two significant digits and the values with the decimals their
1σ supports, so a navigation-grade 1σ reads ``±0.00047°``, not ``±0.000°``;
JSON floats are rounded the same way (values to 1e-5°, 1σ to two significant
digits). Free metadata (``meta``) is shown as tables, never as raw JSON.

Display units: decimal degrees (``deg``), degrees-minutes-seconds (``dm``), or
millimetres of toe at a stated reference diameter D (``mm``: ``D·tan τ``
applied to individual and total toe; the other angles stay in degrees).

The HTML page is self-contained (inline CSS and SVG, no external resource) and
well-formed XML. Its top view draws each wheel turned by its toe and, beside
it, a small front view (seen from behind the vehicle) leaning by its camber,
both exaggerated ``DRAW_FACTOR`` times (clamped at ``DRAW_CLAMP_DEG``); green
in tolerance, red out, grey invalid or not specified.
"""

from __future__ import annotations

import datetime as _dt
import html
from dataclasses import dataclass
import json
import math
import re
import sys
from collections.abc import Mapping, Sequence
from typing import Any

from toecan.alignment import (
    AXLES,
    WHEELS,
    AlignmentResult,
    format_dm,
    heading_from_toe,
    is_left,
    significant_decimals,
    toe_mm,
)
from toecan.spec import SpecCheck, VehicleSpec
from toecan.steeringresult import STEERING_LABELS, SteeringResult

__all__ = ["REPORT_FORMAT", "UNITS", "DRAW_FACTOR", "DRAW_CLAMP_DEG", "STATUS_COLOURS", "VALUE_DECIMALS_JSON",
           "Job", "AlignmentReport", "result_json"]

REPORT_FORMAT = "toecan-report/1"
UNITS = ("deg", "dm", "mm")
DRAW_FACTOR = 20.0
"""Toe, camber and thrust angle are drawn this many times larger than they are."""
DRAW_CLAMP_DEG = 30.0
"""Drawn angles are clamped here so that a wild value still gives a readable picture."""
STATUS_COLOURS: Mapping[str, str] = {
    "in": "#2e9d48",
    "out": "#d62728",
    "invalid": "#9e9e9e",
    "not specified": "#9e9e9e",
    "no tolerance": "#9e9e9e",
}
_TOE_LIKE = ("toe_deg", "toe_thrust_deg", "total_toe_deg")
_ANSI = {"in": "\x1b[32m", "out": "\x1b[1;31m", "grey": "\x1b[90m", "reset": "\x1b[0m"}
_STATUS_TEXT = {"in": "in", "out": "OUT", "invalid": "invalid", "not specified": "—", "no tolerance": "no tol."}
_NO_SPEC = VehicleSpec("no specification", "none", {}, origin="<none>")
VALUE_DECIMALS_JSON = 5
"""Angles in the JSON are rounded to 1e-5° (a tenth of the best grade's 1σ); 1σ to two significant digits."""
_VERDICT_COLOURS = {"in": "#2e9d48", "out": "#d62728", "incomplete": "#b26a00", "not judged": "#666666"}


@dataclass(frozen=True)
class Job:
    """The vehicle and the job a report is about, as a garage writes them on the sheet.

    Every field is optional free text (one line, at most 100 characters);
    ``vin`` is checked as an ISO 3779 VIN (17 characters, digits and capital
    letters without I, O, Q) because a mistyped VIN files the report under
    another car; ``date`` is an ISO date (``YYYY-MM-DD``), by default the
    report's date. ``technician`` is the person who did the job (the
    ``--operator`` option of ``toecan master`` names who carries out the
    actions: the terminal or the simulation).
    """

    make: str | None = None
    model: str | None = None
    vin: str | None = None
    plate: str | None = None
    technician: str | None = None
    shop: str | None = None
    date: str | None = None

    FIELDS = ("make", "model", "vin", "plate", "technician", "shop", "date")
    LABELS = {"make": "Make", "model": "Model", "vin": "VIN", "plate": "Plate", "technician": "Technician",
              "shop": "Shop", "date": "Date"}

    def __post_init__(self) -> None:
        for name in self.FIELDS:
            value = getattr(self, name)
            if value is None:
                continue
            if not isinstance(value, str):
                raise ValueError(f"job {name} must be text, got {type(value).__name__}")
            text: str | None = " ".join(value.split())
            if not text:
                text = None
            elif len(text) > 100 or _XML_BAD.search(text) or any(ord(ch) < 32 or ord(ch) == 127 for ch in text):
                raise ValueError(f"job {name} must be one line of at most 100 printable characters, got {value!r}")
            elif name == "vin":
                text = text.upper().replace(" ", "")
                if not re.fullmatch(r"[A-HJ-NPR-Z0-9]{17}", text):
                    raise ValueError(f"VIN must be 17 characters, digits and capital letters except I, O and Q "
                                     f"(ISO 3779), got {value!r}; use the plate for a vehicle without one")
            elif name == "date":
                try:
                    text = _dt.date.fromisoformat(text).isoformat()
                except ValueError:
                    raise ValueError(f"job date must be an ISO date YYYY-MM-DD, got {value!r}") from None
            object.__setattr__(self, name, text)

    def to_dict(self) -> dict[str, str]:
        """The fields that are set."""
        return {k: getattr(self, k) for k in self.FIELDS if getattr(self, k) is not None}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> Job:
        if data is None:
            return cls()
        if not isinstance(data, Mapping):
            raise ValueError(f"job must be an object, got {type(data).__name__}")
        unknown = sorted(set(data) - set(cls.FIELDS))
        if unknown:
            raise ValueError(f"job: unknown key(s) {', '.join(unknown)}; known: {', '.join(cls.FIELDS)}")
        return cls(**{k: data.get(k) for k in cls.FIELDS})

    @property
    def vehicle(self) -> str | None:
        """``make model`` as one name, or None."""
        name = " ".join(x for x in (self.make, self.model) if x)
        return name or None


def _round_sigma(x: float) -> float:
    return round(x, significant_decimals(x, 2, 0, 12))


def _rounded(data: Any, sigma: bool = False) -> Any:
    """A result's JSON with angles to VALUE_DECIMALS_JSON decimals and 1σ to two significant digits."""
    if isinstance(data, Mapping):
        return {k: _rounded(v, sigma or k in ("sigma", "sigma_deg")) for k, v in data.items()}
    if isinstance(data, float):
        return _round_sigma(data) if sigma else round(data, VALUE_DECIMALS_JSON)
    return data


def result_json(result: AlignmentResult) -> dict[str, Any]:
    """``result.to_dict()`` rounded as the report's JSON rounds it (for live JSON lines beside the report)."""
    return _rounded(result.to_dict())


def _value_decimals(sigma_deg: float) -> int:
    """Decimals of a value in degrees: 3, or more where its 1σ is finer (one digit of the σ's first two)."""
    return significant_decimals(sigma_deg, 1, 3, 5)


def _scalar_text(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _is_scalar(v: Any) -> bool:
    return v is None or isinstance(v, (str, int, float, bool))


def _grid(v: Any) -> list[str] | None:
    """The column names when ``v`` is a mapping of mappings of scalars (a table), else None."""
    if not isinstance(v, Mapping) or not v or not all(isinstance(r, Mapping) and r for r in v.values()):
        return None
    cols: list[str] = []
    for r in v.values():
        for k, x in r.items():
            if not _is_scalar(x) and not (isinstance(x, (list, tuple)) and all(_is_scalar(y) for y in x)):
                return None
            if k not in cols:
                cols.append(str(k))
    return cols


def _cell_text(v: Any) -> str:
    if isinstance(v, (list, tuple)):
        return ", ".join(_scalar_text(x) for x in v) if v else "—"
    return _scalar_text(v)


def _flat_text(v: Any) -> str:
    """A mapping of scalars or a list on one line: ``calibrate 12.3, zero 5.1``."""
    if isinstance(v, Mapping):
        return ", ".join(f"{k} {_flat_text(x)}" for k, x in v.items()) if v else "—"
    if isinstance(v, (list, tuple)):
        return ", ".join(_flat_text(x) for x in v) if v else "—"
    return _scalar_text(v)


def _worst(statuses: Sequence[str]) -> str:
    """One status for a drawn element made of several checks: out > in > invalid > no tolerance > n/s."""
    for s in ("out", "in", "invalid", "no tolerance"):
        if s in statuses:
            return s
    return "not specified"


def _specified(c: SpecCheck) -> bool:
    return c.nominal_deg is not None or c.min_deg is not None or c.max_deg is not None


_XML_BAD = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f]")


def _esc(text: Any) -> str:
    """Text safe inside XML/HTML elements and attributes."""
    return html.escape(_XML_BAD.sub("", str(text)), quote=True)


class AlignmentReport:
    """An alignment report: before/after results against a specification.

    ``meta`` is free JSON-serialisable data shown in every form, as tables
    (seed, IMU grade, calibration summaries, bus counters…); ``time`` (UTC,
    ISO 8601) is added unless given. ``job``: the vehicle and the job
    (:class:`Job` or its dict); its date defaults to ``meta["time"]``'s.
    """

    def __init__(
        self,
        after: AlignmentResult,
        spec: VehicleSpec | None = None,
        before: AlignmentResult | None = None,
        truth: AlignmentResult | None = None,
        meta: Mapping[str, Any] | None = None,
        job: Job | Mapping[str, Any] | None = None,
        steering: SteeringResult | None = None,
        steering_before: SteeringResult | None = None,
        steering_truth: SteeringResult | None = None,
    ) -> None:
        for name, value, required in (("after", after, True), ("before", before, False), ("truth", truth, False)):
            if (value is not None or required) and not isinstance(value, AlignmentResult):
                raise TypeError(f"AlignmentReport {name} must be an AlignmentResult, got {type(value).__name__}")
        for label, sweep in (("steering", steering), ("steering_before", steering_before),
                             ("steering_truth", steering_truth)):
            if sweep is not None and not isinstance(sweep, SteeringResult):
                raise TypeError(f"AlignmentReport {label} must be a SteeringResult, got {type(sweep).__name__}")
        if spec is not None and not isinstance(spec, VehicleSpec):
            raise TypeError(f"AlignmentReport spec must be a VehicleSpec, got {type(spec).__name__}")
        meta = dict(meta or {})
        try:
            json.dumps(meta, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"AlignmentReport meta must be JSON-serialisable (no NaN): {exc}") from None
        meta.setdefault("time", _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"))
        job = job if isinstance(job, Job) else Job.from_dict(job)
        if job.date is None and isinstance(meta["time"], str):
            try:
                job = Job(**{**job.to_dict(), "date": _dt.datetime.fromisoformat(meta["time"]).date().isoformat()})
            except ValueError:
                pass
        self.job = job
        self.after = after
        self.spec = spec
        self.before = before
        self.truth = truth
        self.meta = meta
        self.steering = steering
        self.steering_before = steering_before if before is not None else None
        self.steering_truth = steering_truth
        checker = spec if spec is not None else _NO_SPEC
        self.checks_after: list[SpecCheck] = checker.check(after)
        if steering is not None:
            self.checks_after += checker.check_steering(steering)
        self.checks_before: list[SpecCheck] | None = checker.check(before) if before is not None else None
        if self.checks_before is not None and self.steering_before is not None:
            self.checks_before += checker.check_steering(self.steering_before)

    # --- JSON ------------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """``measured`` (after) and ``truth`` as in the demo contract, plus before, spec, checks, meta."""

        def summary(checks: list[SpecCheck] | None) -> dict[str, int] | None:
            if checks is None:
                return None
            out: dict[str, int] = {}
            for c in checks:
                out[c.status] = out.get(c.status, 0) + 1
            return out

        out = {
            "format": REPORT_FORMAT,
            "verdict": {"after": self.verdict("after"),
                        "before": self.verdict("before") if self.checks_before is not None else None},
            "job": self.job.to_dict(),
            "meta": self.meta,
            "spec": self.spec.to_dict() if self.spec is not None else None,
            "measured": _rounded(_merged(self.after, self.steering)),
            "truth": _rounded(_merged(self.truth, self.steering_truth)) if self.truth is not None else None,
            "before": _rounded(_merged(self.before, self.steering_before)) if self.before is not None else None,
            "checks": {
                "after": [_rounded(c.to_dict()) for c in self.checks_after],
                "before": None if self.checks_before is None else [_rounded(c.to_dict()) for c in self.checks_before],
            },
            "summary": {"after": summary(self.checks_after), "before": summary(self.checks_before)},
        }
        if self.steering is not None:
            out["steering"] = _rounded(self.steering.meta())
        return out

    def verdict(self, which: str = "after") -> dict[str, Any]:
        """The overall verdict of one result: ``status`` (in, out, incomplete, not judged), ``text``, counts.

        Out when any value is out; incomplete when none is out but a specified
        value is invalid; in when at least one value is in; not judged otherwise.
        """
        checks = self.checks_after if which == "after" else self.checks_before
        if checks is None:
            raise ValueError("this report has no 'before' result")
        n_out = sum(c.status == "out" for c in checks)
        n_in = sum(c.status == "in" for c in checks)
        n_bad = sum(c.status == "invalid" for c in checks)
        if n_out:
            status, text = "out", "OUT OF TOLERANCE"
        elif any(c.status == "invalid" and _specified(c) for c in checks):
            status, text = "incomplete", "INCOMPLETE (specified values invalid)"
        elif n_in:
            status, text = "in", "within tolerance"
        else:
            status, text = "not judged", "nothing judged (no tolerance given)"
        return {"status": status, "text": text, "in": n_in, "out": n_out, "invalid": n_bad}

    def to_json(self, indent: int | None = 2) -> str:
        """Strict JSON (invalid values are null, never NaN)."""
        return json.dumps(self.to_dict(), indent=indent, ensure_ascii=False, allow_nan=False)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> AlignmentReport:
        """Inverse of :meth:`to_dict` (the checks are recomputed from the spec and results)."""
        if not isinstance(data, Mapping) or data.get("format") != REPORT_FORMAT:
            got = data.get("format") if isinstance(data, Mapping) else type(data).__name__
            raise ValueError(f"not a toecan report: format must be {REPORT_FORMAT!r}, got {got!r}")
        if "measured" not in data:
            raise ValueError("toecan report: missing 'measured'")

        def result(key: str) -> AlignmentResult | None:
            part = data.get(key)
            if part is None:
                return None
            try:
                return AlignmentResult.from_dict(part)
            except ValueError as exc:
                raise ValueError(f"toecan report {key!r}: {exc}") from None

        def steering(key: str) -> SteeringResult | None:
            part = data.get(key)
            if not isinstance(part, Mapping) or "caster_deg" not in part:
                return None
            try:
                return SteeringResult.from_dict(part, data.get("steering"))
            except ValueError as exc:
                raise ValueError(f"toecan report {key!r}: {exc}") from None

        spec = data.get("spec")
        after = result("measured")
        assert after is not None
        return cls(
            after,
            spec=None if spec is None else VehicleSpec.from_dict(spec, origin="report JSON 'spec'"),
            before=result("before"),
            truth=result("truth"),
            meta=data.get("meta") or {},
            job=data.get("job"),
            steering=steering("measured"),
            steering_before=steering("before"),
            steering_truth=steering("truth"),
        )

    @classmethod
    def from_json(cls, text: str) -> AlignmentReport:
        return cls.from_dict(json.loads(text))

    # --- value formatting ------------------------------------------------------------------------

    @staticmethod
    def _units(units: str, rim_diameter_mm: float | None) -> tuple[str, float | None]:
        if units not in UNITS:
            raise ValueError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
        if units == "mm":
            if rim_diameter_mm is None or not math.isfinite(rim_diameter_mm) or rim_diameter_mm <= 0:
                raise ValueError("units='mm' needs rim_diameter_mm, the reference diameter D in mm (D·tan τ)")
            return units, float(rim_diameter_mm)
        return units, None

    @staticmethod
    def _fmt(name: str, value: float | None, units: str, d_mm: float | None, sigma: bool = False,
             sigma_deg: float | None = None) -> str:
        """A value (or a 1σ when ``sigma``) in the display units; invalid values read 'invalid'.

        A 1σ gets two significant digits; a value the decimals its ``sigma_deg`` supports (at least 3).
        """
        if value is None:
            return ""
        if math.isnan(value):
            return "?" if sigma else "invalid"
        if units == "mm" and name in _TOE_LIKE:
            assert d_mm is not None
            mm = toe_mm(value, d_mm)
            if sigma:
                return f"{abs(mm):.{significant_decimals(mm, 2, 2, 6)}f} mm"
            s_mm = toe_mm(sigma_deg, d_mm) if sigma_deg is not None and math.isfinite(sigma_deg) else 0.0
            return f"{mm:+.{significant_decimals(s_mm, 1, 2, 5)}f} mm"
        if units == "dm":
            return format_dm(value) if sigma else format_dm(value, plus=True)
        if sigma:
            return f"{value:.{significant_decimals(value, 2, 3, 7)}f}°"
        dec = _value_decimals(sigma_deg) if sigma_deg is not None and math.isfinite(sigma_deg) else 3
        return f"{value:+.{dec}f}°"

    def _spec_text(self, c: SpecCheck, units: str, d_mm: float | None) -> str:
        def f(v: float) -> str:
            return self._fmt(c.name, v, units, d_mm)

        if c.nominal_deg is None and c.min_deg is None and c.max_deg is None:
            return ""
        if c.min_deg is not None and c.max_deg is not None:
            rng = f"{f(c.min_deg)} … {f(c.max_deg)}"
        elif c.min_deg is not None:
            rng = f"≥ {f(c.min_deg)}"
        elif c.max_deg is not None:
            rng = f"≤ {f(c.max_deg)}"
        else:
            rng = "no tolerance"
        return f"{f(c.nominal_deg)} ({rng})" if c.nominal_deg is not None else rng

    def _units_note(self, units: str, d_mm: float | None) -> str:
        if units == "mm":
            return (f"toe and total toe in mm at the reference diameter D = {d_mm:g} mm (D·tan τ), "
                    "other angles in decimal degrees")
        return "degrees-minutes-seconds" if units == "dm" else "decimal degrees"

    def _columns(self) -> list[str]:
        cols = ["quantity", "spec"]
        if self.checks_before is not None:
            cols += ["before", "before_status"]
        cols += ["after", "sigma", "after_status"]
        if self.truth is not None:
            cols.append("truth")
        return cols

    def _shown(self) -> list[int]:
        """Indices of the checks the tables show: a rear wheel's toe appears once.

        ``toe_deg.RL`` and ``toe_thrust_deg.RL`` are the same centreline value;
        the row kept is the one the specification judges (the thrust-line
        group's unless only the centreline one is specified).
        """
        paths = {c.path: i for i, c in enumerate(self.checks_after)}
        both = [self.checks_after] + ([self.checks_before] if self.checks_before is not None else [])
        skip = set()
        for w in AXLES["rear"]:
            i, j = paths.get(f"toe_deg.{w}"), paths.get(f"toe_thrust_deg.{w}")
            if i is None or j is None:
                continue
            centre_specified = any(_specified(cs[i]) for cs in both)
            thrust_specified = any(_specified(cs[j]) for cs in both)
            skip.add(j if centre_specified and not thrust_specified else i)
        return [i for i in range(len(self.checks_after)) if i not in skip]

    def _truth_value(self, c: SpecCheck) -> float:
        if c.name in STEERING_LABELS:
            return self.steering_truth.value(c.name, c.key) if self.steering_truth is not None else math.nan
        assert self.truth is not None
        return self.truth.quantity(c.name, c.key).value_deg

    def _rows(self, units: str, d_mm: float | None) -> list[dict[str, tuple[str, str | None]]]:
        """Table cells (text, status for colouring) per quantity shown."""
        rows = []
        before = {c.path: c for c in self.checks_before} if self.checks_before is not None else {}
        for i in self._shown():
            c = self.checks_after[i]
            row: dict[str, tuple[str, str | None]] = {
                "quantity": (c.label, None),
                "spec": (self._spec_text(c, units, d_mm), None),
                "after": (self._fmt(c.name, c.value_deg, units, d_mm, sigma_deg=c.sigma_deg), c.status),
                "sigma": ("" if c.status == "invalid" else "±" + self._fmt(c.name, c.sigma_deg, units, d_mm, True),
                          None),
                "after_status": (_STATUS_TEXT[c.status], c.status),
            }
            if self.checks_before is not None:
                b = before.get(c.path)
                if b is None:  # a steering value measured after but not before
                    row["before"], row["before_status"] = ("", None), ("", None)
                else:
                    row["before"] = (self._fmt(b.name, b.value_deg, units, d_mm, sigma_deg=b.sigma_deg), b.status)
                    row["before_status"] = (_STATUS_TEXT[b.status], b.status)
            if self.truth is not None:
                truth = self._truth_value(c)
                row["truth"] = ("" if math.isnan(truth) and c.name in STEERING_LABELS else
                                self._fmt(c.name, truth, units, d_mm, sigma_deg=c.sigma_deg), None)
            rows.append(row)
        return rows

    def _job_rows(self) -> list[tuple[str, str]]:
        """(label, text) of the vehicle and the job, the specification included."""
        j = self.job
        rows = []
        if j.vehicle:
            rows.append(("Vehicle", j.vehicle))
        rows.append(("Specification", self.spec.name if self.spec is not None else "none"))
        for name in ("vin", "plate", "technician", "shop", "date"):
            value = getattr(j, name)
            if value is not None:
                rows.append((Job.LABELS[name], value))
        return rows

    def _meta_text_lines(self) -> list[str]:
        """``meta`` as aligned text: scalars and flat mappings on one line, tables of mappings as grids."""
        out: list[str] = []
        for k, v in self.meta.items():
            cols = _grid(v)
            if cols is not None:
                out.append(f"{k}:")
                cells = [[""] + cols] + [[str(rk)] + [_cell_text(r.get(c)) for c in cols] for rk, r in v.items()]
                widths = [max(len(row[i]) for row in cells) for i in range(len(cells[0]))]
                for row in cells:
                    out.append("  " + "  ".join(x.ljust(widths[i]) if i == 0 else x.rjust(widths[i])
                                               for i, x in enumerate(row)).rstrip())
            elif isinstance(v, Mapping) and any(isinstance(x, Mapping) for x in v.values()):
                out.append(f"{k}:")
                out += [f"  {rk}: {_flat_text(x)}" for rk, x in v.items()]
            else:
                out.append(f"{k}: {_flat_text(v)}")
        return out

    # --- text ------------------------------------------------------------------------------------

    def to_text(self, units: str = "deg", rim_diameter_mm: float | None = None, colour: bool | None = None) -> str:
        """A terminal table. ``colour`` defaults to "stdout is a TTY"."""
        units, d_mm = self._units(units, rim_diameter_mm)
        if colour is None:
            colour = sys.stdout.isatty()
        headers = {"quantity": "Quantity", "spec": "Specification", "before": "Before", "before_status": "",
                   "after": "After", "sigma": "1σ", "after_status": "", "truth": "Truth"}
        cols = self._columns()
        rows = self._rows(units, d_mm)
        width = {c: max([len(headers[c])] + [len(r[c][0]) for r in rows]) for c in cols}

        def paint(text: str, status: str | None) -> str:
            if not colour or status is None:
                return text
            code = _ANSI["in"] if status == "in" else _ANSI["out"] if status == "out" else _ANSI["grey"]
            return f"{code}{text}{_ANSI['reset']}"

        def line(cells: Mapping[str, tuple[str, str | None]]) -> str:
            parts = []
            for c in cols:
                text, status = cells[c]
                pad = text.ljust(width[c]) if c in ("quantity", "spec") or c.endswith("status") else text.rjust(width[c])
                parts.append(paint(pad, status))
            return "  ".join(parts).rstrip()

        def verdict_lines() -> list[str]:
            lines = []
            for label, which in (("Before", "before"), ("After", "after")):
                if which == "before" and self.checks_before is None:
                    continue
                v = self.verdict(which)
                st = {"out": "out", "in": "in"}.get(v["status"], "invalid" if v["status"] == "incomplete" else None)
                lines.append(f"{label}: {paint(v['text'], st)} ({v['in']} in, {v['out']} out, "
                             f"{v['invalid']} invalid)")
            return lines

        out = ["toecan alignment report"]
        out += verdict_lines()
        label_w = max(len(k) for k, _ in self._job_rows())
        out += [f"{k + ':':<{label_w + 1}} {v}" for k, v in self._job_rows()]
        if self.spec is not None:
            out.append(f"  source: {self.spec.source}")
        else:
            out.append("  (no specification: every value 'not specified')")
        out.append(f"Units: {self._units_note(units, d_mm)}; toe-in +, camber top-out +, "
                   "thrust angle + = thrust line to the right; front toe against the thrust line, "
                   "rear toe against the geometric centreline")
        if self.steering is not None:
            out.append("Caster + = steering axis top rearward (against the thrust line), SAI + = top inboard, "
                       f"included angle = SAI + camber; caster sweep ±{self.steering.sweep_deg:g}°, "
                       f"method {self.steering.method}")
        out.append("")
        out.append(line({c: (headers[c], None) for c in cols}))
        out.append("  ".join("-" * width[c] for c in cols))
        previous = None
        for i, r in zip(self._shown(), rows):
            name = self.checks_after[i].name
            if previous is not None and name != previous:
                out.append("")
            previous = name
            out.append(line(r))
        out.append("")
        out += verdict_lines()
        meta = self._meta_text_lines()
        if meta:
            out += ["", "Details:"] + ["  " + m for m in meta]
        return "\n".join(out) + "\n"

    # --- SVG and HTML ----------------------------------------------------------------------------

    def _check_map(self, which: str) -> dict[str, SpecCheck]:
        checks = self.checks_after if which == "after" else self.checks_before
        if checks is None:
            raise ValueError("this report has no 'before' result")
        return {c.path: c for c in checks}

    def to_svg(self, which: str = "after", units: str = "deg", rim_diameter_mm: float | None = None,
               standalone: bool = True) -> str:
        """The top view of one result (``after`` or ``before``); ``standalone`` adds the SVG namespace."""
        if which not in ("after", "before"):
            raise ValueError(f"which must be 'after' or 'before', got {which!r}")
        units, d_mm = self._units(units, rim_diameter_mm)
        return _top_view(self._check_map(which), which, units, d_mm, self._fmt, standalone)

    def to_html(self, units: str = "deg", rim_diameter_mm: float | None = None) -> str:
        """A self-contained page: the verdict, the vehicle and job, the values per angle, the top views, details.

        It fits a phone (390 px) as well as a desktop: the drawings scale
        down, and below 720 px every table row becomes a stacked card.
        """
        units, d_mm = self._units(units, rim_diameter_mm)
        spec_name = self.spec.name if self.spec is not None else "no specification"
        title = self.job.vehicle or spec_name
        # The verdict first: after (and before) in words and counts.
        verdicts = []
        for which in (("before", "after") if self.checks_before is not None else ("after",)):
            v = self.verdict(which)
            cls = v["status"].replace(" ", "-")
            verdicts.append(
                f'<div class="verdict v-{cls}" id="verdict-{which}" data-status="{_esc(v["status"])}">'
                f'<span class="which">{which.capitalize()}</span> <strong>{_esc(v["text"])}</strong> '
                f'<span class="counts">{v["in"]} in, {v["out"]} out, {v["invalid"]} invalid</span></div>')
        job = "".join(f'<tr><th scope="row">{_esc(k)}</th><td>{_esc(v)}</td></tr>' for k, v in self._job_rows())
        views = []
        for which in (("before", "after") if self.before is not None else ("after",)):
            svg = _top_view(self._check_map(which), which, units, d_mm, self._fmt, standalone=False)
            views.append(f'<figure class="view"><figcaption>{which.capitalize()}</figcaption>{svg}</figure>')
        # One cell per value with its status word beside it ("+0.300° OUT"), so a stacked phone card reads too.
        cols = [c for c in self._columns() if not c.endswith("_status")]
        headers = {"quantity": "Quantity", "spec": "Specification (nominal, range)", "before": "Before",
                   "after": "After", "sigma": "1σ", "truth": "Truth"}
        head = "".join(f"<th>{_esc(headers[c])}</th>" for c in cols)
        body = []
        for r in self._rows(units, d_mm):
            cells = []
            for c in cols:
                text, status = r[c]
                cls = f' class="st-{status.replace(" ", "-")}"' if status else ""
                tag = "th" if c == "quantity" else "td"
                scope = ' scope="row"' if c == "quantity" else ""
                inner = _esc(text)
                word = r.get(f"{c}_status", ("", None))[0]
                if word and word != _STATUS_TEXT["not specified"]:
                    inner = f'<span>{inner} <span class="tag">{_esc(word)}</span></span>'
                label = "Specification" if c == "spec" else headers[c]
                cells.append(f'<{tag}{cls}{scope} data-label="{_esc(label)}">{inner}</{tag}>')
            body.append("<tr>" + "".join(cells) + "</tr>")
        source = f'<p class="source">Source: {_esc(self.spec.source)}</p>' if self.spec is not None else ""
        notes = f"<p>{_esc(self.spec.notes)}</p>" if self.spec is not None and self.spec.notes else ""
        colours = "".join(
            f".st-{s.replace(' ', '-')}{{color:{c};font-weight:{'bold' if s == 'out' else 'normal'}}}"
            for s, c in STATUS_COLOURS.items()
        )
        verdict_css = "".join(f".v-{s.replace(' ', '-')}{{border-color:{c};background:{c}14}}"
                              f".v-{s.replace(' ', '-')} strong{{color:{c}}}" for s, c in _VERDICT_COLOURS.items())
        return (
            "<!DOCTYPE html>\n"
            '<html lang="en"><head><meta charset="utf-8"/>'
            '<meta name="viewport" content="width=device-width, initial-scale=1"/>'
            f"<title>Alignment report: {_esc(title)}</title>"
            "<style>"
            "*{box-sizing:border-box}"
            "body{font-family:system-ui,sans-serif;margin:1.5em;color:#222;overflow-wrap:anywhere}"
            "h1{font-size:1.6em;margin:0 0 .4em}h2{font-size:1.2em;margin:1.4em 0 .4em}"
            ".verdict{border:3px solid;border-radius:8px;padding:.5em .8em;margin:.4em 0;font-size:1.3em}"
            ".verdict .which{font-size:.8em;color:#444}.verdict .counts{font-size:.75em;color:#444}"
            f"{verdict_css}"
            ".views{display:flex;flex-wrap:wrap;gap:2em}.view{margin:0;max-width:100%}"
            ".view svg{max-width:100%;height:auto;display:block}"
            "figcaption{font-weight:bold;font-size:1.2em;text-align:center}"
            "table{border-collapse:collapse;margin-top:.6em}td,th{padding:2px 10px;text-align:right}"
            "thead th{border-bottom:1px solid #999}"
            "td:first-child,th:first-child,td:nth-child(2){text-align:left}"
            "tbody tr:nth-child(even){background:#f4f4f4}.tag{display:inline-block;min-width:2.6em;text-align:left}"
            "table.kv th{text-align:left;padding-right:1.5em;white-space:nowrap}table.kv td{text-align:left}"
            "table.kv table{margin:0}"
            f"{colours}"
            "@media (max-width:720px){body{margin:.8em}"
            "table.values,table.values tbody,table.values tr,table.grid,table.grid tbody,table.grid tr{display:block}"
            "table.values thead,table.grid thead{display:none}"
            "table.values tr,table.grid tr{border:1px solid #ccc;border-radius:6px;margin:.4em 0;padding:.2em .4em}"
            "table.values td,table.values th,table.grid td,table.grid th{display:flex;justify-content:space-between;"
            "gap:1em;text-align:right;padding:1px 2px}"
            "table.values td::before,table.grid td::before{content:attr(data-label);color:#555;text-align:left;"
            "white-space:nowrap;flex-shrink:0}"
            "table.values td:empty,table.grid td:empty{display:none}"
            "table.kv,table.kv tbody,table.kv tr{display:block}table.kv th{display:block;padding:.3em 0 0;white-space:normal}"
            "table.kv td{display:block;padding:0 0 0 .8em}}"
            "</style></head><body>"
            f"<h1>Alignment report: {_esc(title)}</h1>"
            f'<section id="verdict">{"".join(verdicts)}</section>'
            f'<table class="kv" id="job"><tbody>{job}</tbody></table>{source}{notes}'
            "<h2>Values per angle</h2>"
            f'<table class="values" id="values"><thead><tr>{head}</tr></thead><tbody>{"".join(body)}</tbody></table>'
            f"<p>Units: {_esc(self._units_note(units, d_mm))}. Toe-in positive, camber positive when the wheel "
            "top leans outward, thrust angle positive when the thrust line points right (Ford sign). "
            "Front toe is drawn and written against the thrust line, rear toe against the geometric centreline "
            "(the runway). 1σ: one standard deviation."
            + (" Caster is positive when the steering axis top leans rearward (against the thrust line), SAI when "
               "it leans inboard; included angle = SAI + camber." if self.steering is not None else "")
            + "</p>"
            '<h2>Top view</h2>'
            f'<div class="views">{"".join(views)}</div>'
            f"<p>Toe, camber and thrust angle are drawn ×{DRAW_FACTOR:g} (clamped at "
            f"±{DRAW_CLAMP_DEG:g}°); the small wheels show camber seen from behind the vehicle. "
            "Green: in tolerance, red: out, grey: invalid or not specified.</p>"
            + (f'<h2>Details</h2><div id="meta">{_meta_html(self.meta)}</div>' if self.meta else "")
            + "</body></html>\n"
        )


def _merged(result: AlignmentResult | None, steering: SteeringResult | None) -> dict[str, Any]:
    """A result's JSON with the steering sweep's quantities beside its own (sigma and valid merged)."""
    assert result is not None
    out = result.to_dict()
    if steering is not None:
        extra = steering.to_dict()
        for part in ("sigma", "valid"):
            out[part] = {**out[part], **extra.pop(part)}
        sigma, valid = out.pop("sigma"), out.pop("valid")
        out.update(extra)
        out["sigma"], out["valid"] = sigma, valid
    return out


def _meta_html(value: Any) -> str:
    """``meta`` as HTML tables: a mapping of mappings as a grid, other mappings as key/value rows."""
    cols = _grid(value)
    if cols is not None:
        head = "<th></th>" + "".join(f"<th>{_esc(c)}</th>" for c in cols)
        rows = "".join(
            f'<tr><th scope="row">{_esc(rk)}</th>'
            + "".join(f'<td data-label="{_esc(c)}">{_esc(_cell_text(r.get(c)))}</td>' for c in cols) + "</tr>"
            for rk, r in value.items())
        return f'<table class="grid"><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>'
    if isinstance(value, Mapping):
        if not value:
            return "—"
        rows = "".join(f'<tr><th scope="row">{_esc(k)}</th><td>{_meta_html(v)}</td></tr>' for k, v in value.items())
        return f'<table class="kv"><tbody>{rows}</tbody></table>'
    if isinstance(value, (list, tuple)):
        if all(_is_scalar(x) for x in value):
            return _esc(_cell_text(value))
        return "".join(f"<div>{_meta_html(x)}</div>" for x in value)
    return _esc(_scalar_text(value))


def _clamp(angle_deg: float) -> float:
    return max(-DRAW_CLAMP_DEG, min(DRAW_CLAMP_DEG, angle_deg))


def _top_view(checks: Mapping[str, SpecCheck], which: str, units: str, d_mm: float | None,
              fmt: Any, standalone: bool) -> str:
    """The vehicle from above, front up: wheels at (exaggerated) toe, camber glyphs, thrust line."""
    W, H = 700, 560
    cx = W / 2
    y_axle = {"front": 150.0, "rear": 410.0}
    track = 112.0
    wheel_w, wheel_l = 26.0, 68.0
    pid = f"{which}-"
    parts: list[str] = []

    def colour(status: str) -> str:
        return STATUS_COLOURS[status]

    def text(x: float, y: float, s: str, status: str | None = None, anchor: str = "middle",
             size: int = 13, ident: str | None = None) -> str:
        fill = colour(status) if status in ("in", "out") else "#222" if status is None else "#777"
        weight = ' font-weight="bold"' if status == "out" else ""
        idattr = f' id="{pid}{ident}"' if ident else ""
        state = f' data-status="{status}"' if status else ""
        # A white halo keeps text readable where it crosses a line.
        return (f'<text{idattr} x="{x:.1f}" y="{y:.1f}" text-anchor="{anchor}" font-size="{size}" '
                f'fill="{fill}"{weight}{state} stroke="#fff" stroke-width="3" paint-order="stroke">'
                f'{_esc(s)}</text>')

    # Body, geometric centreline (the runway direction), axles.
    parts.append(f'<rect x="{cx - 80}" y="60" width="160" height="440" rx="40" fill="#eef1f5" stroke="#b8c0cc"/>')
    parts.append(f'<text x="{cx}" y="48" text-anchor="middle" font-size="12" fill="#555">▲ front</text>')
    parts.append(f'<line x1="{cx}" y1="40" x2="{cx}" y2="{H - 20}" stroke="#999" stroke-dasharray="6 4"/>')
    for y in y_axle.values():
        parts.append(f'<line x1="{cx - track}" y1="{y}" x2="{cx + track}" y2="{y}" stroke="#b8c0cc" '
                     'stroke-width="4"/>')

    for w in WHEELS:
        a = "front" if w in AXLES["front"] else "rear"
        left = is_left(w)
        x = cx - track if left else cx + track
        y = y_axle[a]
        toe_c = checks[f"toe_thrust_deg.{w}"]
        toe_status = _worst([checks[f"toe_thrust_deg.{w}"].status, checks[f"toe_deg.{w}"].status])
        cam = checks[f"camber_deg.{w}"]
        invalid = toe_c.status == "invalid" and checks[f"toe_deg.{w}"].status == "invalid"
        # A valid wheel turns by its toe (against the thrust line, as written beside it); SVG rotate() is
        # clockwise on screen, the heading is counter-clockwise from above, hence the minus sign.
        toe_value = toe_c.value_deg if not math.isnan(toe_c.value_deg) else checks[f"toe_deg.{w}"].value_deg
        angle = 0.0 if math.isnan(toe_value) else -_clamp(DRAW_FACTOR * heading_from_toe(w, toe_value))
        dash = ' stroke-dasharray="4 3"' if invalid else ""
        parts.append(
            f'<rect id="{pid}wheel-{w}" class="wheel st-{toe_status.replace(" ", "-")}" data-status="{toe_status}" '
            f'x="{x - wheel_w / 2:.1f}" y="{y - wheel_l / 2:.1f}" width="{wheel_w}" height="{wheel_l}" rx="5" '
            f'fill="{colour(toe_status)}" stroke="#333"{dash} transform="rotate({angle:.2f} {x:.1f} {y:.1f})"/>'
        )
        # Camber glyph: a small wheel seen from behind, outside the big one, leaning by its camber.
        gx = x + (-46 if left else 46)
        gy = y + 12
        lean = 0.0 if math.isnan(cam.value_deg) else _clamp(DRAW_FACTOR * cam.value_deg)
        lean = -lean if left else lean  # top outward: to the screen-left for a left wheel
        parts.append(f'<line x1="{gx - 14}" y1="{gy}" x2="{gx + 14}" y2="{gy}" stroke="#666"/>')
        parts.append(
            f'<rect id="{pid}camber-{w}" class="camber st-{cam.status.replace(" ", "-")}" '
            f'data-status="{cam.status}" x="{gx - 5}" y="{gy - 34}" width="10" height="34" rx="3" '
            f'fill="{colour(cam.status)}" stroke="#333"{dash} transform="rotate({lean:.2f} {gx} {gy})"/>'
        )
        # Values beside the wheel.
        tx = x + (-70 if left else 70)
        anchor = "end" if left else "start"
        parts.append(text(x, y - wheel_l / 2 - 8, w, None, size=14))
        if invalid:
            parts.append(text(tx, y - 22, "invalid", "invalid", anchor, ident=f"toe-{w}"))
            parts.append(text(tx, y - 6, "no reading", "invalid", anchor, size=11))
        else:
            if math.isnan(toe_c.value_deg):  # front toe with the rear invalid: only the centreline is known
                centre = checks[f"toe_deg.{w}"]
                toe_txt = f"toe {fmt('toe_deg', toe_value, units, d_mm, sigma_deg=centre.sigma_deg)}"
                parts.append(text(tx, y + 10, "vs centreline", "invalid", anchor, size=11))
            else:
                toe_txt = f"toe {fmt('toe_thrust_deg', toe_c.value_deg, units, d_mm, sigma_deg=toe_c.sigma_deg)}"
            parts.append(text(tx, y - 22, toe_txt, toe_status, anchor, ident=f"toe-{w}"))
            cam_txt = fmt('camber_deg', cam.value_deg, units, d_mm, sigma_deg=cam.sigma_deg)
            parts.append(text(tx, y - 6, f"camber {cam_txt}", cam.status, anchor, size=12, ident=f"camber-text-{w}"))
        caster = checks.get(f"caster_deg.{w}")
        if caster is not None:  # the steering sweep's caster and SAI below the front wheel's values
            sai = checks[f"sai_deg.{w}"]
            c_txt = fmt("caster_deg", caster.value_deg, units, d_mm, sigma_deg=caster.sigma_deg)
            s_txt = fmt("sai_deg", sai.value_deg, units, d_mm, sigma_deg=sai.sigma_deg)
            parts.append(text(tx, y + 26, f"caster {c_txt}", caster.status, anchor, size=12, ident=f"caster-{w}"))
            parts.append(text(tx, y + 42, f"SAI {s_txt}", sai.status, anchor, size=12, ident=f"sai-{w}"))

    # Per axle: total toe and cross camber in the middle.
    for a, y in y_axle.items():
        tt = checks[f"total_toe_deg.{a}"]
        cc = checks[f"cross_camber_deg.{a}"]
        dy = 28 if a == "front" else -44
        tt_txt = fmt("total_toe_deg", tt.value_deg, units, d_mm, sigma_deg=tt.sigma_deg)
        cc_txt = fmt("cross_camber_deg", cc.value_deg, units, d_mm, sigma_deg=cc.sigma_deg)
        parts.append(text(cx, y + dy, f"total toe {tt_txt}", tt.status, ident=f"total-toe-{a}"))
        parts.append(text(cx, y + dy + 16, f"cross camber {cc_txt}", cc.status, size=11, ident=f"cross-camber-{a}"))

    # Thrust line: from the rear axle forward, turned clockwise (to the right) by the thrust angle.
    th = checks["thrust_angle_deg"]
    x0, y0 = cx, y_axle["rear"]
    if not math.isnan(th.value_deg):
        ang = math.radians(_clamp(DRAW_FACTOR * th.value_deg))
        length = y_axle["rear"] - y_axle["front"] + 40
        x1, y1 = x0 + length * math.sin(ang), y0 - length * math.cos(ang)
        c = colour(th.status) if th.status in ("in", "out") else "#555"
        parts.append(f'<line id="{pid}thrust-line" x1="{x0:.1f}" y1="{y0:.1f}" x2="{x1:.1f}" y2="{y1:.1f}" '
                     f'stroke="{c}" stroke-width="2.5" data-status="{th.status}"/>')
        ux, uy = math.sin(ang), -math.cos(ang)
        px, py = -uy, ux
        tip = (x1 + 10 * ux, y1 + 10 * uy)
        base1 = (x1 + 6 * px, y1 + 6 * py)
        base2 = (x1 - 6 * px, y1 - 6 * py)
        parts.append(f'<polygon points="{tip[0]:.1f},{tip[1]:.1f} {base1[0]:.1f},{base1[1]:.1f} '
                     f'{base2[0]:.1f},{base2[1]:.1f}" fill="{c}"/>')
    swa = checks["steering_wheel_angle_deg"]
    th_txt = fmt("thrust_angle_deg", th.value_deg, units, d_mm, sigma_deg=th.sigma_deg)
    parts.append(text(cx, H - 40, f"thrust angle {th_txt}", th.status, ident="thrust-angle"))
    swa_txt = fmt('steering_wheel_angle_deg', swa.value_deg, units, d_mm, sigma_deg=swa.sigma_deg)
    parts.append(text(cx, H - 22, f"steering-wheel angle {swa_txt}",
                      swa.status, size=11, ident="steering-wheel-angle"))
    ns = ' xmlns="http://www.w3.org/2000/svg"' if standalone else ""
    return (f'<svg{ns} id="{pid}top-view" width="{W}" height="{H}" viewBox="0 0 {W} {H}" '
            f'font-family="sans-serif" role="img"><title>{_esc(which)}: top view, toe and camber ×{DRAW_FACTOR:g}'
            f"</title>{''.join(parts)}</svg>")
