"""The paper's two comparison controllers: classic impedance (IMP) and mass-damper (MG).

Neither adds an assistive effort (u_r = 0); they differ in the impedance they run. IMP is a
spring-damper pulling the tip towards the nominal reference (the robot follows its own plan
and the person must push it away), MG is the plain mass-damper with no spring (the robot goes
wherever it is pushed, with no notion of the plan).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from phri_intent.control.base import Controller, PointInput, check_state
from phri_intent.robot import ImpedanceRobot, MatrixLike, as_square, check_symmetric


@dataclass(frozen=True, eq=False)
class IMPConfig:
    """Spring of the classic impedance controller.

    Attributes:
        stiffness: K (N/m), diagonal or full symmetric positive definite; defaults to
            diag(200, 200). For another dof give a matching diagonal (or use :meth:`paper`).
        damping_ratio: C is this fraction of critical damping, ``C = zeta 2 sqrt(K M)``
            (0.9 by default); >= 0.
    """

    stiffness: MatrixLike = field(default_factory=lambda: [200.0, 200.0])
    damping_ratio: float = 0.9

    def __post_init__(self) -> None:
        k = as_square(self.stiffness, "IMPConfig.stiffness")
        check_symmetric(k, "IMPConfig.stiffness (N/m)", definite=True)
        k.setflags(write=False)
        object.__setattr__(self, "stiffness", k)
        z = self.damping_ratio
        if isinstance(z, bool) or not isinstance(z, int | float) or not (np.isfinite(z) and z >= 0):
            raise ValueError(f"IMPConfig.damping_ratio must be a finite number >= 0, got {z!r}")
        object.__setattr__(self, "damping_ratio", float(z))

    @property
    def dof(self) -> int:
        """Cartesian degrees of freedom."""
        return int(np.shape(self.stiffness)[0])

    @classmethod
    def paper(cls, dof: int = 2) -> IMPConfig:
        """K = 200 I N/m, 90 % of critical damping, for ``dof`` axes."""
        if not isinstance(dof, int) or dof < 1:
            raise ValueError(f"dof must be an integer >= 1, got {dof!r}")
        return cls(stiffness=[200.0] * dof)


def critical_damping(M: np.ndarray, K: np.ndarray) -> np.ndarray:
    """The critical damping matrix ``2 M^1/2 (M^-1/2 K M^-1/2)^1/2 M^1/2`` (Ns/m).

    For diagonal M and K this is ``2 sqrt(K M)`` axis by axis; in general it makes every mode
    of ``M xdd + C xd + K x = 0`` critically damped.
    """
    m_half = np.real(scipy.linalg.sqrtm(M))
    m_ihalf = np.linalg.inv(m_half)
    inner = np.real(scipy.linalg.sqrtm(m_ihalf @ K @ m_ihalf))
    c = 2.0 * m_half @ inner @ m_half
    return 0.5 * (c + c.T)


class PassiveController(Controller):
    """A controller whose robot adds no assistive effort (u_r = 0): IMP and MG (III-D)."""

    def _effort(self, z: np.ndarray, ref: PointInput) -> np.ndarray:
        """Zero effort (B, d): any spring is part of the impedance law, not of u_r."""
        return np.zeros((check_state(z, self.robot.dof), self.robot.dof))


class IMPController(PassiveController):
    """Classic impedance: no assistive effort, a spring to the nominal reference.

    The impedance law (eq. 1) runs with ``x0 = x_ref_r`` and the reference's own velocity and
    acceleration as ``xd0``, ``xdd0``.

    Attributes:
        config: The spring.
    """

    name = "imp"

    def __init__(self, base: ImpedanceRobot, config: IMPConfig | None = None) -> None:
        """Build the spring-damper from the inertia of ``base``.

        Args:
            base: Impedance model whose inertia and period are kept; its K must be zero (IMP
                sets its own) and its damping is replaced.
            config: Spring; None for :meth:`IMPConfig.paper` at the robot's dof.

        Raises:
            ValueError: ``base`` has a stiffness, or the config's dof differs.
        """
        cfg = IMPConfig.paper(base.dof) if config is None else config
        if cfg.dof != base.dof:
            raise ValueError(f"IMPConfig is for {cfg.dof} DoF, the robot has {base.dof}")
        if np.any(base.K != 0):
            raise ValueError(
                "IMP sets its own stiffness (IMPConfig.stiffness); the base impedance must have "
                f"K = 0, got K = {base.K.tolist()}"
            )
        k = np.asarray(cfg.stiffness)
        c = cfg.damping_ratio * critical_damping(base.M, k)
        self.config = cfg
        self.robot = base.with_stiffness(k, c)

    def equilibrium(
        self, x_ref_r: np.ndarray, xd_ref_r: np.ndarray, xdd_ref_r: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The nominal reference with its velocity and acceleration."""
        return x_ref_r, xd_ref_r, xdd_ref_r


class MGController(PassiveController):
    """Mass-damper: no spring, no assistive effort; the tip goes where it is pushed."""

    name = "mg"

    def __init__(self, base: ImpedanceRobot) -> None:
        """Run ``base`` as is.

        Raises:
            ValueError: ``base`` has a stiffness (a mass-damper has none).
        """
        if np.any(base.K != 0):
            raise ValueError(
                f"MG is a plain mass-damper: the impedance must have K = 0, got {base.K.tolist()}"
            )
        self.robot = base
