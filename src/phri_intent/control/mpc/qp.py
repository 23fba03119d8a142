"""The constrained cooperative MPC step as a condensed OSQP problem (osqp imported lazily)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.linalg

from phri_intent.control.cgt import CGTConfig
from phri_intent.control.mpc.config import MPCConfig, robot_limits
from phri_intent.control.mpc.gains import condensed, discrete_game
from phri_intent.robot import ImpedanceRobot

#: Relative slack with which a bound counts as active in a solved plan.
_ACTIVE_TOL = 1e-3


class CondensedQP:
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
        lim = robot_limits(cfg, d)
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
