"""Calibration of the simulated operator against the real UR5 recordings.

Compares the distributions (p5 / p50 / p95 / max) of the measured human force magnitude
``|u_h|`` (N), the tip speed ``|xd|`` (m/s) and the deviation from the nominal path
``|x - x_ref_r|`` (m) of the real trials in ``shared/data/real`` with simulated ones, and the
largest deviation of each trial (the detour) (:func:`calibrate`). It also fits the real logs
with the admittance law ``u_h = M xdd + C xd - k_p (x_ref_r - x) - k_v (xd_ref_r - xd)`` to
see which robot produced them (:func:`phri_intent.control.fitted.admittance_fit`), and
replays simulated people on that robot (:func:`replay_fitted_robot`:
:class:`phri_intent.control.fitted.FittedAdmittance` in :func:`phri_intent.sim.loop.closed_loop`).

Rows compared:

* ``davide`` (real; 2 linear + 3 S-shaped trials) against the ``base`` subject on ``linear``
  and ``sine`` in the same 2 : 3 proportion, under the paper's CGT (what the project's
  datasets use; its pull to the nominal reference is 89 N/m) and on the robot fitted to
  davide's logs (pull ~ 309 N/m, no velocity gain).
* ``adriano`` (real; curved there-and-back) against ``laggard`` (his stand-in) on ``curved``.
* the whole simulated population (every subject, the three training trajectories).

It also puts the physical baselines' errors side by side (:func:`rollout_comparison`):
constant velocity, constant acceleration and the impedance rollout (each episode rolled out
with its own robot's M and C), and the two rollouts' e_RMS relative to constant velocity at
H5 / H10 / H20 / H50, on each real person and on simulated data: ``phri-intent simulate``
with the paper's robot, with ``--random-robots``, and the sim-to-real base dataset of
:func:`phri_intent.experiment.protocols.sim_to_real.simulate_base` (every ``base_every``-th robot),
with its defaults and with the sensor low-pass and motor-noise corner turned off (as it was
before those options). Those ratios are what a physics-based residual model is left to learn.

The pages are rendered by :mod:`phri_intent.report.calibration`; ``bench/calibration.py``
is the command-line driver.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from phri_intent.control.fitted import FittedAdmittance, admittance_fit
from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.data.io import load_episodes
from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.protocols.sim_to_real.base import simulate_base
from phri_intent.experiment.protocols.sim_to_real.config import SimDataConfig, SimToRealConfig
from phri_intent.experiment.protocols.sim_to_real.robot_sets import RANDOM_ROBOTS
from phri_intent.metrics import HORIZONS
from phri_intent.operator.arm import OperatorBatch
from phri_intent.operator.subjects import SUBJECTS, get_subject
from phri_intent.predict.baselines import make_baseline
from phri_intent.predict.evaluate import evaluate
from phri_intent.sim.batch import episode_rngs, simulate, simulate_many
from phri_intent.sim.config import SimConfig
from phri_intent.sim.loop import closed_loop
from phri_intent.sim.robots import random_robots
from phri_intent.tasks.draw import make_task
from phri_intent.tasks.instance import pad_task

#: Percentiles reported for each quantity.
PERCENTILES = (5, 50, 95, 100)
#: Quantities compared (the record's keys): |u_h| (N), |xd| (m/s), |x - x_ref_r| (m).
QUANTITIES: tuple[str, ...] = ("force", "speed", "deviation")


def motion_mask(ep: Episode, after: float = 1.0) -> np.ndarray:
    """Samples from the reference's start to ``after`` s past its end (bool, (T,))."""
    v = np.linalg.norm(np.gradient(ep.x_ref_r, ep.t, axis=0), axis=1)
    moving = np.flatnonzero(v > 1e-3)
    if moving.size == 0:
        return np.ones(len(ep), dtype=bool)
    t0, t1 = ep.t[moving[0]], ep.t[moving[-1]] + after
    return (ep.t >= t0) & (ep.t <= t1)


def quantities(ep: Episode) -> dict[str, np.ndarray]:
    """Per-sample force magnitude (N), speed (m/s) and deviation from the nominal path (m)."""
    return {
        "force": np.linalg.norm(ep.u_h[:, :2], axis=1),
        "speed": np.linalg.norm(ep.xd[:, :2], axis=1),
        "deviation": np.linalg.norm(ep.x[:, :2] - ep.x_ref_r[:, :2], axis=1),
    }


