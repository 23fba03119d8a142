"""The one controller interface: the robot's assistive effort u_r of eq. 1.

A controller owns the impedance model it runs (:attr:`Controller.robot`): the CGT and the
mass-damper use the paper's M, C and K = 0, the classic impedance controller its own spring.
It also says which equilibrium ``(x0, xd0, xdd0)`` its impedance law pulls towards, so that
the simulator can drive :meth:`phri_intent.robot.ImpedanceRobot.step` without knowing which
controller runs.

Every effort that leaves :meth:`Controller.effort` or :meth:`Controller.effort_trajectory`
passes the controller's :class:`~phri_intent.control.guard.EffortGuard` (finite, within a
force bound and a rate bound, :mod:`phri_intent.control.guard`), applied here once for every
controller and every caller. A controller built from controllers (the MPC's CGT fallback,
an arbitrated controller's base, one entry point calling the other) is guarded once, by the
outermost call: efforts computed inside it are not guarded again (their own guard's rate
state would be that of another episode-step).
"""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from phri_intent.control.guard import EffortGuard, EffortGuardConfig
from phri_intent.robot import ImpedanceRobot


class _EntryDepth(threading.local):
    """Depth of Controller entry points on this thread's stack: only the outermost guards."""

    depth = 0


_ENTRY = _EntryDepth()


def _guarded(guard: EffortGuard, compute: Callable[[], np.ndarray]) -> np.ndarray:
    """``compute()``, through ``guard`` unless an outer entry point will guard it."""
    depth = _ENTRY.depth
    _ENTRY.depth = depth + 1
    try:
        u = compute()
    finally:
        _ENTRY.depth = depth
    return u if depth else guard.apply(u)


@dataclass(frozen=True, eq=False)
class PointInput:
    """The point references of one step, as :meth:`Controller.effort` receives them.

    Attributes:
        x_ref_r: (B, d) nominal robot reference (m).
        xd_ref_r: (B, d) its velocity (m/s).
        x_ref_h: (B, d) human reference (m).
        xd_ref_h: (B, d) its velocity (m/s); None means zero.
    """

    x_ref_r: np.ndarray
    xd_ref_r: np.ndarray
    x_ref_h: np.ndarray
    xd_ref_h: np.ndarray | None = None

    def check(self, z: np.ndarray, dof: int) -> int:
        """The batch size B of ``z``; ValueError unless the three (B, d) references fit it.

        ``xd_ref_h`` is not checked here (each controller checks it where it reads it).
        """
        b = check_state(z, dof)
        for name, a in (
            ("x_ref_r", self.x_ref_r),
            ("xd_ref_r", self.xd_ref_r),
            ("x_ref_h", self.x_ref_h),
        ):
            check_batch(a, name, (b, dof))
        return b


@dataclass(frozen=True, eq=False)
class HorizonInput:
    """The references along the horizon, as :meth:`Controller.effort_trajectory` receives them.

    Attributes:
        x_ref_r_traj: (B, N, d) nominal reference at T+1..T+N (m).
        xd_ref_r_traj: (B, N, d) its velocity (m/s).
        x_ref_h_traj: (B, N, d) forecast of the person's positions at T+1..T+N (m).
        xd_ref_h_traj: (B, N, d) its velocity (m/s).
        u_h: (B, d) measured human force now (N), or None.
        x_ref_r_now: (B, d) nominal reference at T (m), or None.
        xd_ref_r_now: (B, d) its velocity (m/s), or None.
        strict: Raise on a non-finite forecast instead of falling back.
    """

    x_ref_r_traj: np.ndarray
    xd_ref_r_traj: np.ndarray
    x_ref_h_traj: np.ndarray
    xd_ref_h_traj: np.ndarray
    u_h: np.ndarray | None = None
    x_ref_r_now: np.ndarray | None = None
    xd_ref_r_now: np.ndarray | None = None
    strict: bool = False


