"""The report's vehicle-and-job options, shared by ``toecan demo`` and ``toecan master``.

Thin over :class:`toecan.report.Job`: the options fill its fields and its
checks (VIN, date, one printable line) give the error messages.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from toecan.jsonfile import parse_json

__all__ = ["add_job_arguments", "job_from_args", "add_before_argument", "before_from_args"]


def add_job_arguments(parser: argparse.ArgumentParser) -> None:
    """--make, --model, --vin, --plate, --technician, --shop, --date (all optional)."""
    g = parser.add_argument_group("vehicle and job (shown at the top of the report and in its JSON 'job')")
    g.add_argument("--make", help="vehicle make, e.g. Volkswagen")
    g.add_argument("--model", help="vehicle model and variant, e.g. 'Golf VII 1.4 TSI'")
    g.add_argument("--vin", help="vehicle identification number (17 characters, ISO 3779)")
    g.add_argument("--plate", help="licence plate")
    g.add_argument("--technician", help="who did the job (the person; not --operator)")
    g.add_argument("--shop", help="the workshop")
    g.add_argument("--date", help="date of the job, YYYY-MM-DD (default: today, UTC)")


def job_from_args(args: argparse.Namespace) -> Any:
    """The :class:`toecan.report.Job` of the options; ValueError with a one-line message when one is bad."""
    from toecan.report import Job

    return Job(**{k: getattr(args, k, None) for k in Job.FIELDS})


def add_before_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--before", type=Path, metavar="REPORT_JSON",
                        help="a report from before the adjustment (--json output of toecan master or demo): "
                             "its measured values become the report's 'before' column")


def before_from_args(args: argparse.Namespace) -> Any:
    """The measured result of the --before report, or None; ValueError naming the file when unusable."""
    path = getattr(args, "before", None)
    if path is None:
        return None
    from toecan.report import AlignmentReport

    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"--before {path}: cannot read it ({exc})") from None
    try:
        data = parse_json(text)  # bounded nesting: a RecursionError is no "bad report" (issue 14)
        if isinstance(data, dict) and data.get("type") == "report":  # the last line of master --live --json
            data = {k: v for k, v in data.items() if k != "type"}
        return AlignmentReport.from_dict(data).after
    except (ValueError, TypeError, KeyError) as exc:
        raise ValueError(f"--before {path}: not a toecan report JSON ({exc})") from None