def distribution(episodes: Sequence[Episode], *, motion_only: bool) -> dict[str, Any]:
    """Percentiles of every quantity over all samples of ``episodes``, and per-trial detours.

    Args:
        episodes: Trials (real or simulated).
        motion_only: Keep only the samples while the reference moves (plus 1 s).

    Returns:
        ``{quantity: {"p5": .., "p50": .., "p95": .., "max": ..}, "max_deviation": {...},
        "episodes": n, "samples": n}``.
    """
    pooled: dict[str, list[np.ndarray]] = {k: [] for k in QUANTITIES}
    max_dev = []
    for ep in episodes:
        q = quantities(ep)
        m = motion_mask(ep) if motion_only else np.ones(len(ep), dtype=bool)
        for k in QUANTITIES:
            pooled[k].append(q[k][m])
        max_dev.append(float(q["deviation"].max()))
    out: dict[str, Any] = {}
    for k in QUANTITIES:
        a = np.concatenate(pooled[k])
        out[k] = {_pname(p): float(np.percentile(a, p)) for p in PERCENTILES}
    out["max_deviation"] = {_pname(p): float(np.percentile(max_dev, p)) for p in (5, 50, 95)} | {
        "mean": float(np.mean(max_dev))
    }
    out["episodes"] = len(episodes)
    out["samples"] = int(sum(len(a) for a in pooled["force"]))
    return out


def _pname(p: int) -> str:
    return "max" if p == 100 else f"p{p}"


def simulate_group(runs: Sequence[tuple[str, str, int]], seed: int) -> tuple[list[Episode], float]:
    """Simulate ``(trajectory, subject, episodes)`` batches under the paper's CGT, no model.

    Returns:
        The episodes and the simulated-time / wall-time ratio.
    """
    out: list[Episode] = []
    wall = 0.0
    for n, (traj, subject, episodes) in enumerate(runs):
        cfg = SimConfig(
            trajectory=traj,
            subject=subject,
            controller="cgt",
            episodes=episodes,
            seed=seed + n,
        )
        t0 = time.perf_counter()
        out.extend(simulate(cfg))
        wall += time.perf_counter() - t0
    return out, sum(e.duration for e in out) / max(wall, 1e-9)


def replay_fitted_robot(
    runs: Sequence[tuple[str, str, int]], fit: dict[str, float], seed: int
) -> tuple[list[Episode], float]:
    """Simulated people on the robot fitted to the real logs (see :func:`.admittance_fit`).

    The closed loop of :func:`phri_intent.sim.simulate` with no model, but the robot is the
    fitted admittance ``M xdd + C xd = u_h + u_r`` with ``u_r = k_p (x_ref_r - x) +
    k_v (xd_ref_r - xd)`` (:class:`~phri_intent.control.fitted.FittedAdmittance`), the law
    that reproduces davide's logs (R^2 ~ 1); the project's CGT has no weights that give this
    pair of gains. Each batch runs as long as its longest task (no padding for a slow
    subject, unlike :func:`phri_intent.sim.simulate`), and ``u_r`` is recorded as NaN.

    Returns:
        The episodes and the simulated-time / wall-time ratio.
    """
    ctrl = FittedAdmittance(fit["M"], fit["C"], fit["k_p"], fit["k_v"])
    out: list[Episode] = []
    wall = 0.0
    for n, (traj, subject, episodes) in enumerate(runs):
        t0 = time.perf_counter()
        rngs = episode_rngs(seed + n, episodes)
        task_list = [make_task(traj, r_task) for r_task, _ in rngs]
        T = max(len(tk) for tk in task_list)
        padded = [pad_task(tk, T) for tk in task_list]
        ops = OperatorBatch.create([get_subject(subject)] * episodes, padded, [r for _, r in rngs])
        trace = closed_loop(ctrl, ops, padded)
        wall += time.perf_counter() - t0
        for b, tk in enumerate(task_list):
            m = len(tk)
            out.append(
                Episode(
                    t=tk.t,
                    x=trace.x[:m, b],
                    xd=trace.xd[:m, b],
                    u_h=trace.u_h[:m, b],
                    u_r=np.full((m, 2), np.nan),
                    x_ref_r=tk.x_ref_r,
                    x_ref_h=ops.x_ref_h[b, :m],
                    meta=EpisodeMeta(f"replay-{traj}-{subject}-{b}", subject=subject),
                )
            )
    return out, sum(e.duration for e in out) / max(wall, 1e-9)


