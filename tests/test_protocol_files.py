"""The protocol files as third-party tools read them: EDS texts every common parser loads, ordered object
lists, identity that agrees, the DBC's heartbeat as CiA 301 defines it, and the README's dump example."""

from __future__ import annotations

import configparser
import re
from pathlib import Path

import cantools
import pytest

ROOT = Path(__file__).resolve().parent.parent
EDS_FILES = sorted((ROOT / "eds").glob("*.eds"))
DBC = ROOT / "dbc" / "toecan.dbc"


def _eds(path: Path) -> configparser.RawConfigParser:
    parser = configparser.RawConfigParser(delimiters=("=",))
    parser.optionxform = str  # type: ignore[assignment,method-assign]
    parser.read(path, encoding="ascii")
    return parser


@pytest.mark.parametrize("path", EDS_FILES, ids=lambda p: p.name)
def test_no_value_of_an_eds_holds_an_equals_sign(path: Path) -> None:
    """CiA 306 allows '=' in a text, but parsers that split a line on every '=' (canopen-monitor 4.1.0) fail."""
    bad = [f"{n}: {line}" for n, line in enumerate(path.read_text(encoding="ascii").splitlines(), 1)
           if not line.startswith(";") and line.count("=") > 1]
    assert not bad, "\n".join(bad[:10])


@pytest.mark.parametrize("path", EDS_FILES, ids=lambda p: p.name)
def test_the_object_lists_are_ascending_numbered_and_complete(path: Path) -> None:
    eds = _eds(path)
    listed: list[int] = []
    for section in ("MandatoryObjects", "OptionalObjects", "ManufacturerObjects"):
        sec = eds[section]
        count = int(sec["SupportedObjects"], 0)
        entries = [int(sec[str(i)], 0) for i in range(1, count + 1)]
        assert len(sec) == count + 1, f"[{section}] has entries beyond SupportedObjects={count}"
        assert entries == sorted(entries) and len(set(entries)) == len(entries), f"[{section}] not ascending: {entries}"
        listed += entries
    objects = sorted(int(s, 16) for s in eds.sections() if re.fullmatch(r"[0-9A-Fa-f]{4}", s))
    assert sorted(listed) == objects


@pytest.mark.parametrize("path", EDS_FILES, ids=lambda p: p.name)
def test_the_device_name_0x1008_is_the_product_name(path: Path) -> None:
    eds = _eds(path)
    assert eds["1008"]["DefaultValue"] == eds["DeviceInfo"]["ProductName"]


def test_the_readme_dump_example_shows_the_device_name_the_sensor_returns() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    shown = re.findall(r"1008:00 \"Manufacturer device name\".* last = '([^']*)'", readme)
    assert shown, "the README's dump example has no 0x1008 upload"
    name = _eds(ROOT / "eds" / "toe_sensor.eds")["1008"]["DefaultValue"]
    assert set(shown) == {name}
    # and the frame bytes in that line carry the end of that name
    line = next(ln for ln in readme.splitlines() if "1008:00" in ln and "last = " in ln)
    data = bytes.fromhex(line.split("]")[1].split("::")[0])
    unused = (data[0] >> 1) & 7
    assert name.encode("ascii").endswith(data[1:8 - unused])


def test_the_heartbeat_bit7_is_reserved_in_the_dbc() -> None:
    db = cantools.database.load_file(str(DBC))
    beats = [m for m in db.messages if m.name.endswith("_Heartbeat")]
    assert beats
    for m in beats:
        names = {s.start: s.name for s in m.signals}
        assert names == {0: "State", 7: "Reserved"}, (m.name, names)
        assert "reserved" in (m.get_signal_by_name("Reserved").comment or "").lower()
