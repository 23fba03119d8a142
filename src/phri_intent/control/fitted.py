"""The robot fitted to the real logs, as a controller the closed loop can run.

``docs/calibration.md`` fits davide's logs with the admittance law
``M xdd + C xd = u_h + u_r`` and a pull ``u_r = k_p (x_ref_r - x) + k_v (xd_ref_r - xd)``
towards the nominal reference (R^2 ~ 1); the project's CGT has no weights that give this
pair of gains. :func:`admittance_fit` is that least-squares fit (an estimator of the robot,
so it lives beside the robot it estimates) and :class:`FittedAdmittance` that robot, so
that :func:`phri_intent.sim.loop.closed_loop` runs it like any other controller
(:func:`phri_intent.experiment.protocols.calibration.replay_fitted_robot`). It is not in the
controller registry: it exists to replay a fit, not to be chosen by name.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.signal

from phri_intent.control.base import Controller, PointInput
from phri_intent.data.episode import Episode
from phri_intent.robot import ImpedanceRobot


class FittedAdmittance(Controller):
    """A mass-damper robot (K = 0) pulled towards the nominal reference by fixed gains.

    Args:
        M: Fitted admittance inertia (kg), on every axis.
        C: Fitted admittance damping (N s/m), on every axis.
        k_p: Pull towards the nominal position (N/m).
        k_v: Pull towards the nominal velocity (N s/m).
        dof: Cartesian degrees of freedom.
    """

    name = "fitted"

    def __init__(self, M: float, C: float, k_p: float, k_v: float, *, dof: int = 2) -> None:
        """Build the robot ``ImpedanceRobot([M] * dof, [C] * dof, [0] * dof)``."""
        self.robot = ImpedanceRobot([M] * dof, [C] * dof, [0.0] * dof)
        self.k_p = k_p
        self.k_v = k_v

    def _effort(self, z: np.ndarray, ref: PointInput) -> np.ndarray:
        """``u_r = k_p (x_ref_r - x) + k_v (xd_ref_r - xd)`` (N), (B, d).

        The human reference is not read.
        """
        d = self.dof
        return self.k_p * (ref.x_ref_r - z[:, :d]) + self.k_v * (ref.xd_ref_r - z[:, d:])


def admittance_fit(episodes: Sequence[Episode]) -> dict[str, float]:
    """Least-squares fit of the real logs by the admittance law with a pull to the reference.

    ``u_h = M xdd + C xd - k_p (x_ref_r - x) - k_v (xd_ref_r - xd)``, both axes pooled, on the
    samples where the person pushes (``|u_h| > 0.5 N``); xdd and xd_ref_r by a
    Savitzky-Golay derivative (15 samples, order 2).

    Returns:
        ``M`` (kg), ``C`` (N s/m), ``k_p`` (N/m), ``k_v`` (N s/m), ``r2``.
    """
    rows, ys = [], []
    for ep in episodes:
        dt = float(np.median(np.diff(ep.t)))
        acc = scipy.signal.savgol_filter(ep.xd, 15, 2, deriv=1, delta=dt, axis=0)
        vref = scipy.signal.savgol_filter(ep.x_ref_r, 15, 2, deriv=1, delta=dt, axis=0)
        m = np.linalg.norm(ep.u_h, axis=1) > 0.5
        for j in range(min(ep.dof, 2)):
            rows.append(
                np.stack(
                    [
                        acc[m, j],
                        ep.xd[m, j],
                        -(ep.x_ref_r[m, j] - ep.x[m, j]),
                        -(vref[m, j] - ep.xd[m, j]),
                    ],
                    axis=1,
                )
            )
            ys.append(ep.u_h[m, j])
    x, y = np.concatenate(rows), np.concatenate(ys)
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    r2 = 1.0 - float(np.mean((y - x @ coef) ** 2) / np.var(y))
    return {
        "M": float(coef[0]),
        "C": float(coef[1]),
        "k_p": float(coef[2]),
        "k_v": float(coef[3]),
        "r2": r2,
    }
