"""The robot tip as a Cartesian impedance (paper eq. 1-2), discretised exactly at the 8 ms period.

The impedance law (eq. 1)

    M (xdd - xdd0) + C (xd - xd0) + K (x - x0) = u_h + u_r

is written as the state space (eq. 2) ``zdot = A z + B_h u_h + B_r u_r`` with ``z = [x, xd]``,
``A = [[0, I], [-M^-1 K, -M^-1 C]]`` and ``B_h = B_r = [[0], [M^-1]]``. The equilibrium terms
act as one more force, ``w = M xdd0 + C xd0 + K x0``, entering through the same input matrix.
Forces are held constant over a control period (zero-order hold, as on the real robot), so the
discrete model ``z+ = Ad z + Gd (u_h + u_r + w)`` is exact (no integration error), with ``Ad``
and ``Gd`` taken from the matrix exponential of the augmented matrix ``[[A, B_h], [0, 0]] dt``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from phri_intent import DT

#: Matrices accepted by :class:`ImpedanceParams`: a diagonal (sequence / 1-D array) or a full
#: square matrix.
MatrixLike = np.ndarray | Sequence[float] | Sequence[Sequence[float]]

#: The paper's impedance (III-A) on every axis: inertia M (kg) and damping C (Ns/m), K = 0.
#: The one default of every robot, rollout and residual base that says "the paper's robot".
PAPER_MASS = 10.0
PAPER_DAMPING = 100.0

#: Relative tolerance of the symmetry and definiteness checks.
_TOL = 1e-9


def as_square(value: MatrixLike, name: str, dof: int | None = None) -> np.ndarray:
    """A float64 square matrix from a diagonal or a full matrix.

    Args:
        value: 1-D diagonal or 2-D square matrix.
        name: Field name used in error messages.
        dof: Expected size, if known.

    Returns:
        (n, n) float64 copy.

    Raises:
        ValueError: Not 1-D or square 2-D, wrong size, or not finite.
    """
    a = np.array(value, dtype=np.float64)
    if a.ndim == 1:
        a = np.diag(a)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] == 0:
        raise ValueError(
            f"{name} must be a diagonal (1-D) or a square matrix, got shape {np.shape(value)}"
        )
    if dof is not None and a.shape[0] != dof:
        raise ValueError(f"{name} must be {dof}x{dof} (or a {dof}-vector), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a


def check_symmetric(a: np.ndarray, name: str, *, definite: bool) -> None:
    """Raise ValueError unless ``a`` is symmetric positive (semi)definite.

    Args:
        a: Square matrix.
        name: Field name used in error messages.
        definite: Require positive definite (else positive semidefinite).
    """
    scale = max(1.0, float(np.max(np.abs(a))))
    if not np.allclose(a, a.T, rtol=0.0, atol=_TOL * scale):
        raise ValueError(f"{name} must be symmetric, got {a.tolist()}")
    eig = np.linalg.eigvalsh(0.5 * (a + a.T))
    lo = float(eig.min())
    if definite and not lo > _TOL * scale:
        raise ValueError(
            f"{name} must be positive definite, got smallest eigenvalue {lo!r} of {a.tolist()}"
        )
    if not definite and lo < -_TOL * scale:
        raise ValueError(
            f"{name} must be positive semidefinite, got smallest eigenvalue {lo!r} of {a.tolist()}"
        )


@dataclass(frozen=True, eq=False)
class ImpedanceParams:
    """Desired inertia, damping and stiffness of the Cartesian impedance (eq. 1).

    Each may be given as its diagonal or as a full symmetric matrix; they are stored as
    (dof, dof) float64 arrays. The defaults are the paper's (III-A): M = diag(10, 10) kg,
    C = diag(100, 100) Ns/m, K = 0, i.e. 2 DoF (x, y). :meth:`paper` gives the same values for
    any number of DoF.

    Attributes:
        M: Inertia (kg, or kg m^2 on rotational axes), symmetric positive definite.
        C: Damping (Ns/m), symmetric positive semidefinite.
        K: Stiffness (N/m), symmetric positive semidefinite.
    """

    M: MatrixLike = field(default_factory=lambda: [PAPER_MASS] * 2)
    C: MatrixLike = field(default_factory=lambda: [PAPER_DAMPING] * 2)
    K: MatrixLike = field(default_factory=lambda: [0.0, 0.0])

    def __post_init__(self) -> None:
        m = as_square(self.M, "ImpedanceParams.M")
        dof = m.shape[0]
        c = as_square(self.C, "ImpedanceParams.C", dof)
        k = as_square(self.K, "ImpedanceParams.K", dof)
        check_symmetric(m, "ImpedanceParams.M (inertia, kg)", definite=True)
        check_symmetric(c, "ImpedanceParams.C (damping, Ns/m)", definite=False)
        check_symmetric(k, "ImpedanceParams.K (stiffness, N/m)", definite=False)
        for name, a in (("M", m), ("C", c), ("K", k)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def dof(self) -> int:
        """Number of Cartesian degrees of freedom."""
        return int(np.shape(self.M)[0])

    @classmethod
    def paper(cls, dof: int = 2) -> ImpedanceParams:
        """The paper's impedance, M = 10 I kg, C = 100 I Ns/m, K = 0, for ``dof`` axes."""
        if not isinstance(dof, int) or dof < 1:
            raise ValueError(f"dof must be an integer >= 1, got {dof!r}")
        return cls(M=[PAPER_MASS] * dof, C=[PAPER_DAMPING] * dof, K=[0.0] * dof)


