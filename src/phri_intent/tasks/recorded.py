"""A task made from a recorded trial: its reference, and the person's path as intent."""

from __future__ import annotations

import numpy as np

from phri_intent import DT
from phri_intent.data.episode import Episode
from phri_intent.tasks.instance import RECORDED, TRAJECTORIES, TaskInstance

#: A task made from a recorded trial: the person's path is their recorded position this far
#: ahead (s), smoothed with a Gaussian of this standard deviation (s) ...
RECORDED_LEAD_S = 0.1
RECORDED_SMOOTH_S = 0.04
#: ... and the task moves while the reference or that path moves faster than this (m/s).
RECORDED_MOVING = 0.005


def _gaussian_smooth(a: np.ndarray, sigma: float) -> np.ndarray:
    """Zero-phase Gaussian smoothing along axis 0 (``sigma`` in samples), ends held."""
    if sigma <= 0:
        return a.copy()
    r = int(np.ceil(4 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    padded = np.pad(a, ((r, r), (0, 0)), mode="edge")
    return np.stack([np.convolve(padded[:, j], k, mode="valid") for j in range(a.shape[1])], 1)


def task_from_episode(
    episode: Episode,
    *,
    lead_s: float = RECORDED_LEAD_S,
    smooth_s: float = RECORDED_SMOOTH_S,
    dt: float = DT,
) -> TaskInstance:
    """A task made from a recorded trial: its reference, and the person's own path as intent.

    The simulated person of such a task does not follow the reference around an obstacle:
    they mean to go where the recorded person went (``TaskInstance.x_path``), on their own
    clock around the recording's (with :func:`phri_intent.operator.follow_recording`). Run
    on other robots and by other arms, it gives a simulated twin of the trial: the same
    path and reference, other forces, lags and timing.

    Args:
        episode: A recorded (or simulated) trial; only ``t``, ``x`` and ``x_ref_r`` are read.
        lead_s: How far ahead of the recorded position the person's intent runs (s), >= 0:
            a simulated arm lags what it pulls towards.
        smooth_s: Standard deviation (s) of the Gaussian the recorded path is smoothed with,
            >= 0 (the recording's noise is not the person's intent).
        dt: Sample period of the task (s); the trial is resampled onto it.

    Returns:
        The task, named after the trial's trajectory (or :data:`RECORDED`), with no obstacle.

    Raises:
        ValueError: Non-finite positions, a bad ``lead_s`` / ``smooth_s`` / ``dt``, or a
            trial in which neither the reference nor the person moves.
    """
    where = f"episode {episode.meta.episode_id!r}" + (
        f" ({episode.meta.path})" if episode.meta.path else ""
    )
    for name, v in (("lead_s", lead_s), ("smooth_s", smooth_s)):
        if not (isinstance(v, int | float) and np.isfinite(v) and 0.0 <= v <= 5.0):
            raise ValueError(f"task_from_episode: {name} must be in [0, 5] s, got {v!r}")
    if not (isinstance(dt, int | float) and np.isfinite(dt) and dt > 0):
        raise ValueError(f"task_from_episode: dt must be a positive number of seconds, got {dt!r}")
    episode.check_finite(("x", "x_ref_r"))
    t_rec = episode.t - episode.t[0]
    t = np.arange(int(np.floor(t_rec[-1] / dt + 1e-9)) + 1) * dt
    if t.size < 2:
        raise ValueError(f"{where}: too short to make a task of ({episode.duration} s)")

    def resample(a: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(t, t_rec, a[:, j]) for j in range(a.shape[1])], 1)

    ref = resample(episode.x_ref_r)
    smooth = _gaussian_smooth(resample(episode.x), smooth_s / dt)
    path = np.stack([np.interp(t + lead_s, t, smooth[:, j]) for j in range(smooth.shape[1])], 1)
    xd_ref = np.gradient(ref, dt, axis=0)
    xd_path = np.gradient(path, dt, axis=0)
    moving = np.flatnonzero(
        (np.linalg.norm(xd_ref, axis=1) > RECORDED_MOVING)
        | (np.linalg.norm(xd_path, axis=1) > RECORDED_MOVING)
    )
    if moving.size == 0:
        raise ValueError(
            f"{where}: neither the reference nor the person moves faster than "
            f"{RECORDED_MOVING} m/s: no task to make"
        )
    traj = episode.meta.trajectory
    return TaskInstance(
        name=traj if traj in TRAJECTORIES else RECORDED,
        t=t,
        x_ref_r=ref,
        xd_ref_r=xd_ref,
        xdd_ref_r=np.gradient(xd_ref, dt, axis=0),
        obstacle=None,
        start_pause=float(t[moving[0]]),
        motion_end=float(t[moving[-1]]),
        x_path=path,
        xd_path=xd_path,
    )
