"""The cooperative MPC's configuration and its errors (see :mod:`phri_intent.control.mpc`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from phri_intent.control.cgt import PAPER_ALPHA, CGTConfig

#: Accepted values of :attr:`MPCConfig.terminal` and :attr:`MPCConfig.human_force`.
TERMINALS: tuple[str, ...] = ("dare", "stage")
HUMAN_FORCE: tuple[str, ...] = ("game", "measured")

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
        return PAPER_ALPHA if self.game is None else self.game.alpha

    def with_alpha(self, alpha: float) -> MPCConfig:
        """The same MPC with the game's alpha replaced (validated by :class:`CGTConfig`)."""
        game = self.game
        if game is None:
            raise MPCConfigError("MPCConfig.with_alpha needs an explicit game config (dof)")
        return replace(self, game=replace(game, alpha=alpha))


def robot_limits(cfg: MPCConfig, d: int) -> dict[str, np.ndarray | None]:
    """The config's force, speed and workspace bounds expanded to ``d`` axes (None: none).

    Raises:
        MPCConfigError: A bound has neither one value nor one per axis.
    """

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
