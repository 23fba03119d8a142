"""Online assistance level: alpha (eq. 5) set per step by a policy, bounded and bumpless.

The paper fixes alpha = 0.8; its conclusion names an alpha that changes online as the next
step. The authors' own arbitration (``alpha = 0.05 + 2 |v|`` above 0.05 m/s, 1 below) jumps
from 1 to about 0.15 as the person starts to move, and so does the robot's force. Here:

* a **policy** gives a target alpha per episode from what the controller sees:
  ``fixed`` (the nominal alpha), ``force`` (more assistance as the person pushes harder: the
  smoothed norm of the measured force between ``force_low_n`` and ``force_high_n`` maps
  alpha from ``alpha`` to ``alpha_max``), ``confidence`` (more assistance when the predictor
  has been right: the smoothed distance between the position forecast ``error_lag`` steps
  ago and what it is checked against, between ``error_low_m`` and ``error_high_m``, maps
  alpha from ``alpha_max`` down to ``alpha_min``). It is checked against the position then
  reached (``error_reference="position"``, the default) or against the person's intention
  then, as their force tells it (``"intention"``: ``x + u_h / K_h``, eq. 12 inverted,
  :mod:`phri_intent.predict.intention`). The tip follows a trusted forecast, so at a high
  alpha a wrong forecast comes true for the position and the position check keeps trusting
  it; the person pushes back against it, so the intention check does not (issue 26);
* the target is **bounded** to ``[alpha_min, alpha_max]`` (inside (0, 1)) and
  **rate-limited** to ``rate_per_s``;
* the step is **bumpless**: the gains of the controller are precomputed on a grid of alphas
  and interpolated linearly (:class:`GainSchedule`), and a change of alpha is shortened
  (bisection on the fraction of the step taken) until the change it alone makes in the
  robot's force,

      || u_r(alpha_k; z_k, refs_k) - u_r(alpha_{k-1}; z_k, refs_k) ||_2 <= max_force_step_n,

  holds (the documented bound, N per period). A zero step always meets it, so the bound
  holds at every step; :attr:`ArbitratedController.stats` records the largest such change.

CGT and the unconstrained MPC are scheduled; a constrained MPC's QP weights depend on alpha
too, and is not scheduled here (its config is refused).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np

from phri_intent.control.base import (
    Controller,
    ControllerDiagnostics,
    HorizonInput,
    PointInput,
    check_state,
    nominal_where_nan,
)
from phri_intent.control.cgt import PAPER_ALPHA, CGTConfig, CGTController
from phri_intent.control.mpc.config import MPCConfig
from phri_intent.control.mpc.controller import MPCController
from phri_intent.control.mpc.gains import mpc_gains
from phri_intent.predict.base import REFERENCE_INDEX
from phri_intent.predict.intention import DEFAULT_STIFFNESS
from phri_intent.robot import ImpedanceRobot

#: Policies of :class:`ArbitrationConfig`.
POLICIES: tuple[str, ...] = ("fixed", "force", "confidence")

#: What the confidence policy checks a forecast against (see the module docstring).
ERROR_REFERENCES: tuple[str, ...] = ("position", "intention", "intention_now")

#: Bisection steps of the bumpless shortening (the step taken is exact to 2^-12 of it).
_BISECT = 12


def _unit(v: float, name: str, *, open_interval: bool = True) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
        raise ValueError(f"ArbitrationConfig.{name} must be a number, got {v!r}")
    if open_interval and not 0 < v < 1:
        raise ValueError(f"ArbitrationConfig.{name} must be in the open interval (0, 1), got {v!r}")
    return float(v)


@dataclass(frozen=True)
class ArbitrationConfig:
    """How alpha moves online.

    Attributes:
        policy: ``fixed``, ``force`` or ``confidence``.
        alpha: Nominal alpha (the start, and the fixed policy's value), in (0, 1).
        alpha_min: Lowest alpha a policy may reach, in (0, alpha].
        alpha_max: Highest alpha, in [alpha, 1).
        rate_per_s: Largest |d alpha / dt| (1/s), > 0.
        max_force_step_n: Bound on the change of the robot's force a change of alpha alone
            makes in one period (N, Euclidean norm over the axes), > 0.
        force_low_n, force_high_n: Force policy: smoothed |u_h| (N) at which alpha starts to
            rise from ``alpha`` and reaches ``alpha_max``; 0 <= low < high.
        error_low_m, error_high_m: Confidence policy: smoothed forecast error (m) below which
            alpha is ``alpha_max`` and above which it is ``alpha_min``; 0 <= low < high.
        error_lag: Forecast step (1-based) compared with the position reached that many steps
            later, >= 1.
        error_reference: Confidence policy: ``position`` (the tip then) or ``intention`` (the
            person's intention then, ``x + u_h / intention_stiffness``).
        intention_stiffness: K_h of the ``intention`` check (N/m), > 0.
        smoothing_s: Time constant of the first-order smoothing of the policy's signal (s), >= 0.
        grid_step: Spacing of the alpha grid the gains are precomputed on, in (0, 0.5].
    """

    policy: str = "fixed"
    alpha: float = PAPER_ALPHA
    alpha_min: float = 0.6
    alpha_max: float = 0.95
    rate_per_s: float = 2.0
    max_force_step_n: float = 1.0
    force_low_n: float = 2.0
    force_high_n: float = 20.0
    error_low_m: float = 0.003
    error_high_m: float = 0.03
    error_lag: int = 20
    error_reference: str = "position"
    intention_stiffness: float = DEFAULT_STIFFNESS
    smoothing_s: float = 0.1
    grid_step: float = 0.025

    def __post_init__(self) -> None:
        if self.policy not in POLICIES:
            raise ValueError(
                f"ArbitrationConfig.policy must be one of {', '.join(POLICIES)}, got "
                f"{self.policy!r}"
            )
        a = _unit(self.alpha, "alpha")
        lo = _unit(self.alpha_min, "alpha_min")
        hi = _unit(self.alpha_max, "alpha_max")
        if not lo <= a <= hi:
            raise ValueError(
                "ArbitrationConfig needs alpha_min <= alpha <= alpha_max, got "
                f"{lo!r} <= {a!r} <= {hi!r}"
            )
        for name in ("rate_per_s", "max_force_step_n"):
            v = _unit(getattr(self, name), name, open_interval=False)
            if not v > 0:
                raise ValueError(f"ArbitrationConfig.{name} must be positive, got {v!r}")
        for low, high in (("force_low_n", "force_high_n"), ("error_low_m", "error_high_m")):
            lv = _unit(getattr(self, low), low, open_interval=False)
            hv = _unit(getattr(self, high), high, open_interval=False)
            if not 0 <= lv < hv:
                raise ValueError(
                    f"ArbitrationConfig needs 0 <= {low} < {high}, got {lv!r} and {hv!r}"
                )
        if self.error_reference not in ERROR_REFERENCES:
            raise ValueError(
                f"ArbitrationConfig.error_reference must be one of {', '.join(ERROR_REFERENCES)}"
                f", got {self.error_reference!r}"
            )
        k = _unit(self.intention_stiffness, "intention_stiffness", open_interval=False)
        if not k > 0:
            raise ValueError(f"ArbitrationConfig.intention_stiffness must be positive, got {k!r}")
        lag = self.error_lag
        if isinstance(lag, bool) or not isinstance(lag, int) or lag < 1:
            raise ValueError(f"ArbitrationConfig.error_lag must be an integer >= 1, got {lag!r}")
        s = _unit(self.smoothing_s, "smoothing_s", open_interval=False)
        if s < 0:
            raise ValueError(f"ArbitrationConfig.smoothing_s must be >= 0, got {s!r}")
        g = _unit(self.grid_step, "grid_step", open_interval=False)
        if not 0 < g <= 0.5:
            raise ValueError(f"ArbitrationConfig.grid_step must be in (0, 0.5], got {g!r}")

    def grid(self) -> np.ndarray:
        """The alphas the gains are computed at: ``alpha_min..alpha_max`` plus ``alpha``."""
        n = max(1, int(np.ceil((self.alpha_max - self.alpha_min) / self.grid_step - 1e-9)))
        g = np.linspace(self.alpha_min, self.alpha_max, n + 1)
        return np.unique(np.append(g, self.alpha))


#: The confidence policy re-tuned on the intention forecast (issue 26): alpha from 0.99
#: (where the forecast agrees with the person's force) down to the paper's 0.8 (where it
#: disagrees by 12 mm or more). The forecast's first point is checked against the intention
#: the force gives now (``intention_now``), so a fault is seen at once, not a lag later
#: when the robot, trusting it, has already moved there. Measured in docs/intention.md.
INTENTION_ARBITRATION = ArbitrationConfig(
    policy="confidence",
    alpha=0.8,
    alpha_min=0.8,
    alpha_max=0.99,
    error_reference="intention_now",
    error_low_m=0.004,
    error_high_m=0.012,
)


class GainSchedule:
    """A controller's robot effort at every alpha of a grid, interpolated linearly in alpha.

    For the inputs of one step, :meth:`grid_efforts` gives the effort at each grid alpha,
    (B, G, d); :meth:`at` interpolates it at per-episode alphas. The effort is linear in
    the gains, so this is the effort of the linearly interpolated gains.

    Attributes:
        alphas: (G,) grid, increasing.
        kind: ``cgt`` or ``mpc``.
        horizon: Steps of reference the schedule reads (the MPC's N; 0 for the CGT).
    """

    def __init__(
        self,
        kind: str,
        robot: ImpedanceRobot,
        alphas: np.ndarray,
        game: CGTConfig,
        mpc: MPCConfig | None = None,
    ) -> None:
        """Precompute the gains at every grid alpha.

        Args:
            kind: ``cgt`` or ``mpc``.
            robot: Impedance model.
            alphas: (G,) increasing grid in (0, 1).
            game: Weights (its alpha is replaced by each grid value).
            mpc: The MPC's config (``kind="mpc"``), unconstrained.
        """
        self.kind = kind
        self.alphas = np.asarray(alphas, dtype=np.float64)
        d = robot.dof
        self.d = d
        G = len(self.alphas)
        if kind == "cgt":
            ctrls = [CGTController(robot, replace(game, alpha=float(a))) for a in self.alphas]
            # (2d, G*d) maps, grid alphas side by side (see CGTController.effort).
            self._Gh = np.concatenate([c._Gh for c in ctrls], axis=1)
            self._Gr = np.concatenate([c._Gr for c in ctrls], axis=1)
            self._Kz = np.concatenate([c._Kz for c in ctrls], axis=1)
            self.horizon = 0
        elif kind == "mpc":
            assert mpc is not None
            gains = [
                mpc_gains(
                    robot, replace(game, alpha=float(a)), mpc.horizon, mpc.terminal, mpc.human_force
                )
                for a in self.alphas
            ]
            self._gx_h = np.concatenate([g.Gx_h for g in gains], axis=1)  # (N*d, G*d)
            self._gv_h = np.concatenate([g.Gv_h for g in gains], axis=1)
            self._gx_r = np.concatenate([g.Gx_r for g in gains], axis=1)
            self._gv_r = np.concatenate([g.Gv_r for g in gains], axis=1)
            self._lz = np.concatenate([g.Lz.T for g in gains], axis=1)  # (2d, G*d)
            self._lh = np.concatenate([g.Lh.T for g in gains], axis=1)  # (d, G*d)
            self.horizon = mpc.horizon
            self.measured = mpc.human_force == "measured"
        else:
            raise ValueError(f"GainSchedule kind must be 'cgt' or 'mpc', got {kind!r}")
        self.G = G

    def grid_efforts(
        self,
        z: np.ndarray,
        x_r: np.ndarray,
        v_r: np.ndarray,
        x_h: np.ndarray,
        v_h: np.ndarray,
        u_h: np.ndarray | None,
    ) -> np.ndarray:
        """Effort at every grid alpha, (B, G, d).

        For ``cgt`` the references are points (B, d); for ``mpc`` trajectories (B, N, d).
        """
        b, d = z.shape[0], self.d
        if self.kind == "cgt":
            u = x_h @ self._Gh[:d] + v_h @ self._Gh[d:] + x_r @ self._Gr[:d]
            u = u + v_r @ self._Gr[d:] - z @ self._Kz
        else:
            n = self.horizon * d
            u = (
                x_h.reshape(b, n) @ self._gx_h
                + v_h.reshape(b, n) @ self._gv_h
                + x_r.reshape(b, n) @ self._gx_r
                + v_r.reshape(b, n) @ self._gv_r
                - z @ self._lz
            )
            if self.measured and u_h is not None:
                u = u - u_h @ self._lh
        return u.reshape(b, self.G, d)

    def at(self, grid_u: np.ndarray, alpha: np.ndarray) -> np.ndarray:
        """Interpolate (B, G, d) grid efforts at per-episode alphas (B,) -> (B, d)."""
        a = self.alphas
        i = np.clip(np.searchsorted(a, alpha, side="right") - 1, 0, max(self.G - 2, 0))
        if self.G == 1:
            return grid_u[:, 0]
        w = np.clip((alpha - a[i]) / (a[i + 1] - a[i]), 0.0, 1.0)[:, None]
        rows = np.arange(grid_u.shape[0])
        return (1.0 - w) * grid_u[rows, i] + w * grid_u[rows, i + 1]


class ArbitratedController(Controller):
    """CGT or unconstrained MPC whose alpha a policy sets online (see the module docstring).

    It reads the whole forecast (:meth:`effort_trajectory`): the MPC all of it, the CGT its
    ``reference_index``-th point, the confidence policy its ``error_lag``-th point.

    Attributes:
        inner: The controller whose alpha is scheduled (was ``base``).
        config: The arbitration.
        schedule: The gains over the alpha grid.
        alpha: (B,) current alpha per episode (None before the first step).
        alpha_log: Alpha of every step, a list of (B,) arrays.
        stats: ``steps``; ``max_alpha_force_step_n``, the largest change of the robot's force
            a change of alpha made (<= ``config.max_force_step_n``); ``shortened``, the
            episode-steps whose alpha change was shortened to keep that bound.
    """

    uses_human_reference = True

    def __init__(
        self,
        inner: CGTController | MPCController,
        config: ArbitrationConfig,
        *,
        reference_index: int = REFERENCE_INDEX,
    ) -> None:
        """Schedule ``inner``'s gains over alpha.

        Args:
            inner: The controller at its nominal weights (its alpha is replaced by the grid).
            config: The arbitration.
            reference_index: Forecast point (0-based) the CGT takes as the human reference.

        Raises:
            ValueError: A constrained MPC, or a reference index below 0.
        """
        if not isinstance(config, ArbitrationConfig):
            raise ValueError(
                f"arbitration must be an ArbitrationConfig, got {type(config).__name__}"
            )
        self.robot = inner.robot
        self.config = config
        self.name = inner.name
        self.inner = inner
        if isinstance(inner, MPCController):
            if inner.config.constrained:
                raise ValueError(
                    "an online alpha is not supported with a constrained MPC (its QP weights "
                    "depend on alpha); drop the constraints or the arbitration"
                )
            game = inner.config.game
            assert game is not None
            self.schedule = GainSchedule("mpc", self.robot, config.grid(), game, inner.config)
            need = inner.config.horizon
        else:
            game = inner.config
            self.schedule = GainSchedule("cgt", self.robot, config.grid(), game)
            if reference_index < 0:
                raise ValueError(f"reference_index must be >= 0, got {reference_index}")
            need = reference_index + 1
        self.reference_index = reference_index
        self.reference_horizon = max(need, config.error_lag if config.policy == "confidence" else 1)
        self.reset()

    @property
    def base(self) -> CGTController | MPCController:
        """Deprecated name of :attr:`inner`."""
        warnings.warn(
            "ArbitratedController.base is deprecated; use ArbitratedController.inner",
            DeprecationWarning,
            stacklevel=2,
        )
        return self.inner

    def reset(self) -> None:
        """Forget the episodes' alphas, signals and counters."""
        super().reset()  # the effort guard's previous effort and counters
        self.alpha: np.ndarray | None = None
        self._signal: np.ndarray | None = None
        self._past: list[np.ndarray] = []  # forecasts' error_lag-th points, oldest first
        self.alpha_log: list[np.ndarray] = []
        self.stats: dict[str, float] = {"steps": 0, "max_alpha_force_step_n": 0.0, "shortened": 0}

    def diagnostics(self) -> ControllerDiagnostics:
        """A copy of :attr:`stats` and the alpha of every step, (T, B) (None before any)."""
        alpha = np.stack(self.alpha_log) if self.alpha_log else None
        return ControllerDiagnostics(stats=dict(self.stats), alpha=alpha)

    def _effort(self, z: np.ndarray, ref: PointInput) -> np.ndarray:
        """The point interface: references held over the horizon, no measured force."""
        d, n = self.dof, self.reference_horizon
        b = ref.check(z, d)
        vh = np.zeros((b, d)) if ref.xd_ref_h is None else ref.xd_ref_h

        def hold(a: np.ndarray) -> np.ndarray:
            return np.broadcast_to(a[:, None, :], (b, n, d))

        return self.effort_trajectory(
            z, hold(ref.x_ref_r), hold(ref.xd_ref_r), hold(ref.x_ref_h), hold(vh)
        )

    def _target(self, z: np.ndarray, x_h: np.ndarray, u_h: np.ndarray | None) -> np.ndarray:
        """The policy's target alpha (B,) before bounds, rate and bumpless limits."""
        cfg = self.config
        b, d = z.shape[0], self.dof
        if cfg.policy == "fixed":
            return np.full(b, cfg.alpha)
        if cfg.policy == "force":
            raw = np.zeros(b) if u_h is None else np.linalg.norm(u_h, axis=1)
            lo, hi, a0, a1 = cfg.force_low_n, cfg.force_high_n, cfg.alpha, cfg.alpha_max
        else:
            lag = cfg.error_lag
            now = z[:, :d]
            if cfg.error_reference != "position" and u_h is not None:
                now = now + u_h / cfg.intention_stiffness  # eq. 12 inverted
            if cfg.error_reference == "intention_now":
                # the forecast's first point against where the force says the person is
                raw = np.linalg.norm(x_h[:, 0] - now, axis=1)
            else:
                self._past.append(np.array(x_h[:, lag - 1], copy=True))
                if len(self._past) > lag:
                    raw = np.linalg.norm(self._past.pop(0) - now, axis=1)
                else:
                    raw = np.full(b, cfg.error_low_m)  # no forecast has come due yet
            lo, hi, a0, a1 = cfg.error_low_m, cfg.error_high_m, cfg.alpha_max, cfg.alpha_min
        k = 1.0 if cfg.smoothing_s == 0 else 1.0 - np.exp(-self.robot.dt / cfg.smoothing_s)
        self._signal = raw if self._signal is None else self._signal + k * (raw - self._signal)
        s = np.clip((self._signal - lo) / (hi - lo), 0.0, 1.0)
        return a0 + s * (a1 - a0)

    def _effort_trajectory(self, z: np.ndarray, ref: HorizonInput) -> np.ndarray:
        """Effort at the policy's alpha, bounded, rate-limited and bumpless.

        Shapes as :meth:`Controller.effort_trajectory`; the trajectories must cover at least
        :attr:`reference_horizon` steps. A NaN forecast is replaced by the nominal reference
        (as without a forecast), or raises a ValueError with ``strict``. Returns (B, d)
        forces (N).
        """
        cfg, d = self.config, self.dof
        b = check_state(z, d)
        n = self.reference_horizon
        for name, a in (
            ("x_ref_r_traj", ref.x_ref_r_traj),
            ("xd_ref_r_traj", ref.xd_ref_r_traj),
            ("x_ref_h_traj", ref.x_ref_h_traj),
            ("xd_ref_h_traj", ref.xd_ref_h_traj),
        ):
            s = np.shape(a)
            if len(s) != 3 or s[0] != b or s[1] < n or s[2] != d:
                raise ValueError(f"{name} must have shape ({b}, N >= {n}, {d}), got {s}")
        xr, vr = np.asarray(ref.x_ref_r_traj), np.asarray(ref.xd_ref_r_traj)
        xh, vh, _ = nominal_where_nan(
            np.asarray(ref.x_ref_h_traj), np.asarray(ref.xd_ref_h_traj), xr, vr, strict=ref.strict
        )
        u_h = ref.u_h
        sch = self.schedule
        if sch.kind == "cgt":
            j = self.reference_index
            x_now = xr[:, 0] if ref.x_ref_r_now is None else ref.x_ref_r_now
            v_now = vr[:, 0] if ref.xd_ref_r_now is None else ref.xd_ref_r_now
            grid_u = sch.grid_efforts(z, x_now, v_now, xh[:, j], vh[:, j], u_h)
        else:
            m = sch.horizon
            grid_u = sch.grid_efforts(z, xr[:, :m], vr[:, :m], xh[:, :m], vh[:, :m], u_h)
        if self.alpha is None or len(self.alpha) != b:
            self.alpha = np.full(b, cfg.alpha)
        a0 = self.alpha
        target = np.clip(self._target(z, xh, u_h), cfg.alpha_min, cfg.alpha_max)
        rate = cfg.rate_per_s * self.robot.dt
        a1 = a0 + np.clip(target - a0, -rate, rate)
        u0 = sch.at(grid_u, a0)
        u1 = sch.at(grid_u, a1)
        jump = np.linalg.norm(u1 - u0, axis=1)
        over = jump > cfg.max_force_step_n
        if over.any():
            # Largest fraction of the step (bisection) whose force change meets the bound.
            lo = np.zeros(b)
            hi = np.ones(b)
            for _ in range(_BISECT):
                mid = 0.5 * (lo + hi)
                um = sch.at(grid_u, a0 + mid * (a1 - a0))
                ok = np.linalg.norm(um - u0, axis=1) <= cfg.max_force_step_n
                lo = np.where(ok, mid, lo)
                hi = np.where(ok, hi, mid)
            a1 = np.where(over, a0 + lo * (a1 - a0), a1)
            u1 = sch.at(grid_u, a1)
            jump = np.linalg.norm(u1 - u0, axis=1)
            self.stats["shortened"] += int(over.sum())
        self.alpha = a1
        self.alpha_log.append(a1.copy())
        self.stats["steps"] += b
        self.stats["max_alpha_force_step_n"] = max(
            self.stats["max_alpha_force_step_n"], float(jump.max(initial=0.0))
        )
        return u1
