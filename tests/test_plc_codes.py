"""Every code a PLC can see: in toecan.protocol, in the master EDS's descriptions, and in README's one table.

A PLC programmer reads numbers: each command, state, step, prompt, error and
service code is listed once in README "Every code the PLC sees" and named in
the description of its EDS object; no number means two things. The bus
budget table agrees with ``toecan.busload``, and ``toecan master --bitrate``
refuses a SYNC rate over the share with the rate that fits.
"""

from __future__ import annotations

import enum
import re
from pathlib import Path

import pytest

from toecan import protocol as p
from toecan.busload import BITRATES, bus_load, frame_bits, max_sync_hz
from toecan.cli import main

README = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")

#: (README object label, EDS index, sub, the enum)
CODED = [
    ("0x3000 sub1 command", 0x3000, 1, p.ProcedureCommand),
    ("0x3000 sub3 state", 0x3000, 3, p.ProcedureState),
    ("0x3000 sub4 step", 0x3000, 4, p.ProcedureStep),
    ("0x3000 sub6 error", 0x3000, 6, p.MasterErrorCode),
    ("0x3001 sub1 prompt", 0x3001, 1, p.PromptCode),
    ("0x3007 sub1 bus state", 0x3007, 1, p.BusState),
    ("0x3007 sub3 lift controller", 0x3007, 3, p.PlcState),
]


def _token(value: int, errors: bool) -> str:
    """How the EDS and README write a code: errors 0xNNNN; others decimal below 0x10, else 0xNN."""
    if errors:
        return f"0x{value:04X}"
    return str(value) if value < 0x10 else f"0x{value:02X}"


def _readme_codes() -> list[tuple[str, str, str]]:
    start = README.index("### Every code the PLC sees")
    end = README.index("\n### ", start + 10)
    rows = re.findall(r"^\| (0x[0-9A-F]{4} sub\d [^|]+?) \| (\S+) \| ([^|]+?) \|$", README[start:end], re.M)
    assert rows, "README's code table not found"
    return rows


@pytest.mark.parametrize("label,index,sub,codes", CODED, ids=[c[0] for c in CODED])
def test_every_code_is_in_the_eds_description_and_once_in_the_readme_table(
        label: str, index: int, sub: int, codes: type[enum.IntEnum]) -> None:
    description = p.master_od()[index][sub].description
    errors = codes is p.MasterErrorCode
    rows = [(code, meaning) for lbl, code, meaning in _readme_codes() if lbl == label]
    for member in codes:
        token = _token(int(member), errors)
        assert re.search(rf"(^|, |: ){re.escape(token)} ", description), \
            f"{label}: {member.name} ({token}) not in the EDS description: {description!r}"
        assert [c for c, _ in rows].count(token) == 1, f"{label}: {member.name} ({token}) not once in README"
    assert {c for c, _ in rows} == {_token(int(m), errors) for m in codes}, f"{label}: README lists other codes"


def test_no_code_means_two_things() -> None:
    rows = _readme_codes()
    pairs = [(label, code) for label, code, _ in rows]
    assert len(pairs) == len(set(pairs))
    for _, _, _, codes in CODED:
        assert len({int(m) for m in codes}) == len(codes), f"{codes.__name__} has aliases"


def test_every_master_error_class_has_its_own_code() -> None:
    from toecan.master.device import ERROR_CODES

    assert len(set(ERROR_CODES.values())) == len(ERROR_CODES)
    for name in ("bus-lost", "plc-lost", "nmt-not-granted"):
        assert name in ERROR_CODES


# ------------------------------------------------------------------ the bus budget
def test_worst_case_frame_bits_and_the_issues_figure() -> None:
    assert (frame_bits(0), frame_bits(1), frame_bits(8)) == (55, 65, 135)
    assert 8 * 100 * frame_bits(8) == 108_000  # four sensors' two TPDOs at 100 Hz: 86% of 125 kbit/s
    load = bus_load(100, 125_000)
    assert load.share > 0.86 and load.bits_per_s > 108_000


def test_the_readme_budget_table_is_what_busload_computes() -> None:
    start = README.index("### The bus budget")
    table = README[start:README.index("\n### ", start + 10)]
    for hz in (10, 25, 50, 100):
        row = re.search(rf"^\| {hz} Hz \| ([\d.]+) \| (.+) \|$", table, re.M)
        assert row, hz
        assert float(row[1]) == pytest.approx(bus_load(hz, 125_000).bits_per_s / 1000, abs=0.05)
        shares = [s.strip() for s in row[2].split("|")]
        assert shares == [f"{bus_load(hz, b).share * 100:.0f}%" for b in BITRATES]
    fits = re.search(r"^\| highest SYNC rate within 50% \| \| (.+) \|$", table, re.M)
    assert fits and [s.strip() for s in fits[1].split("|")] == [f"{max_sync_hz(b):.0f} Hz" for b in BITRATES]


def test_max_sync_hz_is_the_highest_rate_that_fits() -> None:
    for b in BITRATES:
        hz = max_sync_hz(b)
        assert bus_load(hz, b).share <= 0.5 < bus_load(hz + 1, b).share


def test_master_refuses_a_sync_rate_over_the_share_and_names_the_rate_that_fits(
        capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["master", "-i", "virtual", "-c", "budget", "--bitrate", "125000", "--sync-hz", "100",
               "--operator", "lift-controller"])
    err = capsys.readouterr().err
    assert rc == 2 and "98% of 125 kbit/s" in err and "--sync-hz 49 fits" in err, err
    rc = main(["master", "-i", "virtual", "-c", "budget", "--bitrate", "125000", "--sync-hz", "49",
               "--bus-share", "0.3", "--operator", "lift-controller"])
    err = capsys.readouterr().err
    assert rc == 2 and "--sync-hz 28 fits" in err, err


@pytest.mark.parametrize("argv,text", [
    (["--operator", "sim", "--nmt", "managed"], "apply to --operator lift-controller"),
    (["--operator", "lift-controller", "--json"], "--json does not apply"),
    (["--operator", "lift-controller", "--plc-heartbeat-ms", "500"], "needs --plc-node-id"),
    (["--operator", "lift-controller", "--bus-share", "0.3"], "only with --bitrate"),
    (["--operator", "lift-controller", "--caster"], "--caster does not apply"),  # the PLC's command 9, 0x3027 sub6
    (["--operator", "sim", "--caster", "30"], "--caster must be 5..25° each way, got 30"),
])
def test_service_options_are_checked_before_the_bus_is_opened(argv: list[str], text: str,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["master", "-i", "virtual", "-c", "opts", *argv])
    err = capsys.readouterr().err
    assert rc == 2 and text in err, err
