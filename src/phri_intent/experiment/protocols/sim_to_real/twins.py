"""Simulated twins of a real trial: its reference and path, other robots and arms.

Beyond the paper (the ``sim+twin`` row): each twin runs a training trial's own reference
and the person's own recorded path as the simulated person's intent
(:func:`phri_intent.tasks.task_from_episode`), on a robot and with an arm drawn from the
base dataset's, at the recording's pace give or take the arm's timing jitter. The
simulator turns a person's two trials into many of the same paths, with other forces,
lags and timing.
"""

from __future__ import annotations

import zlib
from dataclasses import replace

import numpy as np

from phri_intent.data.episode import Episode
from phri_intent.experiment.protocols.sim_to_real.config import SimToRealConfig
from phri_intent.operator.subjects import follow_recording, get_subject
from phri_intent.sim.batch import simulate_many
from phri_intent.sim.config import SimConfig
from phri_intent.sim.robots import SimRobot
from phri_intent.tasks import task_from_episode


def mean_force(episode: Episode) -> float:
    """Mean planar human force magnitude (N): what a twin must reproduce of its trial."""
    return float(np.mean(np.linalg.norm(episode.u_h[:, :2], axis=1)))


def simulate_twins(trial: Episode, config: SimToRealConfig) -> list[Episode]:
    """Simulated twins of a real trial: its reference and path, other robots and arms.

    Each twin runs :func:`phri_intent.tasks.task_from_episode` of the trial (its reference;
    the person's intent is their recorded path, ``twins.lead_s`` ahead) with a robot drawn
    from ``sim.robots`` (logged as that robot logs) and an arm drawn from ``sim.subjects``
    on the recording's clock (:func:`phri_intent.operator.follow_recording`). A twin is
    kept only if its mean force is within ``twins.force_ratio`` of the trial's, so the
    robot and arm are ones that reproduce the trial at about its effort. The draws come
    from a stream of ``config.seed`` and the trial's id, so a trial has the same twins in
    every fold.

    Returns:
        ``twins.count`` episodes, or fewer if ``10 * count`` draws did not give as many.

    Raises:
        ValueError: No draw reproduces the trial's force.
    """
    tc, robots_in, subjects_in = config.twins, config.sim.robots, config.sim.subjects
    n = tc.count
    trial_id = trial.meta.episode_id
    rng = np.random.default_rng([config.seed, 11, zlib.crc32(trial_id.encode())])
    force = max(mean_force(trial), 0.1)
    kept: list[Episode] = []
    drawn = 0
    while len(kept) < n and drawn < 10 * n:
        sims: list[SimConfig] = []
        robots: list[SimRobot] = []
        for _ in range(min(n - len(kept), 10 * n - drawn)):
            robot = robots_in[int(rng.integers(len(robots_in)))]
            subject = follow_recording(
                get_subject(subjects_in[int(rng.integers(len(subjects_in)))])
            )
            task = task_from_episode(trial, lead_s=float(rng.uniform(*tc.lead_s)))
            seed = int(rng.integers(2**31))
            sims.append(
                SimConfig(
                    trajectory=task.name,
                    subject=subject,
                    episodes=1,
                    seed=seed,
                    task=task,
                    **robot.sim_kwargs(),
                )
            )
            robots.append(robot)
        drawn += len(sims)
        for robot, ep in zip(robots, simulate_many(sims), strict=True):
            ep = robot.log(ep)
            ratio = mean_force(ep) / force
            if 1.0 / tc.force_ratio <= ratio <= tc.force_ratio:
                meta = replace(ep.meta, episode_id=f"{trial_id}/twin-{len(kept):03d}")
                kept.append(replace(ep, meta=meta))
    if not kept:
        raise ValueError(
            f"no simulated twin of trial {trial_id!r} in {drawn} draws has a mean force "
            f"within a factor {tc.force_ratio} of the trial's {force:.2f} N"
        )
    return kept
