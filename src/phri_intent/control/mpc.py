"""Cooperative LQ model-predictive control over the whole forecast (beyond the paper, issue 14).

The paper's CGT (eq. 4-11) feeds ONE point of the forecast (the 20th) to an infinite-horizon
game. This controller optimises the same shared cost (eq. 5, weights eq. 6-7, shared
reference eq. 8) over a finite horizon of N steps of the impedance model (eq. 2) discretised
at the control period by the robot's exact zero-order hold (:class:`ImpedanceRobot`):

    z_{k+1} = Ad z_k + Bd u_k,        u_k = [u_h,k, u_r,k]                       (eq. 2, ZOH)
    J = sum_{k=1..N-1} dt (z_k - z_ref,k)^T Q_c (z_k - z_ref,k)
        + (z_N - z_ref,N)^T Q_f (z_N - z_ref,N) + sum_{k=0..N-1} dt u_k^T R_c u_k    (eq. 5)

with ``z_ref,k = W_h z_h,k + W_r z_r,k`` (eq. 8): ``z_h,k`` is the k-th point of the forecast
of the person's motion (positions and their central-difference velocities), ``z_r,k`` the
nominal path at the same time. ``Q_f`` is ``dt Q_c`` (``terminal="stage"``) or the solution
of the discrete Riccati equation of the same game (``terminal="dare"``, the default), which
prices the tail beyond the horizon as the infinite-horizon game does: with a constant
reference the first-step gain is then exactly the discretised CGT gain for any N.

Only the robot's slice of the first input, ``u_r,0``, is applied (as the CGT applies only the
robot's slice of eq. 11); the plan is recomputed every period (receding horizon).

Unconstrained, the optimum is linear in the state and the references, so the gains are
computed once per alpha at construction and a step is five matrix-vector products, batched
over episodes. With constraints (robot force limit, speed limit, workspace box) each step
solves a sparse QP with OSQP (imported lazily), warm-started from the last plan, shifted.

Human force in the first period. ``human_force="game"`` (default) lets the game choose the
human's input at every step, as eq. 10 does. ``human_force="measured"`` fixes the first
period's human input to the force the sensor measures now (the simulator, like the robot,
holds that force over the period): the next state is then exactly predicted, so speed and
workspace limits on it hold on the real loop whenever the force limit allows. The state
bounds are then imposed on the states the robot's plan reaches if the measured force
persists over the horizon (a game human who brakes later must not relax them); the cost
keeps the game's free human inputs.

Bad input in the loop gets a counted fallback, never a silent one (:attr:`MPCController.stats`):
a forecast with NaN -> the CGT with the nominal reference (the paper's behaviour without a
forecast), clipped to the force limit; a QP that fails or runs over its time budget -> the
last feasible plan shifted by one step, or the CGT fallback once that plan is used up.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg

from phri_intent.control.base import Controller, check_batch, check_state
from phri_intent.control.cgt import CGTConfig, CGTController
from phri_intent.robot import ImpedanceRobot

#: Accepted values of :attr:`MPCConfig.terminal` and :attr:`MPCConfig.human_force`.
TERMINALS: tuple[str, ...] = ("dare", "stage")
HUMAN_FORCE: tuple[str, ...] = ("game", "measured")

#: Relative slack with which a bound counts as active in a solved plan.
_ACTIVE_TOL = 1e-3

Limit = float | Sequence[float] | None


class MPCConfigError(ValueError):
    """A configuration of the MPC that cannot run (bad value, infeasible constraints, budget)."""


class MPCInputError(ValueError):
    """Bad input to one step (NaN forecast, too short a forecast), raised in strict mode."""


def _limit(value: Limit, name: str) -> tuple[float, ...] | None:
    if value is None:
        return None
    arr = np.atleast_1d(np.asarray(value, dtype=np.float64))
    if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)) or not np.all(arr > 0):
        raise MPCConfigError(
            f"MPCConfig.{name} must be a positive finite number or one per axis, got {value!r}"
        )
    return tuple(float(v) for v in arr)


@dataclass(frozen=True, eq=False)
class MPCConfig:
    """The cooperative MPC: game weights, horizon, constraints and QP settings.

    Attributes:
        game: Weights of the two players and alpha (eq. 4-7), as for the CGT; None for
            :meth:`CGTConfig.paper` at the robot's dof (alpha 0.8).
        horizon: N, steps optimised (>= 1); the forecast handed in must be at least as long.
        terminal: ``dare`` (tail priced by the discrete Riccati solution) or ``stage``.
        human_force: ``game`` or ``measured`` (see the module docstring).
        force_limit: Bound on each axis of the robot effort, ``|u_r| <= f`` (N); a number or
            one per axis; None: none.
        speed_limit: Bound on each axis of the tip velocity, ``|xd| <= v`` (m/s); None: none.
        workspace_lo: Lower corner of the workspace box (m), one per axis; None: no box.
        workspace_hi: Upper corner (m), one per axis; both or neither.
        qp_time_budget_s: Wall-time budget of one QP solve (s); a solve over it is a failure
            (fallback in the loop; an error when the probe at construction exceeds it).
        qp_eps: OSQP's absolute and relative tolerance (on the scaled problem: N for the
            force rows, unit-normed rows for the state bounds).
        qp_max_iter: OSQP's iteration limit.
        qp_polish: Let OSQP polish its solution (one extra reduced KKT solve per step: the
            active bounds then hold to ~1e-9, not to ``qp_eps``; OSQP then prints a line
            when no bound is active).
        qp_check_every: OSQP checks its termination every this many iterations.
        state_every: The speed and workspace bounds are imposed at plan step 1 (the next
            state, the one the loop reaches) and at every step that is a multiple of this
            (1: all N steps). A stride above 1 leaves the plan's states between the knots
            free, a relaxation of the plan only (the applied step is always bounded), and
            makes the QP far smaller (2 DoF, N = 50, stride 5: 44 state rows, not 200).
    """

    game: CGTConfig | None = None
    horizon: int = 50
    terminal: str = "dare"
    human_force: str = "game"
    force_limit: Limit = None
    speed_limit: Limit = None
    workspace_lo: Sequence[float] | None = None
    workspace_hi: Sequence[float] | None = None
    qp_time_budget_s: float = 2e-3
    qp_eps: float = 1e-4
    qp_max_iter: int = 4000
    qp_polish: bool = False
    qp_check_every: int = 5
    state_every: int = 1
    _box: tuple[tuple[float, ...], tuple[float, ...]] | None = field(
        default=None, init=False, repr=False
    )

    def __post_init__(self) -> None:
        if self.game is not None and not isinstance(self.game, CGTConfig):
            raise MPCConfigError(
                f"MPCConfig.game must be a CGTConfig or None, got {type(self.game).__name__}"
            )
        h = self.horizon
        if isinstance(h, bool) or not isinstance(h, int | np.integer) or h < 1:
            raise MPCConfigError(f"MPCConfig.horizon must be an integer >= 1, got {h!r}")
        object.__setattr__(self, "horizon", int(h))
        if self.terminal not in TERMINALS:
            raise MPCConfigError(
                f"MPCConfig.terminal must be one of {', '.join(TERMINALS)}, got {self.terminal!r}"
            )
        if self.human_force not in HUMAN_FORCE:
            raise MPCConfigError(
                f"MPCConfig.human_force must be one of {', '.join(HUMAN_FORCE)}, got "
                f"{self.human_force!r}"
            )
        object.__setattr__(self, "force_limit", _limit(self.force_limit, "force_limit"))
        object.__setattr__(self, "speed_limit", _limit(self.speed_limit, "speed_limit"))
        lo, hi = self.workspace_lo, self.workspace_hi
        if (lo is None) != (hi is None):
            raise MPCConfigError(
                "MPCConfig.workspace_lo and workspace_hi must be given together, got "
                f"lo={lo!r}, hi={hi!r}"
            )
        if lo is not None and hi is not None:
            a, b = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
            if a.ndim != 1 or a.shape != b.shape or a.size == 0:
                raise MPCConfigError(
                    f"MPCConfig.workspace_lo/hi must be two vectors of one length, got {lo!r}, "
                    f"{hi!r}"
                )
            if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and np.all(a < b)):
                raise MPCConfigError(
                    "MPCConfig workspace box is infeasible: need finite workspace_lo < "
                    f"workspace_hi on every axis, got lo={a.tolist()}, hi={b.tolist()}"
                )
            object.__setattr__(self, "workspace_lo", tuple(a.tolist()))
            object.__setattr__(self, "workspace_hi", tuple(b.tolist()))
            object.__setattr__(self, "_box", (tuple(a.tolist()), tuple(b.tolist())))
        t = self.qp_time_budget_s
        if isinstance(t, bool) or not isinstance(t, int | float) or not (np.isfinite(t) and t > 0):
            raise MPCConfigError(f"MPCConfig.qp_time_budget_s must be a positive number, got {t!r}")
        if not (isinstance(self.qp_eps, int | float) and 0 < self.qp_eps < 1):
            raise MPCConfigError(f"MPCConfig.qp_eps must be in (0, 1), got {self.qp_eps!r}")
        mi = self.qp_max_iter
        if isinstance(mi, bool) or not isinstance(mi, int) or mi < 1:
            raise MPCConfigError(f"MPCConfig.qp_max_iter must be an integer >= 1, got {mi!r}")
        if not isinstance(self.qp_polish, bool):
            raise MPCConfigError(f"MPCConfig.qp_polish must be a bool, got {self.qp_polish!r}")
        ce = self.qp_check_every
        if isinstance(ce, bool) or not isinstance(ce, int) or ce < 1:
            raise MPCConfigError(f"MPCConfig.qp_check_every must be an integer >= 1, got {ce!r}")
        se = self.state_every
        if isinstance(se, bool) or not isinstance(se, int) or not 1 <= se <= h:
            raise MPCConfigError(
                f"MPCConfig.state_every must be an integer in [1, horizon={h}], got {se!r}"
            )

    @property
    def constrained(self) -> bool:
        """Whether any constraint is configured (then each step solves a QP)."""
        return self.force_limit is not None or self.speed_limit is not None or self._box is not None

    @property
    def alpha(self) -> float:
        """The assistance level of the game (the paper's 0.8 when ``game`` is None)."""
        return 0.8 if self.game is None else self.game.alpha

    def with_alpha(self, alpha: float) -> MPCConfig:
        """The same MPC with the game's alpha replaced (validated by :class:`CGTConfig`)."""
        from dataclasses import replace

        game = self.game
        if game is None:
            raise MPCConfigError("MPCConfig.with_alpha needs an explicit game config (dof)")
        return replace(self, game=replace(game, alpha=alpha))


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


def _robot_limits(cfg: MPCConfig, d: int) -> dict[str, np.ndarray | None]:
    def expand(v: tuple[float, ...] | None, name: str) -> np.ndarray | None:
        if v is None:
            return None
        if len(v) not in (1, d):
            raise MPCConfigError(f"MPCConfig.{name} has {len(v)} values; the robot has {d} DoF")
        return np.broadcast_to(np.asarray(v, dtype=np.float64), (d,)).copy()

    box = cfg._box
    return {
        "force": expand(cfg.force_limit, "force_limit"),  # type: ignore[arg-type]
        "speed": expand(cfg.speed_limit, "speed_limit"),  # type: ignore[arg-type]
        "lo": None if box is None else expand(box[0], "workspace_lo"),
        "hi": None if box is None else expand(box[1], "workspace_hi"),
    }


class _QP:
    """The constrained step as a condensed OSQP problem, one solver per episode.

    The states are eliminated (``Z = S_z z_0 + S_u U``, ``U = [u_0 .. u_{N-1}]``, each
    ``[u_h, u_r]``). The inputs that no bound touches enter only the (convex) cost, so they
    are eliminated too, exactly, by their Schur complement: with ``human_force="measured"``
    that is every human input (the first is the measured force, a constant; the state bounds
    are held against that force persisting), so OSQP sees only the robot's ``N d`` inputs
    (2 DoF, N = 50: 100 variables, 300 bound rows with all three constraints). With
    ``human_force="game"`` the state bounds involve the human's inputs and all ``2 N d`` stay.
    (The sparse form with the states as variables converges far more slowly under ADMM here:
    the dynamics rows mix 1e-6 and 1 coefficients.)
    """

    def __init__(self, robot: ImpedanceRobot, cfg: MPCConfig, game: CGTConfig) -> None:
        import osqp  # lazy: only constrained MPCs need it
        import scipy.sparse as sp

        self._osqp = osqp
        d = robot.dof
        n = 2 * d
        nn = cfg.horizon
        self.d, self.n, self.N = d, n, nn
        dg = discrete_game(robot, game)
        self.W_h, self.W_r = dg["W_h"], dg["W_r"]
        qf = dg["P"] if cfg.terminal == "dare" else dg["Qd"]
        qbar = scipy.linalg.block_diag(*([dg["Qd"]] * (nn - 1) + [qf]))
        rbar = scipy.linalg.block_diag(*([dg["Rd"]] * nn))
        self.S_z, self.S_u = condensed(robot, nn)
        # The cost is scaled so that the input weights are of order one (the solution does
        # not change): with dt R_c ~ 1e-7, OSQP's residual tests would stop far from it.
        self.cost_scale = 1.0 / float(np.max(np.diag(dg["Rd"])))
        h = 2.0 * (self.S_u.T @ qbar @ self.S_u + rbar) * self.cost_scale
        h = 0.5 * (h + h.T)
        f = 2.0 * self.cost_scale * (self.S_u.T @ qbar)  # q = f (S_z z0 - Zref), (2Nd, 2Nd)
        nu = nn * n
        self.nu = nu
        self.measured = cfg.human_force == "measured"
        hcols = np.concatenate([np.arange(k * n, k * n + d) for k in range(nn)])
        rcols = hcols + d  # u_r,k sits where xd sits in z
        lim = _robot_limits(cfg, d)
        self.limits = lim
        rows: list[np.ndarray] = []
        lo: list[np.ndarray] = []
        hi: list[np.ndarray] = []
        # (name, row slice, offset map from z0 (rows, 2d) or None, from u_h (rows, d) or None)
        self.bound_rows: list[tuple[str, slice, np.ndarray | None, np.ndarray | None]] = []
        r0 = 0

        def add(
            name: str, pick: np.ndarray, off: np.ndarray | None, low: np.ndarray, high: np.ndarray
        ) -> None:
            nonlocal r0
            off_h = None
            if off is not None and self.measured:
                # State bounds hold against the measured force persisting over the horizon:
                # the game's future human inputs (free in the cost) do not relax them.
                pick = pick.copy()
                off_h = pick[:, hcols].reshape(len(pick), nn, d).sum(axis=1)
                pick[:, hcols] = 0.0
            # Rows scaled to unit norm (bounds and offsets with them): a position moves by
            # ~1e-6 m per N of force, and OSQP then reports feasible problems infeasible.
            scale = 1.0 / np.maximum(np.max(np.abs(pick), axis=1), 1e-300)
            pick = pick * scale[:, None]
            if off is not None:
                off = off * scale[:, None]
            if off_h is not None:
                off_h = off_h * scale[:, None]
            rows.append(pick)
            lo.append(low * scale)
            hi.append(high * scale)
            self.bound_rows.append((name, slice(r0, r0 + pick.shape[0]), off, off_h))
            r0 += pick.shape[0]

        # Plan steps (1-based) that carry the state bounds: the next one, then every stride.
        knots = [k for k in range(1, nn + 1) if k == 1 or k % cfg.state_every == 0]
        self.knots = knots
        pos = np.concatenate([np.arange((k - 1) * n, (k - 1) * n + d) for k in knots])
        vel = pos + d
        nk = len(knots)
        if lim["force"] is not None:
            fl = np.tile(lim["force"], nn)
            add("force", np.eye(nu)[rcols], None, -fl, fl)
        if lim["speed"] is not None:
            v = np.tile(lim["speed"], nk)
            add("speed", self.S_u[vel], self.S_z[vel], -v, v)
        if lim["lo"] is not None and lim["hi"] is not None:
            add(
                "workspace",
                self.S_u[pos],
                self.S_z[pos],
                np.tile(lim["lo"], nk),
                np.tile(lim["hi"], nk),
            )
        a_full = np.vstack(rows)
        # Variables: x (bounded, OSQP's), y (free, eliminated), c (fixed: the measured u_h,0).
        if self.measured:
            x_idx, y_idx, c_idx = rcols, hcols[d:], hcols[:d]
        else:
            x_idx, y_idx, c_idx = np.arange(nu), np.arange(0), np.arange(0)
        if np.any(a_full[:, np.concatenate([y_idx, c_idx])]):
            raise AssertionError("a bound row touches an eliminated input")  # pragma: no cover
        self.x_idx, self.y_idx, self.c_idx = x_idx, y_idx, c_idx
        self.step_vars = len(x_idx) // nn  # variables per step, for the shifted warm start
        hxx, hxc = h[np.ix_(x_idx, x_idx)], h[np.ix_(x_idx, c_idx)]
        if y_idx.size:
            hyy, hxy, hyc = (
                h[np.ix_(y_idx, y_idx)],
                h[np.ix_(x_idx, y_idx)],
                h[np.ix_(y_idx, c_idx)],
            )
            hyy_inv_t = np.linalg.solve(hyy, np.hstack([hxy.T, f[y_idx], hyc]))
            ny_x, ny_q = len(x_idx), f.shape[1]
            self._Yx = -hyy_inv_t[:, :ny_x]  # y* = Yx x + Yq (S_z z0 - Zref) + Yc c
            self._Yq = -hyy_inv_t[:, ny_x : ny_x + ny_q]
            self._Yc = -hyy_inv_t[:, ny_x + ny_q :]
            h_red = hxx + hxy @ self._Yx
            self._Fx = f[x_idx] + hxy @ self._Yq  # q_red = Fx (S_z z0 - Zref) + Cx c
            self._Cx = hxc + hxy @ self._Yc
        else:
            h_red, self._Fx, self._Cx = hxx, f[x_idx], hxc
        self.P = sp.csc_matrix(np.triu(0.5 * (h_red + h_red.T)))
        self.A_dense = a_full[:, x_idx]
        self.A = sp.csc_matrix(self.A_dense)
        self.l0 = np.concatenate(lo)
        self.u0 = np.concatenate(hi)
        self.settings = {
            "verbose": False,
            "eps_abs": cfg.qp_eps,
            "eps_rel": cfg.qp_eps,
            "max_iter": cfg.qp_max_iter,
            "time_limit": float(cfg.qp_time_budget_s),
            "polishing": cfg.qp_polish,
            "warm_starting": True,
            "adaptive_rho": True,
            "check_termination": cfg.qp_check_every,
        }
        self.budget = float(cfg.qp_time_budget_s)
        self.solvers: list[Any] = []
        self.last: list[tuple[np.ndarray, np.ndarray] | None] = []

    def ensure(self, batch: int) -> None:
        """One solver per episode, set up once."""
        while len(self.solvers) < batch:
            s = self._osqp.OSQP()
            s.setup(
                self.P,
                np.zeros(self.P.shape[0]),
                self.A,
                self.l0.copy(),
                self.u0.copy(),
                **self.settings,
            )
            self.solvers.append(s)
            self.last.append(None)

    def bounds(self, z0: np.ndarray, u_h: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Row bounds for state ``z0`` (the state rows move with the free response)."""
        lo, hi = self.l0.copy(), self.u0.copy()
        for _, sl, off, off_h in self.bound_rows:
            if off is not None:
                free = off @ z0
                if off_h is not None and u_h is not None:
                    free = free + off_h @ u_h
                lo[sl] -= free
                hi[sl] -= free
        return lo, hi

    def _shifted(self, prev: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """The last primal and dual solution advanced by one period, the last step repeated."""
        x, y = prev
        k = self.step_vars
        xs = np.concatenate([x[k:], x[-k:]])
        ys = y.copy()
        d = self.d
        for _, sl, _, _ in self.bound_rows:
            g = y[sl]  # one group's multipliers, d per step or per knot
            if len(g) == d * self.N:  # d per plan step: shift them with the plan
                ys[sl] = np.concatenate([g[d:], g[-d:]])
        return xs, ys

    def solve(
        self, b: int, z0: np.ndarray, zref: np.ndarray, u_h: np.ndarray | None
    ) -> tuple[np.ndarray | None, dict[str, bool], float]:
        """Solve episode b's QP.

        Args:
            b: Episode index (its solver and its warm start).
            z0: (2d,) current state.
            zref: (N, 2d) shared reference (eq. 8) along the horizon.
            u_h: (d,) measured human force (used with ``human_force="measured"``).

        Returns:
            ``(U, active, seconds)``: all the inputs (N*2d,) (None when not solved within
            budget), which bound groups are active anywhere in the plan, the wall time of the
            set-up and solve.
        """
        t0 = time.perf_counter()
        s = self.solvers[b]
        e0 = self.S_z @ z0 - zref.reshape(-1)
        c = np.zeros(len(self.c_idx)) if u_h is None or not self.measured else u_h
        q = self._Fx @ e0 + self._Cx @ c
        lo, hi = self.bounds(z0, u_h)
        s.update(q=q, l=lo, u=hi)
        prev = self.last[b]
        if prev is not None:
            xs, ys = self._shifted(prev)
            s.warm_start(x=xs, y=ys)
        res = s.solve(raise_error=False)
        self.info = res.info  # the last solve's OSQP info (iterations, status), for profiling
        ok = res.info.status_val == self._osqp.SolverStatus.OSQP_SOLVED
        x = None if res.x is None else np.asarray(res.x)
        ok = ok and x is not None and bool(np.all(np.isfinite(x)))
        if not ok or x is None:
            return None, {}, time.perf_counter() - t0
        self.last[b] = (x.copy(), np.asarray(res.y).copy())
        u = np.empty(self.nu)
        u[self.x_idx] = x
        u[self.c_idx] = c
        if self.y_idx.size:
            u[self.y_idx] = self._Yx @ x + self._Yq @ e0 + self._Yc @ c
        ax = self.A_dense @ x
        active = {}
        for name, sl, _, _ in self.bound_rows:
            span = np.maximum(np.abs(hi[sl]), np.abs(lo[sl]))
            tol = _ACTIVE_TOL * np.maximum(span, 1e-9)
            active[name] = bool(np.any(ax[sl] >= hi[sl] - tol) or np.any(ax[sl] <= lo[sl] + tol))
        wall = time.perf_counter() - t0
        if wall > self.budget:
            return None, {}, wall
        return u, active, wall


def _trajectory(a: np.ndarray, name: str, b: int, n: int, d: int) -> np.ndarray:
    """Check a (B, >= N, d) trajectory and return its first N steps."""
    shape = np.shape(a)
    if len(shape) != 3 or shape[0] != b or shape[2] != d:
        raise ValueError(f"{name} must have shape ({b}, N >= {n}, {d}), got {shape}")
    if shape[1] < n:
        raise MPCInputError(
            f"{name} covers {shape[1]} steps, shorter than the MPC horizon {n}; lower "
            "MPCConfig.horizon or forecast further"
        )
    return np.asarray(a)[:, :n]


class MPCController(Controller):
    """Cooperative LQ-MPC over the forecast (see the module docstring).

    Attributes:
        config: The MPC configuration (its ``game`` resolved to the robot's dof).
        gains: The unconstrained first-step gains at ``config.alpha``.
        fallback: The CGT (same game, continuous) used with the nominal reference on bad input.
        stats: Counters since construction or :meth:`reset`: ``steps`` (episode-steps),
            ``fallback_nan`` (NaN forecasts), ``fallback_qp_shift`` (failed QPs served by the
            last plan shifted), ``fallback_qp_cgt`` (failed QPs served by the CGT),
            ``active_force``, ``active_speed``, ``active_workspace`` (episode-steps whose plan
            touches that bound), ``active_first_force`` (the applied effort is at its limit),
            ``qp_solves``, ``qp_max_s`` (longest solve).
    """

    name = "mpc"
    uses_human_reference = True

    def __init__(self, robot: ImpedanceRobot, config: MPCConfig | None = None) -> None:
        """Precompute the gains (and set up the QP when constraints are configured).

        Args:
            robot: Impedance model (eq. 2); K may be non-zero (then x = 0 is its spring's rest).
            config: The MPC; None for the paper's game weights, N = 50, no constraints.

        Raises:
            MPCConfigError: The config does not fit the robot, the constraints are infeasible
                at rest, or the probe QP exceeds its time budget.
        """
        cfg = MPCConfig() if config is None else config
        d = robot.dof
        game = CGTConfig.paper(d) if cfg.game is None else cfg.game
        if game.dof != d:
            raise MPCConfigError(f"MPCConfig.game is for {game.dof} DoF, the robot has {d}")
        if cfg.game is None:
            from dataclasses import replace

            cfg = replace(cfg, game=game)
        self.robot = robot
        self.config = cfg
        self.reference_horizon = cfg.horizon
        self.fallback = CGTController(robot, game)
        self.gains = mpc_gains(robot, game, cfg.horizon, cfg.terminal, cfg.human_force)
        dg = discrete_game(robot, game)
        self._K_d_r = dg["K"][d:].copy()  # (d, 2d) robot rows of the discretised CGT gain
        self._W_h, self._W_r = dg["W_h"], dg["W_r"]
        self.limits = _robot_limits(cfg, d)
        self._qp: _QP | None = _QP(robot, cfg, game) if cfg.constrained else None
        self.reset()
        if self._qp is not None:
            self._probe()

    def reset(self) -> None:
        """Zero the counters and forget the last plans (a new batch of episodes)."""
        self.stats: dict[str, float] = {
            k: 0
            for k in (
                "steps",
                "fallback_nan",
                "fallback_qp_shift",
                "fallback_qp_cgt",
                "active_force",
                "active_speed",
                "active_workspace",
                "active_first_force",
                "qp_solves",
                "qp_max_s",
            )
        }
        self._plans: list[tuple[np.ndarray, int] | None] = []
        if self._qp is not None:
            self._qp.solvers.clear()
            self._qp.last.clear()

    def _probe(self) -> None:
        """Solve a representative step at construction: infeasible or too slow -> error."""
        assert self._qp is not None
        d, n = self.dof, self.config.horizon
        lo, hi = self.limits["lo"], self.limits["hi"]
        x0 = np.zeros(d) if lo is None or hi is None else 0.5 * (lo + hi)
        step = 0.05 if lo is None or hi is None else 0.25 * float(np.min(hi - lo))
        z0 = np.concatenate([x0, np.zeros(d)])
        x_h = np.broadcast_to(x0 + step, (n, d))
        zeros = np.zeros((n, d))
        zref = (
            np.hstack([x_h, zeros]) @ self._qp.W_h.T
            + np.hstack([np.broadcast_to(x0, (n, d)), zeros]) @ self._qp.W_r.T
        )
        self._qp.ensure(1)
        best = np.inf
        sol = None
        for _ in range(3):  # best of three: the first solve pays for caches
            self._qp.last[0] = None
            sol, _, wall = self._qp.solve(0, z0, zref, np.zeros(d))
            best = min(best, wall)
            if sol is not None:
                break
        status = (
            self._qp.solvers[0].solve(raise_error=False).info.status if sol is None else "solved"
        )
        self.reset()
        if sol is None:
            raise MPCConfigError(
                f"the constrained MPC's probe QP did not solve within its time budget "
                f"(MPCConfig.qp_time_budget_s = {self.config.qp_time_budget_s} s; best "
                f"{best * 1e3:.3f} ms, OSQP status {status!r}); the constraints may be "
                "infeasible, or raise the budget"
            )

    def effort(
        self,
        z: np.ndarray,
        x_ref_r: np.ndarray,
        xd_ref_r: np.ndarray,
        x_ref_h: np.ndarray,
        xd_ref_h: np.ndarray | None = None,
    ) -> np.ndarray:
        """The point interface: the MPC's infinite-horizon limit for a held reference.

        With a reference held constant (velocity zero) this is exactly the first step of the
        MPC with ``terminal="dare"`` at any N, and the limit for large N otherwise: the
        discretised CGT, ``u_r = K_d,r (z_ref - z)`` with ``z_ref`` of eq. 8 and ``K_d`` the
        discrete Riccati gain (:func:`discrete_game`), clipped to the force limit. A moving
        point is read as a state reference ``[x, xd]``, as the CGT reads it.

        Shapes: ``z`` (B, 2d), the references (B, d); returns (B, d) forces (N).
        """
        d = self.dof
        b = check_state(z, d)
        for name, a in (("x_ref_r", x_ref_r), ("xd_ref_r", xd_ref_r), ("x_ref_h", x_ref_h)):
            check_batch(a, name, (b, d))
        vh = np.zeros((b, d)) if xd_ref_h is None else xd_ref_h
        check_batch(vh, "xd_ref_h", (b, d))
        z_ref = (
            np.hstack([x_ref_h, vh]) @ self._W_h.T + np.hstack([x_ref_r, xd_ref_r]) @ self._W_r.T
        )
        return self._clip((z_ref - z) @ self._K_d_r.T)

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
        strict: bool = False,
    ) -> np.ndarray:
        """``u_r,0`` over references along the horizon (steps T+1..T+N).

        Args:
            z: (B, 2d) state now (m, m/s).
            x_ref_r_traj: (B, >= N, d) nominal positions ahead (m).
            xd_ref_r_traj: (B, >= N, d) their velocities (m/s).
            x_ref_h_traj: (B, >= N, d) forecast of the person's positions (m).
            xd_ref_h_traj: (B, >= N, d) its velocities (m/s).
            u_h: (B, d) measured human force now (N); needed with ``human_force="measured"``.
            x_ref_r_now: Nominal reference at T (B, d); the MPC does not read it.
            xd_ref_r_now: Its velocity; not read.
            strict: Raise :class:`MPCInputError` on a NaN forecast instead of falling back.

        Returns:
            (B, d) robot effort (N).

        Raises:
            MPCInputError: A trajectory shorter than the horizon, a NaN forecast with
                ``strict``, or no ``u_h`` with ``human_force="measured"``.
        """
        d, n = self.dof, self.config.horizon
        b = check_state(z, d)
        xr = _trajectory(x_ref_r_traj, "x_ref_r_traj", b, n, d)
        vr = _trajectory(xd_ref_r_traj, "xd_ref_r_traj", b, n, d)
        xh = _trajectory(x_ref_h_traj, "x_ref_h_traj", b, n, d)
        vh = _trajectory(xd_ref_h_traj, "xd_ref_h_traj", b, n, d)
        measured = self.config.human_force == "measured"
        if measured:
            if u_h is None:
                raise MPCInputError("human_force='measured' needs the measured force u_h (B, d)")
            check_batch(u_h, "u_h", (b, d))
        bad = ~(np.isfinite(xh).all(axis=(1, 2)) & np.isfinite(vh).all(axis=(1, 2)))
        if strict and bad.any():
            raise MPCInputError(
                f"x_ref_h_traj / xd_ref_h_traj hold NaN or inf for episodes "
                f"{np.flatnonzero(bad).tolist()}"
            )
        if bad.any():
            xh = np.where(bad[:, None, None], xr, xh)
            vh = np.where(bad[:, None, None], vr, vh)
        self.stats["steps"] += b
        self.stats["fallback_nan"] += int(bad.sum())
        if self._qp is None:
            u = apply_gains(
                self.gains,
                z,
                xh.reshape(b, n * d),
                vh.reshape(b, n * d),
                xr.reshape(b, n * d),
                vr.reshape(b, n * d),
                u_h if measured else None,
            )
        else:
            u = self._constrained(z, xh, vh, xr, vr, u_h)
        if bad.any():
            cgt = self.fallback.effort(z, xr[:, 0], vr[:, 0], xr[:, 0], vr[:, 0])
            u = np.where(bad[:, None], self._clip(cgt), u)
        return u

    def _clip(self, u: np.ndarray) -> np.ndarray:
        f = self.limits["force"]
        return u if f is None else np.clip(u, -f, f)

    def _constrained(
        self,
        z: np.ndarray,
        xh: np.ndarray,
        vh: np.ndarray,
        xr: np.ndarray,
        vr: np.ndarray,
        u_h: np.ndarray | None,
    ) -> np.ndarray:
        qp = self._qp
        assert qp is not None
        b, d = z.shape[0], self.dof
        qp.ensure(b)
        while len(self._plans) < b:
            self._plans.append(None)
        zh = np.concatenate([xh, vh], axis=2)  # (B, N, 2d)
        zr = np.concatenate([xr, vr], axis=2)
        zref = zh @ qp.W_h.T + zr @ qp.W_r.T  # eq. 8 along the horizon
        out = np.empty((b, d))
        f = self.limits["force"]
        for e in range(b):
            sol, active, wall = qp.solve(e, z[e], zref[e], None if u_h is None else u_h[e])
            self.stats["qp_solves"] += 1
            self.stats["qp_max_s"] = max(self.stats["qp_max_s"], wall)
            if sol is not None:
                plan = sol.reshape(qp.N, 2 * d)[:, d:]  # (N, d) robot inputs
                if f is not None:
                    plan = np.clip(plan, -f, f)  # OSQP meets the bound to its tolerance only
                self._plans[e] = (plan, 0)
                for k, v in active.items():
                    self.stats[f"active_{k}"] += int(v)
                out[e] = plan[0]
                continue
            last = self._plans[e]
            if last is not None and last[1] + 1 < len(last[0]):
                self._plans[e] = (last[0], last[1] + 1)
                out[e] = last[0][last[1] + 1]  # the last feasible plan, shifted
                self.stats["fallback_qp_shift"] += 1
            else:
                out[e] = self.fallback.effort(
                    z[e : e + 1],
                    xr[e : e + 1, 0],
                    vr[e : e + 1, 0],
                    xr[e : e + 1, 0],
                    vr[e : e + 1, 0],
                )[0]
                self.stats["fallback_qp_cgt"] += 1
        if f is not None:
            # OSQP meets the bound to its tolerance; the applied effort meets it exactly.
            self.stats["active_first_force"] += int(
                np.sum(np.any(np.abs(out) >= f * (1 - 1e-3), axis=1))
            )
            out = np.clip(out, -f, f)
        return out

    def unconstrained_effort(
        self,
        z: np.ndarray,
        x_ref_r_traj: np.ndarray,
        xd_ref_r_traj: np.ndarray,
        x_ref_h_traj: np.ndarray,
        xd_ref_h_traj: np.ndarray,
        u_h: np.ndarray | None = None,
    ) -> np.ndarray:
        """The closed form's ``u_r,0`` (B, d), also for a constrained config (for checks)."""
        d, n = self.dof, self.config.horizon
        b = check_state(z, d)
        flat = [
            _trajectory(a, nm, b, n, d).reshape(b, n * d)
            for a, nm in (
                (x_ref_h_traj, "x_ref_h_traj"),
                (xd_ref_h_traj, "xd_ref_h_traj"),
                (x_ref_r_traj, "x_ref_r_traj"),
                (xd_ref_r_traj, "xd_ref_r_traj"),
            )
        ]
        measured = self.config.human_force == "measured"
        x_h, v_h, x_r, v_r = flat
        return apply_gains(self.gains, z, x_h, v_h, x_r, v_r, u_h if measured else None)
