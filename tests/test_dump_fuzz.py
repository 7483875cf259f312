"""Fuzz: thousands of random and mutated lines (seeded). No exception escapes, every
well-formed line is still output (in order, byte for byte), every other one is reported.

"Well-formed" is decided by an independent regular expression of candump's log
grammar (lib.c parse_canframe, as strict as canplayer, cantools and python-can
together), not by the parser under test.
"""

from __future__ import annotations

import io
import json
import random
import re
import string
import sys
from pathlib import Path

import pytest

from toecan.dump import buslog
from toecan.dump.candump import LineError, format_view, parse_log_line, parse_view_line
from toecan.dump.tool import DumpOptions, run_dump

SEED = 20240501
N_GOOD = 3000
N_BAD = 3000

_DATA = r"\.?(?:[0-9A-Fa-f]{2}\.?)*"
_LEN8 = r"_[9A-Fa-f]"  # can-utils' raw DLC 9..F after exactly 8 bytes
_LOG = re.compile(
    r"\s*\((?P<ts>[0-9]+\.[0-9]{6})\)\s+(?P<ch>\S+)\s+"  # six fraction digits, as candump writes
    r"(?P<id>[0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#"
    r"(?P<body>[Rr](?:[0-8]|8" + _LEN8 + ")?|#[0-9A-Fa-f]" + _DATA + "|" + _DATA + "(?:" + _LEN8 + r")?)"
    r"(?:\s+[RT])?\s*\n?"
)
MAX_LINE = 4096  # characters; a longer line is not candump text


def well_formed(line: str) -> bool:
    if not line.isascii() or len(line.rstrip("\n")) > MAX_LINE:
        return False
    m = _LOG.fullmatch(line)
    if not m:
        return False
    can_id = int(m["id"], 16)
    body = m["body"]
    if len(m["id"]) == 3 and can_id > 0x7FF:
        return False
    error = len(m["id"]) == 8 and bool(can_id & 0x20000000)
    if len(m["id"]) == 8 and not error and can_id > 0x1FFFFFFF:
        return False
    if body[:1] in "Rr":
        return not error
    fd = body.startswith("#")
    payload = body[2:] if fd else body
    if "_" in payload:
        payload = payload.partition("_")[0]
        return len(payload.replace(".", "")) // 2 == 8
    return len(payload.replace(".", "")) // 2 <= (64 if fd else 8)


