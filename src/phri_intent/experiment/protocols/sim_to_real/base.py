"""The sim-pretrained base model: simulate the base dataset, pre-train on it, load it.

The base dataset (:func:`simulate_base`) runs the training trajectories (linear, curved,
sine) with several simulated subjects on many robots drawn at random (domain
randomisation, :func:`phri_intent.sim.robots.random_robots`), with operator randomisation
(intermittent subjects, wide obstacles, pace, round trips) drawn per batch from streams of
their own; :func:`pretrain` fits the window LSTM+FC on it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from phri_intent.data.episode import Episode
from phri_intent.data.windows import split_by_episode
from phri_intent.experiment.protocols.sim_to_real.config import SimDataConfig, SimToRealConfig
from phri_intent.operator.subjects import SubjectProfile, get_subject
from phri_intent.predict.load import load_lstm
from phri_intent.predict.window import LSTMPredictor
from phri_intent.sim.batch import simulate_many
from phri_intent.sim.config import SimConfig
from phri_intent.sim.robots import SimRobot
from phri_intent.tasks import OBSTACLE_SIZE
from phri_intent.training.loop import EpochStats
from phri_intent.training.target import with_target
from phri_intent.training.window import TrainResult, train_model


def simulate_base(
    config: SimToRealConfig, *, progress: Callable[[int, int], None] | None = None
) -> list[Episode]:
    """The simulated base dataset: every (robot, trajectory, subject), no model in the loop.

    Each (robot, trajectory, subject) batch has its own seed (``config.seed`` + its index),
    so episode ids are unique and the dataset does not depend on the order of the loops.
    ``progress(done, total)`` gets the simulated steps (summed over the vectorised loops).

    Returns:
        ``episodes * len(robots) * len(trajectories) * len(subjects) * len(scales)``
        episodes (each simulated one at every scale).
    """
    c = config.sim
    sims: list[SimConfig] = []
    logs: list[SimRobot] = []
    n = 0
    draws = np.random.default_rng([config.seed, 7])  # the operator randomisation
    wide_draws = np.random.default_rng([config.seed, 8])  # the wide obstacles
    pace_draws = np.random.default_rng([config.seed, 9])  # the subjects' pace
    trip_draws = np.random.default_rng([config.seed, 10])  # the round trips
    for robot in c.robots:
        kw = robot.sim_kwargs()
        for traj in c.trajectories:
            for subject in c.subjects:
                u, amount, burst = (
                    draws.random(),
                    draws.uniform(*c.intermittency),
                    draws.uniform(*c.burst_s),
                )
                person: str | SubjectProfile = subject
                if u < c.intermittent_fraction:
                    person = replace(get_subject(subject), intermittency=amount, burst_s=burst)
                person = _sensed(person, c)
                wide = wide_draws.random() < c.wide_fraction
                v, factor = pace_draws.random(), np.exp(pace_draws.uniform(*np.log(c.pace)))
                if v < c.pace_fraction:
                    profile = person if isinstance(person, SubjectProfile) else get_subject(person)
                    speed = float(np.clip(profile.speed_factor * factor, 0.2, 3.0))
                    person = replace(profile, speed_factor=speed)
                round_trip = bool(trip_draws.random() < c.round_trip_fraction)
                sims.append(
                    SimConfig(
                        trajectory=traj,
                        subject=person,
                        episodes=c.episodes,
                        seed=config.seed * 1000 + n,
                        obstacle_size=c.wide_obstacle if wide else OBSTACLE_SIZE,
                        round_trip=round_trip,
                        **kw,
                    )
                )
                logs.extend([robot] * c.episodes)
                n += 1
    simulated = simulate_many(sims, progress=progress)
    logged = [robot.log(ep) for robot, ep in zip(logs, simulated, strict=True)]
    return [scale_episode(ep, s) for s in c.scales for ep in logged]


def _sensed(person: str | SubjectProfile, config: SimDataConfig) -> str | SubjectProfile:
    """The subject with the config's sensor low-pass, rate and motor-noise corner.

    As is when they are 0, 0 and 1.
    """
    c = config
    if c.sensor_lowpass_hz == 0 and c.motor_noise_hz_scale == 1 and c.sensor_rate_hz == 0:
        return person
    profile = person if isinstance(person, SubjectProfile) else get_subject(person)
    hz = float(np.clip(profile.motor_noise_hz * c.motor_noise_hz_scale, 0.01, 50.0))
    return replace(
        profile,
        sensor_lowpass_hz=float(c.sensor_lowpass_hz),
        motor_noise_hz=hz,
        sensor_rate_hz=float(c.sensor_rate_hz),
    )


def scale_episode(episode: Episode, scale: float) -> Episode:
    """The episode stretched in space by ``scale`` about its first position, same timing.

    Positions, references, velocities and forces are all multiplied by ``scale``: for the
    linear admittance and CGT (eq. 1-2, 11) a scaled trajectory is again a solution, so
    the copy is physically consistent for the robot (the person's force saturation and
    noise are not rescaled, which only makes the copy's person a stronger one).

    Returns:
        The episode itself for a scale of 1, else a scaled copy with id ``<id>-x<scale>``.
    """
    if scale == 1.0:
        return episode
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive number, got {scale!r}")
    o = episode.x[:1]  # (1, dof)
    return replace(
        episode,
        x=o + scale * (episode.x - o),
        xd=scale * episode.xd,
        u_h=scale * episode.u_h,
        u_r=scale * episode.u_r,
        x_ref_r=o + scale * (episode.x_ref_r - o),
        x_ref_h=o + scale * (episode.x_ref_h - o),
        meta=replace(episode.meta, episode_id=f"{episode.meta.episode_id}-x{scale:g}"),
    )


def pretrain(
    episodes: Sequence[Episode],
    config: SimToRealConfig,
    *,
    target: str = "path",
    progress: bool = False,
    on_epoch: Callable[[EpochStats], None] | None = None,
) -> TrainResult:
    """Pre-train the window LSTM+FC on simulated episodes (validation: held-out episodes).

    Args:
        episodes: The simulated base dataset (:func:`simulate_base`).
        config: The sim-to-real settings (preset, pre-training schedule, seed).
        target: ``path`` (the measured positions) or ``intention`` (the simulated people's
            hidden x_ref_h, over eq. 12 inverted with K_h fitted on the training people:
            :func:`phri_intent.training.target.with_target`).
        progress: tqdm progress bar on stderr.
        on_epoch: Called with each epoch's stats (progress reporting).

    Returns:
        The training result; its predictor is named ``sim`` (``sim-intention`` for the
        intention).

    Raises:
        EpisodeError: ``intention`` on an episode that does not hold it (named).
    """
    model_config, train_config = config.configs()
    pre = config.pretrain
    train_config = replace(
        train_config,
        epochs=pre.epochs,
        stride=pre.stride,
        val_stride=pre.val_stride,
        lr_decay_epochs=pre.lr_decay_epochs,
    )
    tr, va, _ = split_by_episode(
        len(episodes), val_fraction=config.pretrain.val_fraction, seed=config.seed
    )
    train_eps = [episodes[i] for i in tr]
    result = train_model(
        train_eps,
        [episodes[i] for i in va],
        model_config=with_target(model_config, target, train_eps),
        train_config=train_config,
        progress=progress,
        on_epoch=on_epoch,
    )
    result.predictor.name = "sim" if target == "path" else f"sim-{target}"
    return result


def load_base(path: Path | str) -> LSTMPredictor:
    """A sim-pretrained window model from a checkpoint (see ``save_base``).

    Raises:
        CheckpointError: (a ValueError) The checkpoint does not load or holds another kind
            of predictor.
    """
    return load_lstm(path, purpose="the sim-to-real base")
