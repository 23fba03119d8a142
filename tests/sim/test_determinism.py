"""Seeded simulations give the same arrays, to the bit, as before the sim/operator/tasks split.

The digests were recorded on the commit before the layout redesign (issue 17) with the same
configurations; any change to the numerics, the order of operations or the random-number
consumption of the simulator, the operator model or the task drawing changes them.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from phri_intent.data.episode import Episode
from phri_intent.predict.baselines import make_baseline
from phri_intent.sim import SimConfig, simulate, simulate_many
from phri_intent.tasks import make_task

#: sha256 of (t, x, xd, u_h, u_r, x_ref_r, x_ref_h, meta) of each episode, before the split.
BEFORE: dict[str, list[str]] = {
    "linear-cgt": [
        "82e292f1dabb224f9f2cb8aa40d43a82ed9582478b3637ecaff70c92ced47cef",
        "b22813a9650b97c2f3a7694dd99699d4f9ac257ea03317ef0ea1b8d6f36df2df",
    ],
    "linear-mg": [
        "964127b554c10aed70c305951cff78b7233e24ce0ef77917a10b3237abc88b76",
        "1b72d86e5ea7762dee0b20c3440517c839fdd8cb5b594e760393f8271befd0c3",
    ],
    "curved-cgt-panel-cv": [
        "16c8ce2f7e52c8ff316152314072ef6f093a682c1a4f3f782ff85d14ea90993c",
        "4025a876ea77be97fe2e59b8359289e0423efdd0226cc00df2e8d04ff4054ebd",
    ],
    "task-mg": [
        "c695f0488e8c44a4fae74c0d994ac03e52a29b474fb5203ead7dd147cfe9811f",
        "70ac8a9c2d917c94f94a6fb6b1de1c5d9de83c26f9d631fd8de737b445fb273e",
    ],
    "many": [
        "4b068b7d98111b0383f5f0ac4dffdfa436ccf93bc141737fdf2a330cc0db4e96",
        "ed9ed485516ff8975f7e00b91a016c73bb3e0ecbd2bce4497bb12477c86b234e",
    ],
}


def _digest(ep: Episode) -> str:
    m = hashlib.sha256()
    for name in ("t", "x", "xd", "u_h", "u_r", "x_ref_r", "x_ref_h"):
        a = np.ascontiguousarray(getattr(ep, name))
        m.update(name.encode())
        m.update(str(a.shape).encode())
        m.update(a.tobytes())
    m.update(repr(ep.meta).encode())
    return m.hexdigest()


def _run(case: str) -> list[Episode]:
    if case in ("linear-cgt", "linear-mg"):
        return simulate(SimConfig("linear", "base", case.split("-")[1], episodes=2, seed=3))
    if case == "curved-cgt-panel-cv":
        cfg = SimConfig("curved", "base", "cgt", episodes=2, seed=5, obj="panel")
        return simulate(cfg, make_baseline("constant-velocity", cfg.layout))
    if case == "task-mg":
        task = make_task("sine", np.random.default_rng(1))
        return simulate(SimConfig("sine", "base", "mg", episodes=2, seed=7, task=task))
    assert case == "many"
    return simulate_many(
        [
            SimConfig("linear", "base", "cgt", episodes=1, seed=1),
            SimConfig("sine", "base", "cgt", episodes=1, seed=2, round_trip=True),
        ]
    )


@pytest.mark.parametrize("case", sorted(BEFORE))
def test_seeded_simulation_is_bit_identical_to_before_the_split(case: str) -> None:
    assert [_digest(ep) for ep in _run(case)] == BEFORE[case]