class ImpedanceRobot:
    """The impedance-controlled robot tip (eq. 1-2), exactly discretised by zero-order hold.

    All episodes of a batch share one robot; states are batched along the first axis.

    Attributes:
        dof: Cartesian degrees of freedom d.
        dt: Control period (s).
        M, C, K: (d, d) inertia, damping and stiffness.
        A: (2d, 2d) continuous state matrix of eq. 2.
        B_h, B_r: (2d, d) input matrices of the human force and the robot effort (equal).
        B: (2d, 2d) ``[B_h, B_r]`` (eq. 9).
        Ad: (2d, 2d) discrete state matrix, ``expm(A dt)``.
        Bd: (2d, 2d) discrete input matrix of ``[u_h, u_r]`` under zero-order hold.
        Gd: (2d, d) discrete input matrix of one force (either half of ``Bd``).
    """

    def __init__(self, M: MatrixLike, C: MatrixLike, K: MatrixLike, dt: float = DT) -> None:
        """Build the model.

        Args:
            M: Inertia, diagonal or (d, d).
            C: Damping (Ns/m), diagonal or (d, d).
            K: Stiffness (N/m), diagonal or (d, d).
            dt: Control period (s), > 0.

        Raises:
            ValueError: A matrix has the wrong shape or definiteness, or dt is not positive.
        """
        params = ImpedanceParams(M=M, C=C, K=K)
        if not (isinstance(dt, int | float) and np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        self.params = params
        self.dt = float(dt)
        d = params.dof
        self.dof = d
        self.M = np.asarray(params.M)
        self.C = np.asarray(params.C)
        self.K = np.asarray(params.K)
        m_inv = np.linalg.inv(self.M)
        # eq. 2
        self.A = np.block([[np.zeros((d, d)), np.eye(d)], [-m_inv @ self.K, -m_inv @ self.C]])
        self.B_h = np.vstack([np.zeros((d, d)), m_inv])
        self.B_r = self.B_h.copy()
        self.B = np.hstack([self.B_h, self.B_r])
        # Exact ZOH: expm([[A, B_h], [0, 0]] dt) = [[Ad, Gd], [0, I]].
        aug = np.zeros((3 * d, 3 * d))
        aug[: 2 * d, : 2 * d] = self.A
        aug[: 2 * d, 2 * d :] = self.B_h
        phi = scipy.linalg.expm(aug * self.dt)
        self.Ad = phi[: 2 * d, : 2 * d].copy()
        self.Gd = phi[: 2 * d, 2 * d :].copy()
        self.Bd = np.hstack([self.Gd, self.Gd])
        # Transposed copies for row-batched products z @ Ad^T (contiguous, computed once).
        self._AdT = np.ascontiguousarray(self.Ad.T)
        self._GdT = np.ascontiguousarray(self.Gd.T)
        self._MT = np.ascontiguousarray(self.M.T)
        self._CT = np.ascontiguousarray(self.C.T)
        self._KT = np.ascontiguousarray(self.K.T)
        self._has_k = bool(np.any(self.K != 0))

    @classmethod
    def from_params(cls, params: ImpedanceParams, dt: float = DT) -> ImpedanceRobot:
        """The robot with the impedance ``params``."""
        return cls(params.M, params.C, params.K, dt)

    def __repr__(self) -> str:
        return (
            f"ImpedanceRobot(M={np.diag(self.M).tolist()}, C={np.diag(self.C).tolist()}, "
            f"K={np.diag(self.K).tolist()}, dt={self.dt})"
        )

    def with_stiffness(self, K: MatrixLike, C: MatrixLike | None = None) -> ImpedanceRobot:
        """A robot with the same inertia and period but stiffness ``K`` (and damping ``C``)."""
        return ImpedanceRobot(self.M, self.C if C is None else C, K, self.dt)

    def with_added_mass(self, mass: float) -> ImpedanceRobot:
        """The robot carrying a rigid object of ``mass`` kg: M grows on the translational axes.

        The first ``min(dof, 3)`` axes are translations (x, y, z); rotational inertia is left
        unchanged (an object's rotational inertia depends on its shape, not only its mass).

        Raises:
            ValueError: ``mass`` is negative or not finite.
        """
        if not (np.isfinite(mass) and mass >= 0):
            raise ValueError(f"added mass must be a finite number of kg >= 0, got {mass!r}")
        m = self.M.copy()
        n = min(self.dof, 3)
        m[np.arange(n), np.arange(n)] += float(mass)
        return ImpedanceRobot(m, self.C, self.K, self.dt)

    def equilibrium_force(
        self,
        x0: np.ndarray | None = None,
        xd0: np.ndarray | None = None,
        xdd0: np.ndarray | None = None,
    ) -> np.ndarray | float:
        """The equilibrium terms of eq. 1 as a force, ``w = M xdd0 + C xd0 + K x0`` (N).

        Args:
            x0: (B, d) spring equilibrium (m), or None for zero.
            xd0: (B, d) equilibrium velocity (m/s), or None for zero.
            xdd0: (B, d) equilibrium acceleration (m/s^2), or None for zero.

        Returns:
            (B, d) force, or the scalar 0.0 when every term is None.
        """
        w: np.ndarray | float = 0.0
        if x0 is not None and self._has_k:
            w = w + np.asarray(x0) @ self._KT
        if xd0 is not None:
            w = w + np.asarray(xd0) @ self._CT
        if xdd0 is not None:
            w = w + np.asarray(xdd0) @ self._MT
        return w

    def step(
        self,
        z: np.ndarray,
        u_h: np.ndarray,
        u_r: np.ndarray,
        x0: np.ndarray | None = None,
        xd0: np.ndarray | None = None,
        xdd0: np.ndarray | None = None,
    ) -> np.ndarray:
        """Advance the state by one period, forces held constant over it.

        Args:
            z: (B, 2d) state ``[x, xd]`` (m, m/s).
            u_h: (B, d) measured human force (N).
            u_r: (B, d) robot assistive effort (N).
            x0: (B, d) spring equilibrium (m); None for zero.
            xd0: (B, d) equilibrium velocity (m/s); None for zero.
            xdd0: (B, d) equilibrium acceleration (m/s^2); None for zero.

        Returns:
            (B, 2d) state one period later.
        """
        f = u_h + u_r
        if x0 is not None or xd0 is not None or xdd0 is not None:
            f = f + self.equilibrium_force(x0, xd0, xdd0)
        return z @ self._AdT + f @ self._GdT

    def acceleration(self, z: np.ndarray, z_next: np.ndarray) -> np.ndarray:
        """Mean tip acceleration over a step, ``(xd_next - xd) / dt`` (m/s^2), shape (B, d)."""
        d = self.dof
        return (z_next[:, d:] - z[:, d:]) / self.dt
