"""Progress on stderr: a bar on a terminal, a few plain lines anywhere else (a log file)."""

import os
import select

import pytest

from cervixmj.cli import main
from cervixmj.progress import Progress


def test_a_log_file_gets_a_line_at_the_start_each_quarter_and_the_end(tmp_path):
    log = tmp_path / "log.txt"
    with log.open("w") as stream, Progress("simulate", 7.0, "h simulated", decimals=2,
                                           stream=stream) as bar:
        for step in range(1, 2521):  # a quarter run's 10 s steps, reported every step
            bar.update_to(step * 10 / 3600)
    text = log.read_text()
    assert "\r" not in text
    lines = text.splitlines()
    assert lines[0] == "simulate: started, 7.00 h simulated to go"
    assert [line.split("(")[0] for line in lines[1:4]] == [
        "simulate:  25% ", "simulate:  50% ", "simulate:  75% "]
    assert lines[4].startswith("simulate: done, 7.00/7.00 h simulated in ")
    assert len(lines) == 5


def test_a_total_known_late_and_skipped_quarters_print_once(tmp_path):
    """Sweeps report (done, total) as chunks finish: a jump over two quarters is one line."""
    log = tmp_path / "log.txt"
    with log.open("w") as stream, Progress("sweep", None, "inductions", stream=stream) as bar:
        bar(0, 64)
        bar(40, 64)  # past 25 % and 50 % at once
        bar(64, 64)
    lines = log.read_text().splitlines()
    assert lines == ["sweep: started, 64 inductions to go", "sweep:  62% (40/64 inductions)",
                     "sweep: 100% (64/64 inductions)", lines[3]]
    assert lines[3].startswith("sweep: done, 64/64 inductions in ")


def test_a_failed_command_ends_on_its_error_not_on_done(tmp_path):
    log = tmp_path / "log.txt"
    with log.open("w") as stream, pytest.raises(RuntimeError):
        with Progress("render", 10, "frames", stream=stream) as bar:
            bar.advance(3)
            raise RuntimeError("boom")
    assert log.read_text().splitlines() == ["render: started, 10 frames to go",
                                            "render:  30% (3/10 frames)"]


def test_a_terminal_gets_tqdms_bar():
    master, slave = os.openpty()
    try:
        with os.fdopen(slave, "w", closefd=False) as tty, Progress("render", 50, "frames",
                                                                   stream=tty) as bar:
            assert tty.isatty()
            for _ in range(50):
                bar.advance()
        out = b""
        while select.select([master], [], [], 0.2)[0]:
            out += os.read(master, 65536)
    finally:
        os.close(master)
        os.close(slave)
    # the bar, redrawn in place and wiped at the end (tqdm throttles the redraws in between)
    assert out.startswith(b"\rrender:   0%|") and b"/50 frames" in out and out.endswith(b"\r")
    assert b"started" not in out and b"\n" not in out


def test_cli_progress_in_a_log_is_a_few_plain_lines(tmp_path, capsys):
    """`make demo > log 2>&1`: captured stderr is no terminal, as a log file is not."""
    assert main(["simulate", "--model", "quarter", "--out", str(tmp_path / "run")]) == 0
    err = capsys.readouterr().err
    assert "\r" not in err
    lines = err.splitlines()
    assert lines[0] == "quarter/pin: started, 7.00 h simulated to go"
    assert lines[-1].startswith("quarter/pin: done, 6.8") and len(lines) <= 5
