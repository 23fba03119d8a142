"""The human reference a controller reads, taken from a forecast of the person's motion.

The paper hands the LQ-CGT the 20th forecast point (``reference_and_velocity``); a horizon
controller (the MPC) reads every point with its velocity (``trajectory_velocity``). The
simulated closed loop (:mod:`phri_intent.sim.loop`) and the forecast server's controller
(:mod:`phri_intent.runtime.assist`) both build their references here.
"""

from __future__ import annotations

import numpy as np


def trajectory_velocity(pred: np.ndarray, x: np.ndarray, dt: float) -> np.ndarray:
    """Velocity along a forecast, point by point as :func:`reference_and_velocity` takes it.

    Args:
        pred: (B, N, d) predicted positions at T+1..T+N (m).
        x: (B, d) position at T (m), the point before the forecast.
        dt: Sample period (s).

    Returns:
        (B, N, d) velocities (m/s): central differences, the current position before the
        start, one-sided at the end.
    """
    padded = np.concatenate([x[:, None, :], pred, pred[:, -1:]], axis=1)  # (B, N + 2, d)
    v = (padded[:, 2:] - padded[:, :-2]) / (2.0 * dt)
    v[:, -1] = (pred[:, -1] - padded[:, -3]) / dt
    return v


def reference_and_velocity(
    pred: np.ndarray, x: np.ndarray, j: int, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """The j-th predicted point and its velocity from the forecast's own differences.

    Args:
        pred: (B, N, d) predicted positions at T+1..T+N (m).
        x: (B, d) position at T (m), the point before the forecast.
        j: Index into the horizon.
        dt: Sample period (s).

    Returns:
        ``(x_h, xd_h)``, two (B, d): the point and the central difference around it (one-sided
        at the end of the horizon; the current position stands before its start).
    """
    n = pred.shape[1]
    before = pred[:, j - 1] if j >= 1 else x
    if j + 1 < n:
        return pred[:, j], (pred[:, j + 1] - before) / (2.0 * dt)
    return pred[:, j], (pred[:, j] - before) / dt
