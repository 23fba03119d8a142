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

from dataclasses import replace

import numpy as np

from phri_intent.control.base import (
    Controller,
    ControllerDiagnostics,
    HorizonInput,
    PointInput,
    check_batch,
    check_state,
    nominal_where_nan,
)
from phri_intent.control.cgt import CGTConfig, CGTController
from phri_intent.control.mpc.config import MPCConfig, MPCConfigError, MPCInputError, robot_limits
from phri_intent.control.mpc.gains import apply_gains, discrete_game, mpc_gains
from phri_intent.control.mpc.qp import CondensedQP
from phri_intent.robot import ImpedanceRobot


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
            cfg = replace(cfg, game=game)
        self.robot = robot
        self.config = cfg
        self.reference_horizon = cfg.horizon
        self.fallback = CGTController(robot, game)
        self.gains = mpc_gains(robot, game, cfg.horizon, cfg.terminal, cfg.human_force)
        dg = discrete_game(robot, game)
        self._K_d_r = dg["K"][d:].copy()  # (d, 2d) robot rows of the discretised CGT gain
        self._W_h, self._W_r = dg["W_h"], dg["W_r"]
        self.limits = robot_limits(cfg, d)
        self._qp: CondensedQP | None = CondensedQP(robot, cfg, game) if cfg.constrained else None
        self.reset()
        if self._qp is not None:
            self._probe()

    def diagnostics(self) -> ControllerDiagnostics:
        """A copy of :attr:`stats`."""
        return ControllerDiagnostics(stats=dict(self.stats))

    def reset(self) -> None:
        """Zero the counters and forget the last plans (a new batch of episodes)."""
        super().reset()  # the effort guard's previous effort and counters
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

    def _effort(self, z: np.ndarray, ref: PointInput) -> np.ndarray:
        """The point interface: the MPC's infinite-horizon limit for a held reference.

        With a reference held constant (velocity zero) this is exactly the first step of the
        MPC with ``terminal="dare"`` at any N, and the limit for large N otherwise: the
        discretised CGT, ``u_r = K_d,r (z_ref - z)`` with ``z_ref`` of eq. 8 and ``K_d`` the
        discrete Riccati gain (:func:`discrete_game`), clipped to the force limit. A moving
        point is read as a state reference ``[x, xd]``, as the CGT reads it.

        Shapes: ``z`` (B, 2d), the references (B, d); returns (B, d) forces (N).
        """
        d = self.dof
        b = ref.check(z, d)
        vh = np.zeros((b, d)) if ref.xd_ref_h is None else ref.xd_ref_h
        check_batch(vh, "xd_ref_h", (b, d))
        z_ref = (
            np.hstack([ref.x_ref_h, vh]) @ self._W_h.T
            + np.hstack([ref.x_ref_r, ref.xd_ref_r]) @ self._W_r.T
        )
        return self._clip((z_ref - z) @ self._K_d_r.T)

    def _effort_trajectory(self, z: np.ndarray, ref: HorizonInput) -> np.ndarray:
        """``u_r,0`` over references along the horizon (steps T+1..T+N).

        The trajectories (:class:`HorizonInput`) are (B, >= N, d); ``u_h`` (B, d), the
        measured human force now (N), is needed with ``human_force="measured"``;
        ``x_ref_r_now`` / ``xd_ref_r_now`` are not read. With ``strict`` a NaN forecast
        raises :class:`MPCInputError` instead of falling back. Returns (B, d) forces (N).

        Raises:
            MPCInputError: A trajectory shorter than the horizon, a NaN forecast with
                ``strict``, or no ``u_h`` with ``human_force="measured"``.
        """
        d, n = self.dof, self.config.horizon
        b = check_state(z, d)
        xr = _trajectory(ref.x_ref_r_traj, "x_ref_r_traj", b, n, d)
        vr = _trajectory(ref.xd_ref_r_traj, "xd_ref_r_traj", b, n, d)
        xh = _trajectory(ref.x_ref_h_traj, "x_ref_h_traj", b, n, d)
        vh = _trajectory(ref.xd_ref_h_traj, "xd_ref_h_traj", b, n, d)
        u_h = ref.u_h
        measured = self.config.human_force == "measured"
        if measured:
            if u_h is None:
                raise MPCInputError("human_force='measured' needs the measured force u_h (B, d)")
            check_batch(u_h, "u_h", (b, d))
        xh, vh, bad = nominal_where_nan(xh, vh, xr, vr, strict=ref.strict, error=MPCInputError)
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

    def unconstrained_effort(self, z: np.ndarray, ref: HorizonInput) -> np.ndarray:
        """The closed form's ``u_r,0`` (B, d), also for a constrained config (for checks)."""
        d, n = self.dof, self.config.horizon
        b = check_state(z, d)
        flat = [
            _trajectory(a, nm, b, n, d).reshape(b, n * d)
            for a, nm in (
                (ref.x_ref_h_traj, "x_ref_h_traj"),
                (ref.xd_ref_h_traj, "xd_ref_h_traj"),
                (ref.x_ref_r_traj, "x_ref_r_traj"),
                (ref.xd_ref_r_traj, "xd_ref_r_traj"),
            )
        ]
        measured = self.config.human_force == "measured"
        x_h, v_h, x_r, v_r = flat
        return apply_gains(self.gains, z, x_h, v_h, x_r, v_r, ref.u_h if measured else None)
