"""Repeated wrench samples of the real logs against the simulator's sensor at its own rate.

The protocol of ``bench/sensor_rate.py`` (:func:`sensor_rate_comparison`): every shared
recording read with the log readers (:func:`phri_intent.data.csv_logs.read_trial`, as
training data is), and simulated episodes of the ``base`` subject with the F/T sensor
sampled at ``rate_hz`` and held into the 125 Hz loop (``SubjectProfile.sensor_rate_hz``)
and without (the default). For each: the fraction of samples that repeat the previous one
exactly, over all samples and while in contact (both samples non-zero: stretches of
exactly 0 N repeat at any rate), and the most common distance between repeats
(:func:`phri_intent.operator.sensor.repeat_stats`).

:func:`sensor_hold_calibration` asks whether the held sensor brings ``sim-base``'s
pre-training data closer to the real logs: the base dataset simulated with and without
``SimDataConfig.sensor_rate_hz``, scored by the rollout comparison of
``bench/calibration.py`` (:func:`~phri_intent.experiment.protocols.calibration.rollout_errors`: the
physical baselines' e_RMS relative to constant velocity, at every horizon, against each
person's), and by the repeated-sample fraction in contact.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from phri_intent.data.csv_logs import read_trial
from phri_intent.data.io import load_episodes
from phri_intent.operator.sensor import RepeatStats, repeat_stats
from phri_intent.operator.subjects import get_subject
from phri_intent.sim.batch import simulate
from phri_intent.sim.config import SimConfig


def _row(stats_all: list[RepeatStats], stats_contact: list[RepeatStats]) -> dict[str, Any]:
    def pooled(st: list[RepeatStats]) -> float:
        n = sum(s.n_samples for s in st)
        return sum(s.fraction * s.n_samples for s in st) / n if n else 0.0

    return {
        "fraction": pooled(stats_all),
        "fraction_in_contact": pooled(stats_contact),
        "period_samples": sorted({s.period_samples for s in stats_contact}),
        "per_episode": [round(s.fraction, 4) for s in stats_all],
        "per_episode_in_contact": [round(s.fraction, 4) for s in stats_contact],
        "episodes": len(stats_all),
    }


def sensor_rate_comparison(
    real_dir: Path, *, rate_hz: float = 100.0, episodes: int = 3, seed: int = 0
) -> dict[str, Any]:
    """Logs vs simulated repeats (see the module docstring).

    Args:
        real_dir: Folder of ``<subject>/trial_*`` CSV trials.
        rate_hz: The simulated sensor's rate (Hz).
        episodes: Simulated episodes per trajectory (``linear``, ``curved``, ``sine``).
        seed: Seed of the simulations.

    Raises:
        FileNotFoundError: No trial under ``real_dir``.
    """
    trials = sorted(Path(real_dir).glob("*/trial_*"))
    if not trials:
        raise FileNotFoundError(f"{real_dir}: no <subject>/trial_* folders")
    real = [read_trial(t)[0].u_h for t in trials]
    rows = {
        "real": _row(
            [repeat_stats(u) for u in real], [repeat_stats(u, in_contact=True) for u in real]
        )
    }
    rows["real"]["trials"] = [f"{t.parent.name}/{t.name}" for t in trials]
    held = replace(get_subject("base"), sensor_rate_hz=float(rate_hz))
    for name, subject in ((f"sim base, sensor {rate_hz:g} Hz held", held), ("sim base", "base")):
        eps = [
            e
            for n, traj in enumerate(("linear", "curved", "sine"))
            for e in simulate(
                SimConfig(
                    trajectory=traj,
                    controller="cgt",
                    subject=subject,
                    seed=seed + n,
                    episodes=episodes,
                )
            )
        ]
        rows[name] = _row(
            [repeat_stats(e.u_h) for e in eps], [repeat_stats(e.u_h, in_contact=True) for e in eps]
        )
    sim = rows[f"sim base, sensor {rate_hz:g} Hz held"]
    return {
        "rate_hz": rate_hz,
        "rows": rows,
        "gap_points_in_contact": 100
        * (sim["fraction_in_contact"] - rows["real"]["fraction_in_contact"]),
        "gap_points_all": 100 * (sim["fraction"] - rows["real"]["fraction"]),
    }


def sensor_hold_calibration(
    data_dir: Path, *, rate_hz: float = 100.0, base_every: int = 1, stride: int = 4
) -> dict[str, Any]:
    """sim-base with and without the held sensor, against the real logs (see the module).

    Args:
        data_dir: Folder holding ``real/<subject>/trial_*``.
        rate_hz: The held sensor's rate (Hz).
        base_every: Simulate every ``base_every``-th of the base dataset's robots (1: all).
        stride: Step between scored windows (samples).

    Returns:
        ``{"rows": {name: rollout errors + repeats}, "gap": {sim row: {person: {baseline:
        {H: sim ratio / real ratio}}}}, "distance": {sim row: mean |gap - 1|},
        "distance_impedance": {sim row: the same, impedance only}, "settings"}``.

    Raises:
        FileNotFoundError: No recordings under ``data_dir / "real"``.
    """
    from phri_intent.experiment.protocols.calibration import ratio_gap, rollout_errors
    from phri_intent.experiment.protocols.sim_to_real.base import simulate_base
    from phri_intent.experiment.protocols.sim_to_real.config import SimDataConfig, SimToRealConfig
    from phri_intent.experiment.protocols.sim_to_real.robot_sets import RANDOM_ROBOTS

    real_dir = Path(data_dir) / "real"
    people = ("davide", "adriano")
    rows: dict[str, dict[str, Any]] = {}
    for person in people:
        eps = load_episodes(real_dir / person) if (real_dir / person).is_dir() else []
        if not eps:
            raise FileNotFoundError(f"{real_dir / person}: no trials of subject {person!r}")
        rows[f"real {person}"] = rollout_errors(eps, stride) | _contact(eps)
    robots = RANDOM_ROBOTS[::base_every]
    for name, hz in (("sim-base", 0.0), (f"sim-base, sensor {rate_hz:g} Hz held", rate_hz)):
        cfg = SimToRealConfig(sim=SimDataConfig(robots=robots, sensor_rate_hz=hz))
        t0 = time.perf_counter()
        eps = simulate_base(cfg)
        rows[name] = rollout_errors(eps, stride) | _contact(eps)
        rows[name]["sim_s"] = time.perf_counter() - t0
    gap = ratio_gap(rows, people)

    def dist(g: dict[str, Any], only: str | None = None) -> float:
        return float(
            np.mean(
                [abs(v - 1.0) for p in g.values() for b, hs in p.items() if only in (None, b)
                 for v in hs.values()]
            )
        )  # fmt: skip

    return {
        "settings": {
            "rate_hz": rate_hz,
            "base_every": base_every,
            "robots": len(robots),
            "stride": stride,
            "data": str(real_dir),
        },
        "rows": rows,
        "gap": gap,
        "distance": {n: dist(g) for n, g in gap.items()},
        "distance_impedance": {n: dist(g, "impedance") for n, g in gap.items()},
    }


def _contact(eps: list[Any]) -> dict[str, Any]:
    stats = [repeat_stats(e.u_h, in_contact=True) for e in eps]
    n = sum(s.n_samples for s in stats)
    return {"repeated_in_contact": sum(s.fraction * s.n_samples for s in stats) / n if n else 0.0}


__all__ = ["sensor_hold_calibration", "sensor_rate_comparison"]
