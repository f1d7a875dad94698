"""The tools' progress (hfv_control.progress): a bar on a terminal, plain lines in a log."""
from __future__ import annotations

import io
import re
import subprocess
import sys
from pathlib import Path

import pytest
import tqdm.std

from hfv_control.progress import progress_meter


class FakeTTY(io.StringIO):
    def isatty(self):
        return True


@pytest.fixture
def clock(monkeypatch):
    """tqdm's clock, advanced by hand: ``clock[0] = seconds``."""
    now = [1000.0]
    monkeypatch.setattr(tqdm.std, "time", lambda: now[0])
    return now


def fly(stream, clock, seconds: int, **kw) -> str:
    """A task of ``seconds`` seconds advanced once a second (as a ROS run's t)."""
    start = clock[0]
    bar = progress_meter(float(seconds), label="ros run", counter="t = {n:.2f} / {total:.2f} s", stream=stream, **kw)
    for t in range(1, seconds + 1):
        clock[0] = start + t
        bar.update(1.0)
    bar.close()
    return stream.getvalue()


def test_a_log_gets_a_line_every_10_s_and_the_last(clock):
    text = fly(io.StringIO(), clock, 35)
    assert text.splitlines() == [
        "ros run: t = 0.00 / 35.00 s (0 %), 00:00 elapsed, ? left",
        "ros run: t = 10.00 / 35.00 s (29 %), 00:10 elapsed, 00:25 left",
        "ros run: t = 20.00 / 35.00 s (57 %), 00:20 elapsed, 00:15 left",
        "ros run: t = 30.00 / 35.00 s (86 %), 00:30 elapsed, 00:05 left",
        "ros run: t = 35.00 / 35.00 s (100 %), 00:35 elapsed, 00:00 left"]
    assert "\r" not in text and text.endswith(" left\n")


def test_a_log_stays_quiet_for_a_short_task_that_waits(clock):
    """after_s > 0: no line at the start, the first once 10 s have passed; a shorter task leaves nothing."""
    assert fly(io.StringIO(), clock, 5, after_s=1.0) == ""
    assert fly(io.StringIO(), clock, 12, after_s=1.0).splitlines() == [
        "ros run: t = 10.00 / 12.00 s (83 %), 00:10 elapsed, 00:02 left",
        "ros run: t = 12.00 / 12.00 s (100 %), 00:12 elapsed, 00:00 left"]


def test_a_terminal_gets_the_bar_redrawn_in_place(clock):
    text = fly(FakeTTY(), clock, 3)
    redraws = text.split("\r")[1:]
    assert len(redraws) == 5  # the start, each second, the last at close
    assert redraws[-1].startswith("ros run: 100%|") and redraws[-1].endswith("| t = 3.00 / 3.00 s [00:03<00:00]\n")


def test_show_false_prints_nothing_anywhere(clock):
    assert fly(io.StringIO(), clock, 20, show=False) == ""
    assert fly(FakeTTY(), clock, 20, show=False) == ""


def test_a_campaign_into_a_pipe_prints_plain_lines():
    """``hfv-montecarlo --progress on`` with stderr a pipe (a log): lines, no carriage return;
    ``--progress auto`` leaves the log alone."""
    argv = [str(Path(sys.executable).parent / "hfv-montecarlo"), "--runs", "4", "--duration", "0.5",
            "--laws", "nominal", "--chunk-size", "2"]  # a law with no projection box to warn of
    r = subprocess.run(argv + ["--progress", "on"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "\r" not in r.stderr
    lines = r.stderr.splitlines()
    assert [line.split(",")[0] for line in lines] == ["hfv-montecarlo: 0/4 runs (0 %)",
                                                      "hfv-montecarlo: 4/4 runs (100 %)"], r.stderr
    assert re.fullmatch(r"hfv-montecarlo: 4/4 runs \(100 %\), 00:0\d elapsed, 00:00 left", lines[-1]), lines[-1]
    assert "worst run of each law" in r.stdout
    r = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stderr == ""
