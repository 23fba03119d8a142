"""The one guard every robot effort passes before it leaves a controller.

:meth:`phri_intent.control.base.Controller.effort` and
:meth:`~phri_intent.control.base.Controller.effort_trajectory` hand their result to the
controller's :class:`EffortGuard` (written once there, so the simulator, ``serve``,
:mod:`phri_intent.runtime.assist` and the ROS nodes all get it). Per episode of the batch and
per step, with ``F`` = :attr:`EffortGuardConfig.max_force_n` and ``S`` =
:attr:`EffortGuardConfig.max_force_step_n`:

1. **finite**: an effort with a NaN or inf value is *replaced* by the safe effort, zero
   (the passive controllers' u_r: IMP and MG add none), counted in
   :attr:`EffortGuard.replaced`;
2. **bounded**: an effort with ``max_j |u_j| > F`` is scaled down to ``max_j |u_j| = F``
   (its direction kept), counted in :attr:`EffortGuard.limited`;
3. **rate-bounded**: a change from the previous step's effort with ``max_j |du_j| > S`` is
   scaled down to ``S`` (its direction kept), counted in :attr:`EffortGuard.limited`. The
   safe effort is reached through the same bound, so a replaced effort ramps to zero at
   ``S`` per step (from ``F`` in ``ceil(F / S)`` steps).

So every effort that leaves has ``max_j |u_j| <= F`` and, after the first step of a batch,
``max_j |u_j(t) - u_j(t-1)| <= S``. The previous effort is forgotten by :meth:`EffortGuard.reset`
(:meth:`Controller.reset`) and when the batch size changes; the first step after that is
bounded in magnitude only, unless :meth:`EffortGuard.start_at_rest` says the robot applied
no effort before (what ``serve`` does at every RESET). An effort the guard leaves alone is
returned bit for bit.

The defaults (:data:`DEFAULT_GUARD`: F = 100 N, S = 5 N per 8 ms step, i.e. 625 N/s) never
bite in the paper's simulations: over every trajectory, simulated subject, with and without
the panel and a forecast, the CGT's and the MPC's efforts stay below 28 N and change by at
most 0.9 N per step, and every episode is bit-identical with and without the guard
(``bench/results/guard_headroom.json``; ``docs/runtime.md``, "The effort guard"). Axes
are guarded alike; for 6-DoF wrenches the torque axes (N m) share the bounds.
"""

from __future__ import annotations

import contextvars
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from phri_intent.validation import positive_number


@dataclass(frozen=True)
class EffortGuardConfig:
    """Bounds of the effort guard.

    Attributes:
        max_force_n: F, the largest effort on any axis (N; N m on torque axes); > 0 and
            finite.
        max_force_step_n: S, the largest change of the effort on any axis from one control
            step to the next (N per step); > 0 and finite.
    """

    max_force_n: float = 100.0
    max_force_step_n: float = 5.0

    def __post_init__(self) -> None:
        for name in ("max_force_n", "max_force_step_n"):
            value = positive_number(f"EffortGuardConfig.{name}", getattr(self, name), "N")
            object.__setattr__(self, name, value)


#: The bounds every controller runs with unless given others (:meth:`Controller.set_guard`).
DEFAULT_GUARD = EffortGuardConfig()

_DEFAULT: contextvars.ContextVar[EffortGuardConfig] = contextvars.ContextVar(
    "phri_intent_default_guard", default=DEFAULT_GUARD
)


def default_guard() -> EffortGuardConfig:
    """The bounds a controller's guard gets when it is first used (:data:`DEFAULT_GUARD`)."""
    return _DEFAULT.get()


@contextmanager
def guard_defaults(config: EffortGuardConfig) -> Iterator[EffortGuardConfig]:
    """Within the block, controllers first used get ``config`` instead of the defaults.

    For measurements that compare a run with and without the bounds biting (the guard's
    headroom, :mod:`phri_intent.experiment.protocols.guard_headroom`); on a robot give the bounds to
    :meth:`Controller.set_guard` or ``serve --max-force``. Bounds are always finite.
    """
    if not isinstance(config, EffortGuardConfig):
        raise ValueError(f"config must be an EffortGuardConfig, got {type(config).__name__}")
    token = _DEFAULT.set(config)
    try:
        yield config
    finally:
        _DEFAULT.reset(token)


