"""The one controller interface: the robot's assistive effort u_r of eq. 1.

A controller owns the impedance model it runs (:attr:`Controller.robot`): the CGT and the
mass-damper use the paper's M, C and K = 0, the classic impedance controller its own spring.
It also says which equilibrium ``(x0, xd0, xdd0)`` its impedance law pulls towards, so that
the simulator can drive :meth:`phri_intent.robot.ImpedanceRobot.step` without knowing which
controller runs.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from phri_intent.robot import ImpedanceRobot


class Controller(ABC):
    """Computes the robot effort u_r, batched over episodes.

    Attributes:
        name: Registry name (``cgt``, ``imp``, ``mg``, ``mpc``).
        robot: The impedance model (eq. 1-2) this controller runs.
        uses_human_reference: Whether :meth:`effort` reads the human reference; when False
            the simulator does not query a predictor.
        reference_horizon: Steps of reference trajectory :meth:`effort_trajectory` reads
            (the MPC's N); 0 (the CGT, IMP and MG): the controller takes point references
            through :meth:`effort` only.
    """

    name: str
    robot: ImpedanceRobot
    uses_human_reference: bool = False
    reference_horizon: int = 0

    @property
    def dof(self) -> int:
        """Cartesian degrees of freedom."""
        return self.robot.dof

    @abstractmethod
    def effort(
        self,
        z: np.ndarray,
        x_ref_r: np.ndarray,
        xd_ref_r: np.ndarray,
        x_ref_h: np.ndarray,
        xd_ref_h: np.ndarray | None = None,
    ) -> np.ndarray:
        """The robot's assistive effort for a batch of states.

        Args:
            z: (B, 2d) state ``[x, xd]`` (m, m/s).
            x_ref_r: (B, d) nominal robot reference (m).
            xd_ref_r: (B, d) its velocity (m/s).
            x_ref_h: (B, d) human reference (m): a predictor's estimate, or the nominal
                reference when there is none.
            xd_ref_h: (B, d) velocity of the human reference (m/s); None means zero.

        Returns:
            (B, d) u_r (N).
        """

    def effort_trajectory(
        self,
        z: np.ndarray,
        x_ref_r_traj: np.ndarray,
        xd_ref_r_traj: np.ndarray,
        x_ref_h_traj: np.ndarray,
        xd_ref_h_traj: np.ndarray,
        *,
        u_h: np.ndarray | None = None,
        x_ref_r_now: np.ndarray | None = None,
        xd_ref_r_now: np.ndarray | None = None,
    ) -> np.ndarray:
        """The effort from references along the horizon (controllers with a horizon).

        The simulator calls this instead of :meth:`effort` when :attr:`reference_horizon` is
        positive, with the whole forecast.

        Args:
            z: (B, 2d) state ``[x, xd]`` (m, m/s).
            x_ref_r_traj: (B, N, d) nominal reference at T+1..T+N (m).
            xd_ref_r_traj: (B, N, d) its velocity (m/s).
            x_ref_h_traj: (B, N, d) forecast of the person's positions at T+1..T+N (m).
            xd_ref_h_traj: (B, N, d) its velocity (m/s).
            u_h: (B, d) measured human force now (N), for controllers that read it.
            x_ref_r_now: (B, d) nominal reference at T (m), for controllers that also take
                a point reference (None: the trajectory's first point).
            xd_ref_r_now: (B, d) its velocity (m/s).

        Returns:
            (B, d) u_r (N).

        Raises:
            NotImplementedError: The controller takes point references only.
        """
        raise NotImplementedError(
            f"controller {self.name!r} takes point references only (reference_horizon = 0); "
            "call effort()"
        )

    def equilibrium(
        self, x_ref_r: np.ndarray, xd_ref_r: np.ndarray, xdd_ref_r: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The equilibrium ``(x0, xd0, xdd0)`` of this controller's impedance law (eq. 1).

        Args:
            x_ref_r: (B, d) nominal reference (m).
            xd_ref_r: (B, d) its velocity (m/s).
            xdd_ref_r: (B, d) its acceleration (m/s^2).

        Returns:
            The three (B, d) arrays, or None when the equilibrium terms are zero (the default:
            K = 0 and no moving equilibrium).
        """
        return None

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, robot={self.robot!r})"


def check_state(z: np.ndarray, dof: int) -> int:
    """The batch size B of a (B, 2*dof) state; ValueError naming the shape otherwise."""
    shape = np.shape(z)
    if len(shape) != 2 or shape[1] != 2 * dof:
        raise ValueError(f"z must have shape (B, {2 * dof}) = (batch, [x, xd]), got {shape}")
    return int(shape[0])


def check_batch(a: np.ndarray, name: str, shape: tuple[int, int]) -> None:
    """Raise ValueError unless ``a`` has ``shape`` (used at controller entry points)."""
    if np.shape(a) != shape:
        raise ValueError(f"{name} must have shape {shape}, got {np.shape(a)}")
