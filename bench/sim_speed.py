"""Simulator throughput: simulated seconds per wall-clock second.

Runs a batch of episodes (CGT on the linear trajectory, no predictor, the ``base`` subject)
a few times and reports the median. ``simulated_s`` is the total robot time of the batch, the
sum of the episodes' durations, i.e. the time a person would spend recording them.

    python bench/sim_speed.py --json bench_sim.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from phri_intent.sim import SimConfig, simulate


def measure(episodes: int, repeats: int, trajectory: str, controller: str, seed: int) -> dict:
    """Time ``repeats`` runs of one batch; return the JSON record."""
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


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", type=Path, default=None, help="write the record here")
    p.add_argument("--episodes", type=int, default=60)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--trajectory", default="linear")
    p.add_argument("--controller", default="cgt")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    rec = measure(a.episodes, a.repeats, a.trajectory, a.controller, a.seed)
    text = json.dumps(rec, indent=2)
    if a.json is not None:
        a.json.write_text(text + "\n", encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