class EffortGuard:
    """Keeps each episode's effort finite, bounded and rate-bounded (see the module docstring).

    Args:
        config: The bounds (None: :func:`default_guard`, normally :data:`DEFAULT_GUARD`).

    Attributes:
        config: The bounds.
        steps: Episode-steps guarded since construction or :meth:`reset`.
        limited: Episode-steps whose effort was scaled down (magnitude or rate).
        replaced: Episode-steps whose effort was replaced by the safe effort (non-finite, or
            :meth:`safe` called because the input was rejected).
        last_limited: (B,) bool, which episodes of the last step were limited.
        last_replaced: (B,) bool, which episodes of the last step were replaced.
    """

    def __init__(self, config: EffortGuardConfig | None = None) -> None:
        if config is not None and not isinstance(config, EffortGuardConfig):
            raise ValueError(f"config must be an EffortGuardConfig, got {type(config).__name__}")
        self.config = default_guard() if config is None else config
        self.reset()

    def reset(self) -> None:
        """Forget the previous effort and zero the counters (a new batch of episodes)."""
        self._prev: np.ndarray | None = None
        self.steps = 0
        self.limited = 0
        self.replaced = 0
        self._clear = np.zeros(0, dtype=bool)  # (B,) all False, read-only, shared
        self.last_limited = self._clear
        self.last_replaced = self._clear

    def start_at_rest(self, batch: int, dof: int) -> None:
        """Take the previous effort as zero: the first step is rate-bounded from rest.

        Args:
            batch: B, episodes of the batch.
            dof: d, axes of the effort.
        """
        self._prev = np.zeros((batch, dof))

    @property
    def previous(self) -> np.ndarray | None:
        """(B, d) the last effort that left (N), or None after a reset."""
        return None if self._prev is None else self._prev.copy()

    def apply(self, u: np.ndarray) -> np.ndarray:
        """Guard one step's efforts.

        Args:
            u: (B, d) efforts (N) as the control law computed them.

        Returns:
            (B, d) the efforts to send: ``u`` itself (bit for bit) where no bound bites.

        Raises:
            ValueError: ``u`` is not a (B, d) array.
        """
        u = np.asarray(u, dtype=np.float64)
        if u.ndim != 2:
            raise ValueError(f"effort must have shape (B, d), got {u.shape}")
        return self._guard(u, None)

    def safe(self, batch: int, dof: int) -> np.ndarray:
        """The safe effort for one step whose input was rejected: zero, reached at the rate bound.

        Counted in :attr:`replaced` like a non-finite effort.

        Args:
            batch: B, episodes of the batch.
            dof: d, axes of the effort.

        Returns:
            (B, d) efforts (N).
        """
        return self._guard(np.zeros((batch, dof)), np.ones(batch, dtype=bool))

    def _guard(self, u: np.ndarray, rejected: np.ndarray | None) -> np.ndarray:
        f_max, s_max = self.config.max_force_n, self.config.max_force_step_n
        prev = self._prev
        if prev is not None and prev.shape != u.shape:
            prev = None  # another batch: its previous efforts are unknown
        if rejected is None:
            # The fast path (every step of a normal run): a NaN fails both comparisons.
            if u.size == 0:
                return u
            ok = np.abs(u).max() <= f_max
            if ok and prev is not None:
                ok = np.abs(u - prev).max() <= s_max
            if ok:
                self._prev = u.copy()
                b = u.shape[0]
                self.steps += b
                if self._clear.shape[0] != b:
                    self._clear = np.zeros(b, dtype=bool)
                    self._clear.setflags(write=False)
                self.last_limited = self.last_replaced = self._clear
                return u
            rejected = np.zeros(u.shape[0], dtype=bool)
        bad = rejected | ~np.isfinite(u).all(axis=1)
        target = np.where(bad[:, None], 0.0, u) if bad.any() else u
        peak = np.abs(target).max(axis=1, initial=0.0)
        over = peak > f_max
        if over.any():
            # Scale the whole vector: its direction is kept.
            scale = np.where(over, f_max / np.maximum(peak, f_max), 1.0)
            target = np.where(over[:, None], target * scale[:, None], target)
        fast = np.zeros_like(over)
        out = target
        if prev is not None:
            delta = target - prev
            step = np.abs(delta).max(axis=1, initial=0.0)
            fast = step > s_max
            if fast.any():
                # prev and target are within F, so their blend is too.
                frac = np.where(fast, s_max / np.maximum(step, s_max), 1.0)
                out = np.where(fast[:, None], prev + delta * frac[:, None], target)
        limited = (over | fast) & ~bad
        self._prev = np.array(out, dtype=np.float64, copy=True)
        self.steps += u.shape[0]
        self.limited += int(limited.sum())
        self.replaced += int(bad.sum())
        self.last_limited = limited
        self.last_replaced = bad
        return out

    def __repr__(self) -> str:
        return (
            f"EffortGuard(max_force_n={self.config.max_force_n}, max_force_step_n="
            f"{self.config.max_force_step_n}, steps={self.steps}, limited={self.limited}, "
            f"replaced={self.replaced})"
        )
