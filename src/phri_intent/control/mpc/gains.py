"""The unconstrained cooperative MPC in closed form: the first robot input as linear gains.

The finite-horizon game of :mod:`phri_intent.control.mpc` (eq. 5 on the ZOH model of eq. 2)
is solved once per alpha by batch least squares over the condensed prediction
``Z = S_z z_0 + S_u U``; a step is then five matrix-vector products (:func:`apply_gains`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from phri_intent.control.cgt import CGTConfig
from phri_intent.robot import ImpedanceRobot


def discrete_game(robot: ImpedanceRobot, game: CGTConfig) -> dict[str, np.ndarray]:
    """The game's weights sampled at the period, and its discrete Riccati solution.

    Returns:
        ``Qd = dt Q_c`` (2d, 2d), ``Rd = dt R_c`` (2d, 2d), ``P`` (2d, 2d) of the discrete
        algebraic Riccati equation on ``(Ad, Bd, Qd, Rd)``, ``K`` (2d, 2d) its gain
        ``(Rd + Bd^T P Bd)^-1 Bd^T P Ad`` (the discretised CGT gain, ``u = -K (z - z_ref)``),
        ``W_h``, ``W_r`` (2d, 2d) of eq. 8.
    """
    _, _, q_c, r_c = game.combined()
    dt = robot.dt
    qd, rd = q_c * dt, r_c * dt
    ad, bd = robot.Ad, robot.Bd
    p = scipy.linalg.solve_discrete_are(ad, bd, qd, rd)
    p = 0.5 * (p + p.T)
    k = np.linalg.solve(rd + bd.T @ p @ bd, bd.T @ p @ ad)
    q_h, q_r, _, _ = game.combined()
    return {
        "Qd": qd,
        "Rd": rd,
        "P": p,
        "K": k,
        "W_h": np.linalg.solve(q_c, q_h),
        "W_r": np.linalg.solve(q_c, q_r),
    }


@dataclass(frozen=True, eq=False)
class MPCGains:
    """The unconstrained MPC's first robot input as a linear map (computed once per alpha).

    ``u_r,0 = sum_k (x_h,k Gx_h[k] + xd_h,k Gv_h[k] + x_r,k Gx_r[k] + xd_r,k Gv_r[k])
    - z Lz^T - u_h,0 Lh^T`` over k = 1..N (row vectors; the last term only with
    ``human_force="measured"``).

    Attributes:
        Lz: (d, 2d) gain on the current state.
        Lh: (d, d) gain on the measured human force (zeros for ``human_force="game"``).
        Gx_h, Gv_h, Gx_r, Gv_r: (N*d, d) gains on the flattened forecast / nominal positions
            and velocities, stacked step by step.
    """

    Lz: np.ndarray
    Lh: np.ndarray
    Gx_h: np.ndarray
    Gv_h: np.ndarray
    Gx_r: np.ndarray
    Gv_r: np.ndarray


def condensed(robot: ImpedanceRobot, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Prediction matrices of the ZOH model: ``Z = S_z z_0 + S_u U``.

    Returns:
        ``S_z`` (N*2d, 2d) with blocks ``Ad^k`` and ``S_u`` (N*2d, N*2d) with blocks
        ``Ad^(k-1-j) Bd`` for j < k (k = 1..N, states stacked, inputs ``[u_h, u_r]`` stacked).
    """
    n = 2 * robot.dof
    ad, bd = robot.Ad, robot.Bd
    s_z = np.zeros((horizon * n, n))
    s_u = np.zeros((horizon * n, horizon * n))
    powers = [np.eye(n)]
    for _ in range(horizon):
        powers.append(powers[-1] @ ad)
    for k in range(1, horizon + 1):
        s_z[(k - 1) * n : k * n] = powers[k]
        for j in range(k):
            s_u[(k - 1) * n : k * n, j * n : (j + 1) * n] = powers[k - 1 - j] @ bd
    return s_z, s_u


#: Gains already solved, keyed by the model, the weights and the horizon (they are pure
#: functions of these; simulations rebuild the same controller many times).
_GAIN_CACHE: dict[tuple[object, ...], MPCGains] = {}