def calibrate(data_dir: Path, episodes: int, seed: int) -> dict[str, Any]:
    """Run the whole comparison (see the module docstring); returns the JSON-able results."""
    real_dir = data_dir / "real"
    if not real_dir.is_dir():
        raise FileNotFoundError(
            f"real recordings not found: {real_dir} is not a folder (set PHRI_SHARED_DATA or "
            "--data to the folder that holds real/<subject>/trial_*)"
        )
    real = load_episodes(real_dir)
    by_subject = {s: [e for e in real if e.meta.subject == s] for s in ("davide", "adriano")}
    for s, eps in by_subject.items():
        if not eps:
            raise ValueError(f"no trials of subject {s!r} under {real_dir}")
    n_lin = max(1, round(episodes * 2 / 5))
    n_sine = max(1, episodes - n_lin)
    fits = {s: admittance_fit(eps) for s, eps in by_subject.items()}
    groups: dict[str, tuple[list[Episode], float | None]] = {
        "real davide": (by_subject["davide"], None),
        "sim base, paper CGT": simulate_group(
            [("linear", "base", n_lin), ("sine", "base", n_sine)], seed
        ),
        "sim base, fitted robot": replay_fitted_robot(
            [("linear", "base", n_lin), ("sine", "base", n_sine)], fits["davide"], seed
        ),
        "real adriano": (by_subject["adriano"], None),
        "sim laggard, paper CGT": simulate_group([("curved", "laggard", episodes)], seed),
        "sim population, paper CGT": simulate_group(
            [
                (traj, subject, max(1, episodes // 3))
                for subject in SUBJECTS
                for traj in ("linear", "curved", "sine")
            ],
            seed,
        ),
    }
    results: dict[str, Any] = {
        "settings": {"episodes": episodes, "seed": seed, "data": str(real_dir)},
        "admittance_fit": fits,
        "groups": {},
    }
    for name, (eps, speed) in groups.items():
        results["groups"][name] = {
            "motion": distribution(eps, motion_only=True),
            "whole": distribution(eps, motion_only=False),
            "realtime_factor": speed,
        }
    results["gap"] = gaps(results)
    return results


def gaps(results: dict[str, Any]) -> dict[str, dict[str, dict[str, float]]]:
    """Ratios simulated / real of every motion-phase statistic, for the paired rows."""
    g = results["groups"]
    pairs = {
        "sim base, paper CGT": "real davide",
        "sim base, fitted robot": "real davide",
        "sim laggard, paper CGT": "real adriano",
    }
    out: dict[str, dict[str, dict[str, float]]] = {}
    for sim_name, real_name in pairs.items():
        s, r = g[sim_name]["motion"], g[real_name]["motion"]
        out[sim_name] = {
            k: {p: (s[k][p] / r[k][p] if r[k][p] > 0 else float("nan")) for p in r[k]}
            for k in (*QUANTITIES, "max_deviation")
        }
    return out


#: Baselines of the rollout comparison; ratios are taken to the first.
ROLLOUT_BASELINES = ("constant-velocity", "constant-acceleration", "impedance")
#: Trajectories of the simulated rollout rows (the training ones).
ROLLOUT_TRAJECTORIES = ("linear", "curved", "sine")
#: A simulated ratio within this relative distance of a real person's counts as matching.
ROLLOUT_TOLERANCE = 0.10


def ratio_gap(rows: dict[str, dict[str, Any]], people: Sequence[str]) -> dict[str, Any]:
    """Each simulated row's rollout ratios over each real person's (1: the same).

    Args:
        rows: Name -> :func:`rollout_errors` (its ``ratio``: baseline -> horizon -> ratio),
            the real people's as ``real <person>``.
        people: The people to compare with.

    Returns:
        Simulated row name -> person -> baseline -> horizon -> ratio / the person's.
    """
    return {
        name: {
            p: {
                b: {h: v / rows[f"real {p}"]["ratio"][b][h] for h, v in row["ratio"][b].items()}
                for b in row["ratio"]
            }
            for p in people
        }
        for name, row in rows.items()
        if not name.startswith("real")
    }


def rollout_errors(episodes: Sequence[Episode], stride: int) -> dict[str, Any]:
    """Pooled e_RMS (mm) of the physical baselines and their ratios to constant velocity.

    Each episode is rolled out with its own robot where its metadata stores one
    (:meth:`phri_intent.predict.baselines.PhysicalRollout.for_episode`).

    Args:
        episodes: Real or simulated trials.
        stride: Step between scored windows (samples).

    Returns:
        ``{"e_rms_mm": {baseline: {"H5": ..}}, "ratio": {baseline: {"H5": ..}}, "episodes": n,
        "windows": n}``, ratios of ``constant-acceleration`` and ``impedance`` only.
    """
    layout = FeatureLayout()
    errs: dict[str, dict[str, float]] = {}
    windows = 0
    for name in ROLLOUT_BASELINES:
        res = evaluate(make_baseline(name, layout), episodes, stride=stride)
        errs[name] = {f"H{h}": float(res.pooled_e_rms_mm[h]) for h in HORIZONS}
        windows = res.n_windows
    cv = errs["constant-velocity"]
    ratio = {name: {h: errs[name][h] / cv[h] for h in cv} for name in ROLLOUT_BASELINES[1:]}
    return {"e_rms_mm": errs, "ratio": ratio, "episodes": len(episodes), "windows": windows}


def _simulate_rows(episodes: int, seed: int) -> dict[str, tuple[list[Episode], str]]:
    """``phri-intent simulate``-like data: base subject, paper's robot and random robots."""
    paper: list[Episode] = []
    rand: list[Episode] = []
    for n, traj in enumerate(ROLLOUT_TRAJECTORIES):
        cfg = SimConfig(
            trajectory=traj, subject="base", controller="cgt", episodes=episodes, seed=seed + n
        )
        paper.extend(simulate(cfg))
        robots = random_robots(episodes, seed=seed + n)  # as `simulate --random-robots`
        configs = [
            replace(cfg, episodes=1, seed=(seed + n) * 1000 + i, **r.sim_kwargs())
            for i, r in enumerate(robots)
        ]
        rand.extend(r.log(ep) for r, ep in zip(robots, simulate_many(configs), strict=True))
    what = f"subject base on {', '.join(ROLLOUT_TRAJECTORIES)}, {episodes} episodes each"
    return {
        "sim simulate, paper robot": (paper, what + ", paper's CGT (M 10 kg, C 100 N s/m)"),
        "sim simulate --random-robots": (rand, what + ", each on its own random robot"),
    }


def rollout_comparison(
    data_dir: Path, episodes: int, seed: int, base_every: int, stride: int
) -> dict[str, Any]:
    """The physical baselines on real and simulated data (see the module docstring).

    Args:
        data_dir: Folder holding ``real/<subject>/trial_*``.
        episodes: Simulated episodes per trajectory of the ``simulate`` rows.
        seed: Seed of the ``simulate`` rows.
        base_every: The base dataset rows use every ``base_every``-th of its robots
            (1: the whole dataset ``phri-intent sim-base`` pre-trains on).
        stride: Step between scored windows (samples).

    Returns:
        JSON-able ``{"settings", "rows": {name: rollout_errors + "what", "sim_s"},
        "gap": {sim row: {person: {baseline: {H: sim ratio / real ratio}}}},
        "matches": {sim row: bool}}`` (``matches``: the impedance ratio within
        :data:`ROLLOUT_TOLERANCE` of both people's at every horizon).
    """
    real_dir = data_dir / "real"
    if not real_dir.is_dir():
        raise FileNotFoundError(
            f"real recordings not found: {real_dir} is not a folder (set PHRI_SHARED_DATA or "
            "--data to the folder that holds real/<subject>/trial_*)"
        )
    if base_every < 1:
        raise ValueError(f"base_every must be >= 1, got {base_every}")
    rows: dict[str, dict[str, Any]] = {}
    people = ("davide", "adriano")
    for person in people:
        eps = load_episodes(real_dir / person)
        if not eps:
            raise ValueError(f"no trials of subject {person!r} under {real_dir}")
        rows[f"real {person}"] = rollout_errors(eps, stride) | {
            "what": f"{len(eps)} UR5 trials",
            "sim_s": None,
        }
    for name, (eps, what) in _simulate_rows(episodes, seed).items():
        rows[name] = rollout_errors(eps, stride) | {"what": what, "sim_s": None}
    robots = RANDOM_ROBOTS[::base_every]
    default = SimToRealConfig(sim=SimDataConfig(robots=robots))
    variants = {
        "sim-base (defaults)": default,
        "sim-base, no sensor low-pass, motor noise as is": replace(
            default, sim=replace(default.sim, sensor_lowpass_hz=0.0, motor_noise_hz_scale=1.0)
        ),
        "sim-base, sensor low-pass only": replace(
            default, sim=replace(default.sim, motor_noise_hz_scale=1.0)
        ),
    }
    for name, cfg in variants.items():
        t0 = time.perf_counter()
        eps = simulate_base(cfg)
        sim_s = time.perf_counter() - t0
        rows[name] = rollout_errors(eps, stride) | {
            "what": f"{len(robots)} of the {len(RANDOM_ROBOTS)} random robots, "
            f"sensor_lowpass_hz={cfg.sim.sensor_lowpass_hz:g}, "
            f"motor_noise_hz_scale={cfg.sim.motor_noise_hz_scale:g}",
            "sim_s": sim_s,
        }
    gap = ratio_gap(rows, people)
    matches = {
        name: all(
            abs(v - 1.0) <= ROLLOUT_TOLERANCE for p in people for v in g[p]["impedance"].values()
        )
        for name, g in gap.items()
    }
    return {
        "settings": {
            "episodes": episodes,
            "seed": seed,
            "base_every": base_every,
            "stride": stride,
            "tolerance": ROLLOUT_TOLERANCE,
            "data": str(real_dir),
        },
        "rows": rows,
        "gap": gap,
        "matches": matches,
    }
