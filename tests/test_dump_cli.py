"""The ``toecan dump`` command line: options reach the tool, usage errors are clear."""

from __future__ import annotations

import subprocess
import uuid
import sys
from pathlib import Path

import pytest

from toecan.cli import main
from toecan.dump import buslog


@pytest.fixture(scope="module")
def small_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "bus.log"
    buslog.write_log(path, 3000, seed=2)
    return path


def test_help_describes_sources_filters_and_output(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["dump", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for needle in ("usage: toecan dump", "-F FILTERS", "-t {a,d,z,A}", "--no-decode", "--json", "--summary",
                   "--bitrate", "--interface", "~/.canrc", "exit status", "cantools decode still reads it"):
        assert needle in text, needle


def test_a_log_with_meaning_and_summary(small_log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["dump", str(small_log), "--color", "never"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("  vcan0  701   [1]  00  :: boot-up FL\n")
    assert "\n== summary: 3000 frames" in out


def test_options_reach_the_tool(small_log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["dump", str(small_log), "-F", "701:7FF", "-n", "2", "-t", "z", "--no-summary"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 and all(" 701   [1]  " in line for line in lines)
    assert lines[0].startswith(" (000.000000)  vcan0  701")
    assert main(["dump", str(small_log), "--summary", "--bitrate", "125000", "--node", "left-front=1"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("== summary: 3000 frames") and "bus load @ 125000 bit/s" in out
    assert "node 1 (left-front):" in out
    assert main(["dump", str(small_log), "-L", "--no-decode", "-n", "1"]) == 0
    assert capsys.readouterr().out == small_log.read_text().splitlines(keepends=True)[0]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["dump", "x.log", "-F", "12G:7FF"], "bad filter"),
        (["dump", "x.log", "-L", "--json"], "-L writes candump's log form"),
        (["dump", "x.log", "--summary", "--no-summary"], "exclude each other"),
        (["dump", "x.log", "--interface", "virtual"], "either a log file or a bus"),
    ],
)
def test_usage_errors_exit_2_with_a_message(argv: list[str], message: str,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["dump", "-n", "0"], ["dump", "-t", "q"], ["dump", "--node", "FL"],
                                  ["dump", "--eds", "200=x.eds"], ["dump", "--bitrate", "fast"]])
def test_bad_option_values_are_argparse_errors(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "error:" in capsys.readouterr().err


def test_a_closed_pipe_is_not_an_error(small_log: Path) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "toecan", "dump", str(small_log)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    first = proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read()
    assert proc.wait(timeout=60) == 0
    assert first.startswith(b"  vcan0  701")
    assert b"Traceback" not in err and b"Exception ignored" not in err


def test_candump_style_channel_with_filters(monkeypatch: pytest.MonkeyPatch) -> None:
    seen = {}

    def fake_run(self: object) -> int:
        seen["options"] = self.options  # type: ignore[attr-defined]
        return 0

    monkeypatch.setattr("toecan.dump.tool.Dump.run", fake_run)
    assert main(["dump", "--interface", "socketcan", "--channel", "vcan0,123:7FF,400:700", "-F", "j"]) == 0
    options = seen["options"]
    assert options.channel == "vcan0"  # type: ignore[attr-defined]
    assert options.filters == ["j", "123:7FF,400:700"]  # type: ignore[attr-defined]


def test_python_cans_bus_options_as_sim_and_master_spell_them(capsys: pytest.CaptureFixture[str]) -> None:
    channel = f"dump-cli-{uuid.uuid4().hex[:8]}"
    assert main(["dump", "-i", "virtual", "-c", channel, "--duration", "0.2", "--summary"]) == 0
    assert capsys.readouterr().out.startswith("== summary: 0 frames")
    assert main(["dump", "--interface", "virtual", "--channel", channel, "-b", "250000", "--duration", "0.2",
                 "--summary"]) == 0
    assert "bus load @ 250000 bit/s" in capsys.readouterr().out
    assert main(["dump", "-i", "no-such-interface"]) == 2
    assert "unknown interface 'no-such-interface'" in capsys.readouterr().err
    assert main(["dump", "-i", "virtual", "-c", channel, "--bus-kwargs", "receive_own_messages=True",
                 "--duration", "0.2", "--summary"]) == 0
    assert main(["dump", "-i", "virtual", "--bus-kwargs", "not a keyword"]) == 2


def test_help_states_the_exit_statuses_and_what_is_not_a_log(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["dump", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for needle in ("1 runtime failure", "2 usage", "130 interrupted", "not one CAN frame", "not a CAN log: exit status 1",
                   "-i INTERFACE", "-c CHANNEL"):
        assert needle in text, needle


def test_an_eds_that_cannot_be_read_is_a_usage_error(small_log: Path, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["dump", str(small_log), "--eds", f"1={tmp_path / 'nonexistent.eds'}"]) == 2
    err = capsys.readouterr().err
    assert "nonexistent.eds" in err and "Traceback" not in err


def test_runtime_failures_exit_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    letter = tmp_path / "letter.txt"
    letter.write_text("Dear customer,\nplease find the log attached.\n")
    assert main(["dump", str(letter)]) == 1
    assert "not a CAN log" in capsys.readouterr().err
    assert main(["dump", "-i", "socketcan", "-c", "no-such-can-interface-x", "--duration", "1"]) == 1
    assert "cannot open bus" in capsys.readouterr().err


def test_ctrl_c_ends_the_dump_with_130_after_the_summary(small_log: Path, monkeypatch: pytest.MonkeyPatch,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    data = small_log.read_bytes()

    class Interrupted:
        def __init__(self) -> None:
            self.reads = 0

        def read1(self, n: int = -1) -> bytes:
            self.reads += 1
            if self.reads > 1:
                raise KeyboardInterrupt
            return data[: len(data) // 2]

        read = read1

    class Stdin:
        buffer = Interrupted()
    monkeypatch.setattr(sys, "stdin", Stdin)
    assert main(["dump", "-", "--color", "never"]) == 130
    out = capsys.readouterr().out
    assert "\n== summary: " in out and out.startswith("  vcan0  701")
