"""The robot fitted to the real logs, as a controller the closed loop can run.

``docs/calibration.md`` fits davide's logs with the admittance law
``M xdd + C xd = u_h + u_r`` and a pull ``u_r = k_p (x_ref_r - x) + k_v (xd_ref_r - xd)``
towards the nominal reference (R^2 ~ 1); the project's CGT has no weights that give this
pair of gains. :class:`FittedAdmittance` is that robot, so that
:func:`phri_intent.sim.loop.closed_loop` runs it like any other controller
(:func:`phri_intent.experiment.protocols.calibration.replay_fitted_robot`). It is not in the
controller registry: it exists to replay a fit, not to be chosen by name.
"""

from __future__ import annotations

import numpy as np

from phri_intent.control.base import Controller, PointInput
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
