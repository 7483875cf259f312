"""Every document the repository cites is in the repository (sources once cited notes that were not)."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CITED = re.compile(r"\b[A-Za-z0-9_.-]+\.md\b")


def _tracked_text_files() -> list[Path]:
    out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=REPO, capture_output=True, text=True,
                         check=True).stdout.split()
    keep = (".py", ".toml", ".json", ".eds", ".dbc", ".md", ".txt", ".cfg", ".ini", "")
    return [REPO / p for p in out if Path(p).suffix in keep and (REPO / p).is_file()]


def test_no_source_cites_a_markdown_file_that_is_not_in_the_repository() -> None:
    names = {p.name for p in REPO.rglob("*.md") if ".venv" not in p.parts}
    missing = []
    for path in _tracked_text_files():
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for n, line in enumerate(text.splitlines(), 1):
            for m in CITED.finditer(line):
                if m.group(0) not in names:
                    missing.append(f"{path.relative_to(REPO)}:{n}: {m.group(0)}")
    assert not missing, "cited but not in the repository (say what it means instead):\n" + "\n".join(missing)


def test_the_readme_sim_master_and_demo_commands_parse_and_their_files_exist() -> None:
    """Each indented `toecan sim|master|demo …` line of the README is a valid command line; files it names exist."""
    import shlex

    from toecan.cli import build_parser

    parser = build_parser()
    seen = []
    for line in (REPO / "README.md").read_text(encoding="utf-8").splitlines():
        m = re.match(r"^ {4}(?:\S*=\S* )*(?:\.venv/bin/)?toecan ((?:sim|master|demo)\b.*?)(?:\s+&)?\s*(?:#.*)?$", line)
        if not m:
            continue
        argv = shlex.split(m.group(1))
        parser.parse_args(argv)  # SystemExit (a failure) on an unknown option or a bad value
        for opt in ("--vehicle", "--spec", "--before"):
            if opt in argv:
                value = argv[argv.index(opt) + 1]
                if opt == "--spec" and "/" not in value and not value.endswith(".json"):
                    continue  # a shipped specification name
                if opt == "--before":
                    continue  # an output of an earlier run
                assert (REPO / value).is_file(), f"README: {line.strip()!r} names {value}, which is not in the repository"
        seen.append(argv[0])
    assert {"sim", "master", "demo"} <= set(seen), seen