def mpc_gains(
    robot: ImpedanceRobot, game: CGTConfig, horizon: int, terminal: str, human_force: str
) -> MPCGains:
    """Solve the unconstrained finite-horizon game in closed form (batch least squares).

    Results are cached (up to 256 entries) on the robot's discrete model, the weights and the
    options.

    Args:
        robot: Impedance model (eq. 2).
        game: Weights and alpha.
        horizon: N.
        terminal: ``dare`` or ``stage``.
        human_force: ``game`` or ``measured``.

    Returns:
        The gains of the first robot input.
    """
    key = (
        robot.Ad.tobytes(),
        robot.Bd.tobytes(),
        robot.dt,
        *(np.asarray(getattr(game, f)).tobytes() for f in ("Q_hh", "Q_hr", "Q_rh", "Q_rr")),
        np.asarray(game.R_h).tobytes(),
        np.asarray(game.R_r).tobytes(),
        game.alpha,
        horizon,
        terminal,
        human_force,
    )
    hit = _GAIN_CACHE.get(key)
    if hit is not None:
        return hit
    if len(_GAIN_CACHE) >= 256:
        _GAIN_CACHE.clear()
    out = _solve_gains(robot, game, horizon, terminal, human_force)
    for a in (out.Lz, out.Lh, out.Gx_h, out.Gv_h, out.Gx_r, out.Gv_r):
        a.setflags(write=False)
    _GAIN_CACHE[key] = out
    return out


def _solve_gains(
    robot: ImpedanceRobot, game: CGTConfig, horizon: int, terminal: str, human_force: str
) -> MPCGains:
    d = robot.dof
    n = 2 * d
    dg = discrete_game(robot, game)
    s_z, s_u = condensed(robot, horizon)
    qf = dg["P"] if terminal == "dare" else dg["Qd"]
    qbar = scipy.linalg.block_diag(*([dg["Qd"]] * (horizon - 1) + [qf]))
    rbar = scipy.linalg.block_diag(*([dg["Rd"]] * horizon))
    free = np.ones(horizon * n, dtype=bool)
    if human_force == "measured":
        free[:d] = False  # u_h,0 is the measured force, not a decision
    s_f = s_u[:, free]
    h = s_f.T @ qbar @ s_f + rbar[np.ix_(free, free)]
    lin = np.linalg.solve(0.5 * (h + h.T), s_f.T @ qbar)  # (n_free, N*2d)
    first = np.flatnonzero(free)
    # Rows of u_r,0 (indices d..2d-1 of U) inside the free vector.
    rows = [int(np.flatnonzero(first == i)[0]) for i in range(d, 2 * d)]
    l_r0 = lin[rows]  # (d, N*2d): u_r0 = l_r0 (Zref - S_z z0 - S_fixed u_fixed)
    lz = l_r0 @ s_z
    lh = l_r0 @ s_u[:, :d] if human_force == "measured" else np.zeros((d, d))
    blocks = l_r0.reshape(d, horizon, n)  # (d, N, 2d), Zref_k = W_h z_h,k + W_r z_r,k
    gh = np.einsum("dkn,nm->kmd", blocks, dg["W_h"])  # (N, 2d, d)
    gr = np.einsum("dkn,nm->kmd", blocks, dg["W_r"])
    return MPCGains(
        Lz=lz,
        Lh=lh,
        Gx_h=np.ascontiguousarray(gh[:, :d].reshape(horizon * d, d)),
        Gv_h=np.ascontiguousarray(gh[:, d:].reshape(horizon * d, d)),
        Gx_r=np.ascontiguousarray(gr[:, :d].reshape(horizon * d, d)),
        Gv_r=np.ascontiguousarray(gr[:, d:].reshape(horizon * d, d)),
    )


def apply_gains(
    g: MPCGains,
    z: np.ndarray,
    x_h: np.ndarray,
    v_h: np.ndarray,
    x_r: np.ndarray,
    v_r: np.ndarray,
    u_h: np.ndarray | None,
) -> np.ndarray:
    """``u_r,0`` (B, d) from gains and flattened (B, N*d) trajectories (see :class:`MPCGains`)."""
    u = x_h @ g.Gx_h + v_h @ g.Gv_h + x_r @ g.Gx_r + v_r @ g.Gv_r - z @ g.Lz.T
    if u_h is not None:
        u = u - u_h @ g.Lh.T
    return u