def good_lines(rng: random.Random) -> list[str]:
    """Generated bus traffic plus random frames of every kind, some in odd but valid spellings."""
    lines = list(buslog.iter_lines(N_GOOD // 2, seed=rng.randrange(1000), drop_every=13))
    while len(lines) < N_GOOD:
        ts = f"({rng.randrange(10**10):010d}.{rng.randrange(10**6):06d})"
        kind = rng.random()
        n = rng.randrange(9)
        data = bytes(rng.randrange(256) for _ in range(n)).hex().upper()
        if kind < 0.55:  # CANopen ids: every service with random payloads
            base = rng.choice([0x000, 0x080, 0x100, 0x180, 0x200, 0x280, 0x380, 0x580, 0x600, 0x700, 0x7E4])
            node = 0 if base in (0x000, 0x100) else rng.randrange(2) if base == 0x7E4 else rng.randrange(128)
            field = f"{base + node:03X}#{data}"
        elif kind < 0.65:
            field = f"{rng.randrange(0x20000000):08X}#{data}"
        elif kind < 0.72:
            field = f"{rng.randrange(0x800):03X}#R{rng.choice(['', str(rng.randrange(9))])}"
        elif kind < 0.8:
            fd = bytes(rng.randrange(256) for _ in range(rng.choice([0, 1, 8, 12, 24, 64]))).hex().upper()
            field = f"{rng.randrange(0x800):03X}##{rng.randrange(16):X}{fd}"
        elif kind < 0.83:
            field = f"{0x20000000 | rng.randrange(0x200):08X}#{bytes(8).hex()}"
        elif kind < 0.85:  # candump's len8_dlc: a raw DLC of 9..F after 8 bytes
            field = f"{rng.randrange(0x800):03X}#{bytes(rng.randrange(256) for _ in range(8)).hex().upper()}" \
                    f"_{rng.choice('9ABCDEF')}"
        elif kind < 0.9:
            field = f"{rng.randrange(0x800):03X}#{'.'.join(data[i:i + 2] for i in range(0, len(data), 2))}"
        else:
            field = f"{rng.randrange(0x800):03x}#{data.lower()}"
        lines.append(f"{ts} {rng.choice(['vcan0', 'can1', 'any'])} {field}{rng.choice(['', '', ' R', ' T'])}\n")
    return lines


_ALPHABET = string.printable.replace("\n", "").replace("\r", "").replace("\x0b", "").replace("\x0c", "") + \
    "#().RT\x00\x01\x7f\u00e9\u20ac"


def mutate(line: str, rng: random.Random) -> str:
    body = line.rstrip("\n")
    for _ in range(rng.randrange(1, 4)):
        op = rng.randrange(7)
        i = rng.randrange(len(body) + 1)
        if op == 0 and body:  # replace a character
            body = body[:i] + rng.choice(_ALPHABET) + body[i + 1:]
        elif op == 1 and body:  # delete one
            body = body[:i] + body[i + 1:]
        elif op == 2:  # insert one
            body = body[:i] + rng.choice(_ALPHABET) + body[i:]
        elif op == 3:  # cut the line short
            body = body[:i]
        elif op == 4:  # duplicate a token
            parts = body.split(" ")
            k = rng.randrange(len(parts))
            parts.insert(k, parts[k])
            body = " ".join(parts)
        elif op == 5:  # swap two tokens
            parts = body.split(" ")
            if len(parts) > 1:
                a, b = rng.sample(range(len(parts)), 2)
                parts[a], parts[b] = parts[b], parts[a]
            body = " ".join(parts)
        else:  # hex digits out of range
            body = body.replace(rng.choice("0123456789ABCDEF"), rng.choice("GZgz#x "), 1)
    return body + "\n"


def random_line(rng: random.Random) -> str:
    return "".join(rng.choice(_ALPHABET) for _ in range(rng.randrange(0, 90))) + "\n"


@pytest.fixture(scope="module")
def corpus() -> list[str]:
    rng = random.Random(SEED)
    good = good_lines(rng)
    bad = [mutate(rng.choice(good), rng) if rng.random() < 0.75 else random_line(rng) for _ in range(N_BAD)]
    lines = good + bad
    rng.shuffle(lines)
    return lines


def test_the_oracle_accepts_the_good_lines(corpus: list[str]) -> None:
    rng = random.Random(SEED)
    assert all(well_formed(line) for line in good_lines(rng))
    assert sum(well_formed(line) for line in corpus) > N_GOOD  # some mutations stay well-formed


def test_well_formed_lines_all_come_out_and_the_rest_is_reported(corpus: list[str], tmp_path: Path) -> None:
    path = tmp_path / "fuzz.log"
    path.write_text("".join(corpus), encoding="utf-8")
    out, err = io.StringIO(), io.StringIO()
    status = run_dump(DumpOptions(source=str(path), log_format=True, decode=False, max_reports=10**6), out, err)
    assert status == 0
    expected = [line for line in corpus if well_formed(line)]
    assert out.getvalue() == "".join(expected)
    reported = [int(m.group(1)) for m in re.finditer(r"^toecan dump: line (\d+): .* \u2014 skipped$",
                                                     err.getvalue(), re.MULTILINE)]
    blank = {n for n, line in enumerate(corpus, 1) if not line.strip()}
    assert reported == [n for n, line in enumerate(corpus, 1) if not well_formed(line) and n not in blank]
    assert "Traceback" not in err.getvalue()


@pytest.mark.parametrize("mode", [{"summary": "none"}, {"json": True, "summary": "none"},
                                  {"timestamps": "d", "ascii": True, "summary": "none"}, {}, {"summary": "only"}])
def test_every_mode_survives_the_corpus(corpus: list[str], tmp_path: Path, mode: dict) -> None:
    path = tmp_path / "fuzz.log"
    path.write_text("".join(corpus), encoding="utf-8")
    out, err = io.StringIO(), io.StringIO()
    status = run_dump(DumpOptions(source=str(path), color="always", **mode), out, err)
    assert status == 0
    assert "Traceback" not in err.getvalue()
    frames = sum(well_formed(line) for line in corpus)
    if mode.get("summary") == "none":
        assert out.getvalue().count("\n") == frames
    elif mode.get("summary") == "only":
        assert out.getvalue().startswith(f"== summary: {frames} frames")
    else:
        assert f"\n\n== summary: {frames} frames" in out.getvalue()


def test_the_view_parser_only_raises_line_errors() -> None:
    rng = random.Random(SEED + 1)
    views = []
    for line in good_lines(rng)[:1500]:
        frame = parse_log_line(line)
        views.append(f"  {frame.channel}  {format_view(frame, ascii=rng.random() < 0.3)}\n")
    accepted = 0
    for k in range(4000):
        line = mutate(rng.choice(views), rng) if k % 4 else rng.choice(views)
        try:
            parse_view_line(line)
            accepted += 1
        except LineError:
            pass
    assert accepted > 1000  # the unmutated quarter at least


def test_random_bytes_never_escape_as_an_exception(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = random.Random(SEED + 2)
    for k in range(30):
        blob = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 3000)))
        if k % 3 == 0:  # text-like noise with newlines
            blob = bytes(rng.choice(b"0123456789ABCDEF#(). vcan\n\t") for _ in range(rng.randrange(1, 3000)))
        path = tmp_path / f"blob{k}.log"
        path.write_bytes(blob)
        out, err = io.StringIO(), io.StringIO()
        status = run_dump(DumpOptions(source=str(path)), out, err)
        assert status in (0, 1)
        assert "Traceback" not in err.getvalue()
        monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(blob)))
        status = run_dump(DumpOptions(source="-", log_format=True, decode=False), io.StringIO(), io.StringIO())
        assert status in (0, 1)


