"""The progress hooks and the time profile: parts add up, bars close, spans count once."""

from __future__ import annotations

import time

import pytest

from phri_intent.experiment.paper.progress import Hooks, PartTimer
from phri_intent.experiment.paper.results import profile_summary
from phri_intent.experiment.paper.stages import union_wall_s


class _Bar:
    def __init__(self, log: list[tuple[str, object]], desc: str, total: int) -> None:
        self.log = log
        log.append(("open", (desc, total)))

    def update(self, done: int, total: int | None = None) -> None:
        self.log.append(("update", (done, total)))

    def close(self) -> None:
        self.log.append(("close", None))


def test_part_times_the_block_and_closes_its_bar_also_on_error() -> None:
    log: list[tuple[str, object]] = []
    hooks = Hooks(bar=lambda desc, total, unit: _Bar(log, desc, total))
    with hooks.part("train", "training M0", 3, "epoch") as tick:
        tick(1)
        tick(2, 5)
        time.sleep(0.01)
    with pytest.raises(RuntimeError), hooks.part("train", "again", 0, "epoch"):
        raise RuntimeError("stop")
    assert log[0] == ("open", ("training M0", 3))
    assert ("update", (2, 5)) in log
    assert [e for e, _ in log].count("close") == 2
    assert log[-2] == ("open", ("again", 1))  # a total of 0 is shown as 1
    prof = hooks.timer.to_dict()
    assert set(prof) == {"train"}
    assert prof["train"]["wall_s"] >= 0.01
    assert prof["train"]["cores"] == prof["train"]["cpu_s"] / prof["train"]["wall_s"]


def test_timer_merge_adds_parts() -> None:
    a, b = PartTimer(), PartTimer()
    a.add("simulate", 2.0, 1.0)
    b.add("simulate", 1.0, 1.0)
    b.add("train", 4.0, 8.0)
    a.merge(b.to_dict())
    d = a.to_dict()
    assert d["simulate"]["wall_s"] == 3.0 and d["simulate"]["cores"] == pytest.approx(2 / 3)
    assert d["train"]["cores"] == 2.0


def test_union_of_spans_counts_parallel_stages_once() -> None:
    assert union_wall_s([[0, 10], [10, 15]]) == 15
    assert union_wall_s([[0, 10], [2, 5], [8, 12]]) == 12
    assert union_wall_s([[20, 21], [0, 1]]) == 2
    assert union_wall_s([]) == 0


def _stage(span: list[float], cpu: float, parts: dict) -> dict:
    return {
        "stage_wall_s": span[1] - span[0],
        "stage_cpu_s": cpu,
        "stage_span": span,
        "parts": parts,
    }


def test_profile_summary_parts_other_and_wall() -> None:
    part = {"wall_s": 6.0, "cpu_s": 6.0, "cores": 1.0}
    stages = {
        "iterations": _stage([0.0, 10.0], 12.0, {"train": part}),
        "case_I": _stage([10.0, 30.0], 20.0, {"train": part}),
        "case_II": _stage([10.0, 20.0], 10.0, {}),
    }
    prof = profile_summary(stages)
    assert prof["wall_s"] == 30.0  # case_II ran beside case_I
    assert prof["cpu_s"] == 42.0
    it = prof["stages"]["iterations"]
    assert it["cores"] == 1.2
    assert it["parts"]["other"]["wall_s"] == 4.0 and it["parts"]["other"]["cpu_s"] == 6.0
    assert prof["parts"]["train"]["wall_s"] == 12.0
    # A stage cached by a run from before the profile: wall times are summed.
    legacy = profile_summary({"iterations": {"stage_wall_s": 5.0}, "case_I": {"stage_wall_s": 2.0}})
    assert legacy["wall_s"] == 7.0 and legacy["stages"]["iterations"]["parts"] == {}
