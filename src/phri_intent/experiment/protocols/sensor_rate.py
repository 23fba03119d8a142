"""Repeated wrench samples of the real logs against the simulator's sensor at its own rate.

The protocol of ``bench/sensor_rate.py`` (:func:`sensor_rate_comparison`): every shared
recording read with the log readers (:func:`phri_intent.data.csv_logs.read_trial`, as
training data is), and simulated episodes of the ``base`` subject with the F/T sensor
sampled at ``rate_hz`` and held into the 125 Hz loop (``SubjectProfile.sensor_rate_hz``)
and without (the default). For each: the fraction of samples that repeat the previous one
exactly, over all samples and while in contact (both samples non-zero: stretches of
exactly 0 N repeat at any rate), and the most common distance between repeats
(:func:`phri_intent.operator.sensor.repeat_stats`).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from phri_intent.data.csv_logs import read_trial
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


__all__ = ["sensor_rate_comparison"]
