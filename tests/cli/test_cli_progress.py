"""The CLI's progress reporter in a log: timed lines with the time left, and heartbeats."""

from __future__ import annotations

import io
import time

from phri_intent.cli.progress import Reporter


def test_log_lines_carry_count_and_time_left() -> None:
    buf = io.StringIO()
    with Reporter(buf, tty=False, interval_s=60.0) as rep:
        hooks = rep.hooks()
        hooks.on_stage("iterate", "training M0")
        with hooks.part("train", "training M0", 4, "epoch") as tick:
            tick(1)  # the first update prints; the next ones wait for the interval
            tick(2)
    lines = buf.getvalue().splitlines()
    assert "iterate" in lines[0] and "training M0" in lines[0]
    assert "1/4 epoch(s)" in lines[1] and "left" in lines[1]
    assert not any("2/4" in line for line in lines)
    assert "done" in lines[-1]
    assert hooks.timer.to_dict()["train"]["wall_s"] >= 0


def test_heartbeat_prints_while_a_step_takes_long() -> None:
    buf = io.StringIO()
    with Reporter(buf, tty=False, interval_s=0.2) as rep:
        bar = rep.bar("simulating", 10, "step")
        bar.update(3)
        time.sleep(0.7)  # no update: the heartbeat must print the bar's state again
        bar.close()
        rep.on_stage("report", "writing")
        time.sleep(0.5)  # no bar at all: a "still working" line
    text = buf.getvalue()
    assert text.count("3/10 step(s)") >= 2
    assert "still working: report writing" in text