# -- mixtures of good lines, junk, blank and long lines, through files and pipes, in every view ---------

VIEWS = {
    "default": {"summary": "none"},
    "no-decode": {"decode": False},
    "-L": {"log_format": True, "summary": "none"},
    "json": {"json": True, "summary": "none"},
    "summary": {"summary": "only"},
}
_VIEW_ARGV = {"default": ["--no-summary"], "no-decode": ["--no-decode"], "-L": ["-L", "--no-summary"],
              "json": ["--json", "--no-summary"], "summary": ["--summary"]}


def mixture(seed: int) -> list[str]:
    """Good lines with junk, blank lines and long lines among them: one line of 5 MB
    (longer than a read), lines over 4096 characters, a long interface name."""
    rng = random.Random(seed)
    good = good_lines(rng)[:2000]
    junk = [mutate(rng.choice(good), rng) if rng.random() < 0.6 else random_line(rng) for _ in range(1200)]
    blank = [rng.choice(["\n", "   \n", "\t\n", "\r\n"]) for _ in range(300)]
    long = ["x" * rng.randrange(4097, 200_000) + "\n" for _ in range(3)]
    long += [f"(1700000000.000000) {'v' * 5000} 123#00\n",  # 5000-character interface: over 4096
             "0123456789ABCDEF" * 320_000 + "\n"]  # 5 MB, beyond the reader's longest line
    named = [f"(1700000000.{k:06d}) {'n' * 1000} 181#{k:02X}\n" for k in range(3)]  # long, but a frame
    lines = good + junk + blank + long + named
    rng.shuffle(lines)
    return lines


def expected_frames(lines: list[str]) -> list[tuple[str, int, bytes]]:
    frames = [parse_log_line(line) for line in lines if well_formed(line)]
    return [(f.channel, f.can_id, f.data) for f in frames]