def nominal_where_nan(
    x_h: np.ndarray,
    v_h: np.ndarray,
    x_r: np.ndarray,
    v_r: np.ndarray,
    *,
    strict: bool = False,
    error: type[ValueError] = ValueError,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Replace the forecast of every episode whose forecast is not finite by the nominal path.

    Args:
        x_h: (B, N, d) forecast positions (m).
        v_h: (B, N, d) forecast velocities (m/s).
        x_r: (B, N, d) nominal positions (m).
        v_r: (B, N, d) nominal velocities (m/s).
        strict: Raise ``error`` naming the episodes instead of replacing.
        error: The ValueError subclass raised in strict mode.

    Returns:
        ``(x_h, v_h, bad)``: the forecast with the bad episodes' rows replaced (the nominal
        reference: the paper's behaviour without a forecast), and ``bad`` (B,) bool.
    """
    bad = ~(np.isfinite(x_h).all(axis=(1, 2)) & np.isfinite(v_h).all(axis=(1, 2)))
    if strict and bad.any():
        raise error(
            f"x_ref_h_traj / xd_ref_h_traj hold NaN or inf for episodes "
            f"{np.flatnonzero(bad).tolist()}"
        )
    if bad.any():
        x_h = np.where(bad[:, None, None], x_r, x_h)
        v_h = np.where(bad[:, None, None], v_r, v_h)
    return x_h, v_h, bad


@dataclass(frozen=True, eq=False)
class ControllerDiagnostics:
    """What a controller reports about the steps since its last :meth:`Controller.reset`.

    The one declared way a simulator or a bench reads a controller's extras (no
    ``getattr`` of attributes only some controllers have).

    Attributes:
        stats: Counters and extremes by name (the MPC's fallbacks and active bounds, an
            online alpha's largest force step, ...); empty for a controller that keeps none.
        alpha: (T, B) the assistance level of every step and episode of an online alpha
            (:class:`~phri_intent.control.arbitration.ArbitratedController`); None for a
            fixed one or none.
    """

    stats: Mapping[str, float] = field(default_factory=dict)
    alpha: np.ndarray | None = None


class Controller(ABC):
    """Computes the robot effort u_r, batched over episodes.

    The two entry points, :meth:`effort` and :meth:`effort_trajectory`, are defined here
    once; a controller implements :meth:`_effort` (and, with a horizon,
    :meth:`_effort_trajectory`) on the bundled inputs. Both entry points return the effort
    through :attr:`guard` (:mod:`phri_intent.control.guard`).

    Attributes:
        name: Registry name (``cgt``, ``imp``, ``mg``, ``mpc``).
        robot: The impedance model (eq. 1-2) this controller runs.
        uses_human_reference: Whether :meth:`effort` reads the human reference; when False
            the simulator does not query a predictor.
        reference_horizon: Steps of reference trajectory :meth:`effort_trajectory` reads
            (the MPC's N); 0 (the CGT, IMP and MG): the controller takes point references
            through :meth:`effort` only.
        guard: The effort guard (:data:`~phri_intent.control.guard.DEFAULT_GUARD` bounds
            unless :meth:`set_guard` gave others; created at first use); its counters say
            how many episode-steps were limited or replaced.
    """

    name: str
    robot: ImpedanceRobot
    uses_human_reference: bool = False
    reference_horizon: int = 0
    _guard: EffortGuard | None = None

    @property
    def guard(self) -> EffortGuard:
        """The effort guard every effort of this controller passes."""
        if self._guard is None:  # subclasses need not call an __init__ of this base
            self._guard = EffortGuard()  # the default bounds (control.guard.default_guard)
        return self._guard

    def set_guard(self, config: EffortGuardConfig) -> None:
        """Guard the efforts with other bounds (forgets the previous effort and the counters)."""
        self._guard = EffortGuard(config)

    @property
    def dof(self) -> int:
        """Cartesian degrees of freedom."""
        return self.robot.dof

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
            (B, d) u_r (N), finite and within the guard's bounds.
        """
        ref = PointInput(x_ref_r, xd_ref_r, x_ref_h, xd_ref_h)
        return _guarded(self.guard, lambda: self._effort(z, ref))

    @abstractmethod
    def _effort(self, z: np.ndarray, ref: PointInput) -> np.ndarray:
        """:meth:`effort` on the bundled references: (B, d) u_r (N)."""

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
            strict: Raise a ValueError (the MPC: :class:`MPCInputError`) on a non-finite
                forecast instead of falling back to the nominal reference.

        Returns:
            (B, d) u_r (N), finite and within the guard's bounds.

        Raises:
            NotImplementedError: The controller takes point references only.
        """
        ref = HorizonInput(
            x_ref_r_traj,
            xd_ref_r_traj,
            x_ref_h_traj,
            xd_ref_h_traj,
            u_h=u_h,
            x_ref_r_now=x_ref_r_now,
            xd_ref_r_now=xd_ref_r_now,
            strict=strict,
        )
        return _guarded(self.guard, lambda: self._effort_trajectory(z, ref))

    def _effort_trajectory(self, z: np.ndarray, ref: HorizonInput) -> np.ndarray:
        """:meth:`effort_trajectory` on the bundled references (point-only controllers: none)."""
        raise NotImplementedError(
            f"controller {self.name!r} takes point references only (reference_horizon = 0); "
            "call effort()"
        )

    def reset(self) -> None:
        """Start new episodes: forget any state kept between steps (here: the guard's).

        A controller that keeps state of its own overrides this and calls it.
        """
        self.guard.reset()

    def diagnostics(self) -> ControllerDiagnostics:
        """A copy of what this controller reports since :meth:`reset` (here: nothing).

        A controller that keeps counters or an online alpha overrides this.
        """
        return ControllerDiagnostics()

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
