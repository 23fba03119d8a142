"""The cooperative game-theoretic (LQ-CGT) assistive controller (paper II-A, eq. 4-11).

Human and robot are two players of a linear-quadratic game on the impedance model (eq. 2),
each with a quadratic cost (eq. 4) on its distance from its own and the partner's reference.
Cooperating, they minimise ``J_c = alpha J_h + (1 - alpha) J_r`` (eq. 5), which is one LQR
problem in the shared reference ``z_ref`` (eq. 8) with weights ``Q_c`` (eq. 6) and ``R_c``
(eq. 7) on the stacked input ``u = [u_h, u_r]`` (eq. 9-10). Its full-state feedback (eq. 11)
is ``u = -K_gt (z - z_ref)`` with ``K_gt = R_c^-1 B^T P`` and P the stabilising solution of the
continuous algebraic Riccati equation

    A^T P + P A - P B R_c^-1 B^T P + Q_c = 0

(the paper prints ``P A^T`` for the second term, a typo: the Riccati equation of the LQR
problem (10) is symmetric). Only the robot's slice of u is applied.

Convention of the weights: ``Q_ij`` is the weight player i puts on its distance from player
j's reference (eq. 4). Expanding eq. 5 then weighs ``z_ref,h`` by
``Q_h = alpha Q_hh + (1 - alpha) Q_rh`` and ``z_ref,r`` by ``Q_r = alpha Q_hr + (1 - alpha) Q_rr``,
so that ``Q_h + Q_r = Q_c`` (eq. 6) and ``z_ref`` (eq. 8) is a weighted mean of the two
references. The paper's text writes ``Q_hr`` in ``Q_h`` and ``Q_rh`` in ``Q_r``; that would
break ``Q_h + Q_r = Q_c`` whenever ``Q_hr != Q_rh`` (with the paper's values, both zero, the
two readings agree).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from phri_intent.control.base import Controller, PointInput, check_batch
from phri_intent.robot import ImpedanceRobot, MatrixLike, as_square, check_symmetric

#: The paper's assistance level alpha (eq. 5, III-A): the one default of every CGT, MPC game
#: and online arbitration.
PAPER_ALPHA = 0.8

#: Paper III-A, per axis: position weight 1, velocity weight 1e-4; input weight 5e-4.
_Q_POS, _Q_VEL, _R = 1.0, 1e-4, 5e-4


def _paper_q(dof: int) -> list[float]:
    return [_Q_POS] * dof + [_Q_VEL] * dof


@dataclass(frozen=True, eq=False)
class CGTConfig:
    """Weights of the two players' costs (eq. 4) and the assistance level alpha (eq. 5).

    Matrices may be given as diagonals; they are stored as float64 arrays. ``Q_*`` are
    (2d, 2d) on the state ``[x, xd]``, ``R_*`` are (d, d) on the forces. The defaults are the
    paper's (III-A) for 2 DoF; :meth:`paper` gives them for any number of DoF.

    Attributes:
        Q_hh: Human's weight on its distance from its own reference, symmetric PSD.
        Q_hr: Human's weight on its distance from the robot's reference, symmetric PSD.
        Q_rh: Robot's weight on its distance from the human's reference, symmetric PSD.
        Q_rr: Robot's weight on its distance from its own reference, symmetric PSD.
        R_h: Human's effort weight (1/N^2), symmetric positive definite.
        R_r: Robot's effort weight (1/N^2), symmetric positive definite.
        alpha: Weight of the human's cost in the shared one, in (0, 1); higher is more
            assistive (the paper: 0.8).
    """

    Q_hh: MatrixLike = field(default_factory=lambda: _paper_q(2))
    Q_hr: MatrixLike = field(default_factory=lambda: [0.0] * 4)
    Q_rh: MatrixLike = field(default_factory=lambda: [0.0] * 4)
    Q_rr: MatrixLike = field(default_factory=lambda: _paper_q(2))
    R_h: MatrixLike = field(default_factory=lambda: [_R] * 2)
    R_r: MatrixLike = field(default_factory=lambda: [_R] * 2)
    alpha: float = PAPER_ALPHA

    def __post_init__(self) -> None:
        r_h = as_square(self.R_h, "CGTConfig.R_h")
        d = r_h.shape[0]
        mats = {"R_h": r_h, "R_r": as_square(self.R_r, "CGTConfig.R_r", d)}
        for name in ("Q_hh", "Q_hr", "Q_rh", "Q_rr"):
            mats[name] = as_square(getattr(self, name), f"CGTConfig.{name}", 2 * d)
        for name, a in mats.items():
            check_symmetric(a, f"CGTConfig.{name}", definite=name.startswith("R"))
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        alpha = self.alpha
        if isinstance(alpha, bool) or not isinstance(alpha, int | float) or not 0 < alpha < 1:
            raise ValueError(
                f"CGTConfig.alpha must be a number in the open interval (0, 1), got {alpha!r}"
            )
        object.__setattr__(self, "alpha", float(alpha))

    @property
    def dof(self) -> int:
        """Cartesian degrees of freedom (the size of R_h)."""
        return int(np.shape(self.R_h)[0])

    @classmethod
    def paper(cls, dof: int = 2, alpha: float = PAPER_ALPHA) -> CGTConfig:
        """The paper's weights extended to ``dof`` axes."""
        if not isinstance(dof, int) or dof < 1:
            raise ValueError(f"dof must be an integer >= 1, got {dof!r}")
        zero = [0.0] * (2 * dof)
        return cls(
            Q_hh=_paper_q(dof),
            Q_hr=zero,
            Q_rh=zero,
            Q_rr=_paper_q(dof),
            R_h=[_R] * dof,
            R_r=[_R] * dof,
            alpha=alpha,
        )

    def combined(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The shared-cost weights of eq. 6-8.

        Returns:
            ``(Q_h, Q_r, Q_c, R_c)``: the weights of the human and robot references, their
            sum ``Q_c`` (eq. 6), both (2d, 2d), and ``R_c`` (eq. 7), (2d, 2d).
        """
        a = self.alpha
        q_hh, q_hr, q_rh, q_rr = (
            np.asarray(q) for q in (self.Q_hh, self.Q_hr, self.Q_rh, self.Q_rr)
        )
        q_h = a * q_hh + (1 - a) * q_rh
        q_r = a * q_hr + (1 - a) * q_rr
        q_c = a * (q_hh + q_hr) + (1 - a) * (q_rh + q_rr)  # eq. 6
        r_c = scipy.linalg.block_diag(a * np.asarray(self.R_h), (1 - a) * np.asarray(self.R_r))
        return q_h, q_r, q_c, r_c  # eq. 7


def solve_lqr(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous infinite-horizon LQR: the stabilising Riccati solution and its gain.

    Args:
        A: (n, n) state matrix.
        B: (n, m) input matrix.
        Q: (n, n) state weight, symmetric PSD.
        R: (m, m) input weight, symmetric PD.

    Returns:
        ``(K, P, eig)``: gain (m, n) with ``u = -K z``, P (n, n) solving
        ``A^T P + P A - P B R^-1 B^T P + Q = 0``, closed-loop eigenvalues of ``A - B K`` (n,).

    Raises:
        ValueError: The Riccati equation has no stabilising solution (e.g. an unweighted,
            undamped mode), with the offending eigenvalues.
    """
    try:
        P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(
            f"the Riccati equation has no stabilising solution for these weights ({exc}); "
            "every undamped mode of the impedance (the positions when K = 0) needs a positive "
            "state weight"
        ) from exc
    K = np.linalg.solve(R, B.T @ P)
    eig = np.linalg.eigvals(A - B @ K)
    if not np.all(np.isfinite(P)) or not np.max(eig.real) < -1e-9:
        raise ValueError(
            "the Riccati solution is not stabilising: closed-loop eigenvalues "
            f"{np.round(eig, 9).tolist()} must all have negative real part; give every "
            "undamped mode (the positions when K = 0) a positive state weight"
        )
    return K, 0.5 * (P + P.T), eig


class CGTController(Controller):
    """LQ-CGT assistance (eq. 11): ``u_r`` is the robot's slice of ``-K_gt (z - z_ref)``.

    Attributes:
        config: The weights.
        Q_h, Q_r: (2d, 2d) weights of the human and robot references in the shared cost.
        Q_c: (2d, 2d) shared state weight (eq. 6).
        R_c: (2d, 2d) shared input weight (eq. 7).
        P: (2d, 2d) stabilising solution of the Riccati equation.
        K_gt: (2d, 2d) gain on ``z - z_ref`` for ``u = [u_h, u_r]`` (eq. 11).
        K_r: (d, 2d) its robot rows, the gain actually applied.
        W_h, W_r: (2d, 2d) ``Q_c^-1 Q_h`` and ``Q_c^-1 Q_r``, so ``z_ref = W_h z_h + W_r z_r``.
        closed_loop_eigenvalues: (2d,) eigenvalues of ``A - B K_gt`` (all in the left half).
    """

    name = "cgt"
    uses_human_reference = True

    def __init__(self, robot: ImpedanceRobot, config: CGTConfig | None = None) -> None:
        """Solve the game for ``robot``.

        Args:
            robot: Impedance model (eq. 2) the controller assists.
            config: Weights; None for :meth:`CGTConfig.paper` at the robot's dof.

        Raises:
            ValueError: The config's size does not match the robot, ``Q_c`` is singular (eq. 8
                needs its inverse), or the Riccati equation has no stabilising solution.
        """
        cfg = CGTConfig.paper(robot.dof) if config is None else config
        if cfg.dof != robot.dof:
            raise ValueError(
                f"CGTConfig is for {cfg.dof} DoF (R_h is {cfg.dof}x{cfg.dof}), the robot has "
                f"{robot.dof}"
            )
        self.robot = robot
        self.config = cfg
        self.Q_h, self.Q_r, self.Q_c, self.R_c = cfg.combined()
        eig_qc = np.linalg.eigvalsh(self.Q_c)
        if not eig_qc.min() > 1e-12 * max(1.0, float(eig_qc.max())):
            raise ValueError(
                "Q_c = alpha (Q_hh + Q_hr) + (1 - alpha) (Q_rh + Q_rr) (eq. 6) must be positive "
                f"definite, so that z_ref (eq. 8) exists; its eigenvalues are {eig_qc.tolist()}"
            )
        self.K_gt, self.P, self.closed_loop_eigenvalues = solve_lqr(
            robot.A, robot.B, self.Q_c, self.R_c
        )
        d = robot.dof
        self.K_r = self.K_gt[d:, :].copy()
        self.W_h = np.linalg.solve(self.Q_c, self.Q_h)  # eq. 8
        self.W_r = np.linalg.solve(self.Q_c, self.Q_r)
        # u_r = K_r (W_h z_h + W_r z_r - z): three (2d, d) maps applied to row batches.
        self._Gh = np.ascontiguousarray((self.K_r @ self.W_h).T)
        self._Gr = np.ascontiguousarray((self.K_r @ self.W_r).T)
        self._Kz = np.ascontiguousarray(self.K_r.T)

    def shared_reference(self, z_ref_h: np.ndarray, z_ref_r: np.ndarray) -> np.ndarray:
        """Eq. 8: ``z_ref = Q_c^-1 (Q_h z_ref,h + Q_r z_ref,r)`` for (B, 2d) references."""
        return z_ref_h @ self.W_h.T + z_ref_r @ self.W_r.T

    def effort_full(self, z: np.ndarray, z_ref: np.ndarray) -> np.ndarray:
        """Eq. 11: the whole game input ``u = [u_h, u_r] = -K_gt (z - z_ref)``, shape (B, 2d)."""
        return (z_ref - z) @ self.K_gt.T

    def _effort(self, z: np.ndarray, ref: PointInput) -> np.ndarray:
        """Robot slice of eq. 11 with ``z_ref`` from eq. 8.

        The robot reference is ``z_ref,r = [x_ref_r, xd_ref_r]``, the human one
        ``z_ref,h = [x_ref_h, xd_ref_h]`` with a zero velocity when ``xd_ref_h`` is None.
        Shapes: ``z`` (B, 2d), the references (B, d); returns (B, d) forces (N).
        """
        d = self.robot.dof
        b = ref.check(z, d)
        g_h, g_r = self._Gh, self._Gr
        u = ref.x_ref_h @ g_h[:d] + ref.x_ref_r @ g_r[:d] + ref.xd_ref_r @ g_r[d:] - z @ self._Kz
        if ref.xd_ref_h is not None:
            check_batch(ref.xd_ref_h, "xd_ref_h", (b, d))
            u = u + ref.xd_ref_h @ g_h[d:]
        return u
