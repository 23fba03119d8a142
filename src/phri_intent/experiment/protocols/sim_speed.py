"""Simulator throughput: simulated seconds per wall-clock second (``bench/sim_speed.py``).

Runs a batch of episodes (no predictor, the ``base`` subject) a few times after one
untimed warm-up episode and reports the median. ``simulated_s`` is the total robot time
of the batch, the sum of the episodes' durations, i.e. the time a person would spend
recording them.
"""

from __future__ import annotations

import statistics
import sys
import time
from typing import Any

import numpy as np

from phri_intent.sim import SimConfig, simulate


def measure(
    episodes: int, repeats: int, trajectory: str, controller: str, seed: int
) -> dict[str, Any]:
    """Time ``repeats`` runs of one batch; return the JSON record.

    Args:
        episodes: Episodes in the batch.
        repeats: Timed runs of the batch (the median is reported).
        trajectory: Task name (``linear``, ...).
        controller: Controller name (``cgt``, ...).
        seed: Seed of the batch.

    Returns:
        The record: ``simulated_s``, ``batch_steps``, ``wall_s`` (each run),
        ``wall_s_median``, ``realtime_factor_median`` (simulated s per wall s),
        ``per_step_us_median`` (wall time per batch step, us) and the context.
    """
    cfg = SimConfig(
        trajectory=trajectory, subject="base", controller=controller, episodes=episodes, seed=seed
    )
    simulate(SimConfig(trajectory=trajectory, subject="base", controller=controller, episodes=1))
    walls: list[float] = []
    simulated = 0.0
    steps = 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        eps = simulate(cfg)
        walls.append(time.perf_counter() - t0)
        simulated = float(sum(ep.duration for ep in eps))
        steps = max(len(ep) for ep in eps)
    wall_med = statistics.median(walls)
    return {
        "episodes": episodes,
        "trajectory": trajectory,
        "controller": controller,
        "predictor": "none",
        "simulated_s": simulated,
        "batch_steps": steps,
        "wall_s": walls,
        "wall_s_median": wall_med,
        "realtime_factor_median": simulated / wall_med,
        "per_step_us_median": 1e6 * wall_med / steps,
        "repeats": repeats,
        "numpy": np.__version__,
        "python": sys.version.split()[0],
    }