def check_view(view: str, lines: list[str], status: int, out: str, err: str) -> None:
    assert "Traceback" not in err
    assert status == 0, err[-2000:]
    good = [line for line in lines if well_formed(line)]
    frames = expected_frames(lines)
    bad = sum(1 for line in lines if line.strip() and not well_formed(line))
    assert len(good) > 1500 and bad > 1000
    if view == "-L":
        assert out == "".join(good)  # every good line, in order, byte for byte
    elif view == "json":
        objects = [json.loads(line) for line in out.splitlines()]
        assert [(o["channel"], o["id"], bytes.fromhex(o["data"])) for o in objects] == frames
    elif view == "summary":
        assert out.startswith(f"== summary: {len(good)} frames, ")
        assert f", {bad} malformed lines skipped ==" in out.splitlines()[0]
    else:
        shown = [parse_view_line(line.split("  :: ")[0]) for line in out.splitlines()]
        assert [(f.channel, f.can_id, f.data) for f in shown] == frames
        # the interface column is padded to the longest name up to 16 characters, not to 1000
        assert max(len(line.split("  :: ")[0]) for line in out.splitlines() if "nnnn" not in line) < 250


@pytest.fixture(scope="module")
def mixed() -> list[str]:
    return mixture(SEED + 3)


@pytest.mark.parametrize("view", VIEWS)
def test_a_mixture_through_a_file_in_every_view(view: str, mixed: list[str], tmp_path: Path) -> None:
    path = tmp_path / "mixed.log"
    path.write_text("".join(mixed), encoding="utf-8")
    out, err = io.StringIO(), io.StringIO()
    status = run_dump(DumpOptions(source=str(path), color="never", max_reports=10**6, **VIEWS[view]), out, err)
    check_view(view, mixed, status, out.getvalue(), err.getvalue())
    lineno = mixed.index("0123456789ABCDEF" * 320_000 + "\n") + 1
    assert f"line {lineno}: line of 5120000 " in err.getvalue()  # bytes (too long to read) or characters


class _Pipe(io.RawIOBase):
    """stdin as a pipe delivers it: reads of random sizes, so lines and blocks are cut anywhere."""

    def __init__(self, data: bytes, rng: random.Random) -> None:
        self._data, self._rng, self._at = data, rng, 0

    def readable(self) -> bool:
        return True

    def read1(self, n: int = -1) -> bytes:
        size = self._rng.choice([1, 7, 64, 4095, 4096, 65536, 1 << 20])
        size = min(size, n) if n and n > 0 else size
        piece = self._data[self._at:self._at + size]
        self._at += len(piece)
        return piece

    read = read1


@pytest.mark.parametrize("view", VIEWS)
def test_a_mixture_through_a_pipe_with_random_read_boundaries(view: str, mixed: list[str],
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    pipe = _Pipe("".join(mixed).encode(), random.Random(SEED + 4))

    class Stdin:
        buffer = pipe
    monkeypatch.setattr(sys, "stdin", Stdin)
    out, err = io.StringIO(), io.StringIO()
    status = run_dump(DumpOptions(source="-", color="never", max_reports=10, **VIEWS[view]), out, err)
    check_view(view, mixed, status, out.getvalue(), err.getvalue())


@pytest.mark.parametrize("view", VIEWS)
def test_a_mixture_through_a_real_pipe(view: str, mixed: list[str], tmp_path: Path) -> None:
    import subprocess

    path = tmp_path / "mixed.log"
    path.write_text("".join(mixed), encoding="utf-8")
    with open(path, "rb") as stdin:  # the shell's `toecan dump - < file` is a file; `cat |` a pipe
        cat = subprocess.Popen(["cat"], stdin=stdin, stdout=subprocess.PIPE)
        proc = subprocess.run([sys.executable, "-m", "toecan", "dump", "-", "--color", "never", *_VIEW_ARGV[view]],
                              stdin=cat.stdout, capture_output=True, timeout=600)
        assert cat.stdout is not None
        cat.stdout.close()
        cat.wait(timeout=60)
    check_view(view, mixed, proc.returncode, proc.stdout.decode(), proc.stderr.decode())
