"""The controller's effort for a served forecast: what ``serve --controller`` adds to a reply.

A robot that asks for it (SAMPLE flag bit 1, :mod:`phri_intent.runtime.protocol`) gets, with
each forecast, the effort u_r (N) the controller would apply this period, built as the
simulated closed loop builds it (:mod:`phri_intent.sim.loop`):

* the robot's nominal reference is the sample's ``x_ref_r``; its velocity is the central
  difference of the previous sample's ``x_ref_r`` and ``ref_future[0]`` where the robot
  sends its reference ahead, else the backward difference (zero on an episode's first
  sample);
* a point controller (CGT, IMP, MG) reads the forecast's ``reference_index``-th point and its
  velocity (:func:`phri_intent.control.reference.reference_and_velocity`); a horizon
  controller (the MPC, an online alpha) the whole forecast, and ``ref_future`` as the
  robot's reference ahead (held at ``x_ref_r`` without it);
* a forecast with a non-finite value is never handed over: the nominal reference stands in
  for the human's, and :attr:`OnlineAssist.nominal_steps` counts it.

Every effort leaves through the controller's guard (:mod:`phri_intent.control.guard`):
finite, within the force bound, within the rate bound from the previous step's (from rest
after a :meth:`OnlineAssist.reset`). A sample the online predictor did not accept (its
:attr:`~phri_intent.runtime.online.Forecast.accepted` is False: non-finite or implausible
values, a bad ``ref_future``), a time it rejected, a sample with a non-finite value, or a
controller that fails gets :meth:`OnlineAssist.safe`: the safe effort (zero, reached at the
rate bound), never an effort computed from it. :attr:`OnlineAssist.last` says which
happened to the last effort.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from phri_intent.control import CONTROLLERS, Controller, make_controller
from phri_intent.control.guard import EffortGuardConfig
from phri_intent.control.reference import reference_and_velocity, trajectory_velocity
from phri_intent.data.plausibility import DEFAULT_LIMITS, PlausibilityLimits
from phri_intent.predict.base import REFERENCE_INDEX

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EffortOutcome:
    """What the guard did to one served effort.

    Attributes:
        limited: The controller's effort was scaled down to the force or rate bound.
        safe: The safe effort was sent instead of one computed from the sample.
        reason: Why the safe effort was sent (None when it was not).
    """

    limited: bool = False
    safe: bool = False
    reason: str | None = None


class OnlineAssist:
    """One controller stepped sample by sample beside the online predictor (batch 1).

    Args:
        controller: The controller, with the impedance model it runs (its ``robot.dt`` is
            the sample period).
        reference_index: Forecast point (0-based) a point controller takes as the human
            reference (the paper's 20th point: 19).
        guard: Bounds of the effort guard (None: the controller's, by default
            :data:`phri_intent.control.guard.DEFAULT_GUARD`).
        limits: Plausibility limits a sample must meet (default
            :data:`phri_intent.data.plausibility.DEFAULT_LIMITS`, the online predictor's).

    Attributes:
        steps: Efforts served since the last reset (safe ones included).
        nominal_steps: Of those, computed with the nominal reference for a non-finite forecast.
        safe_steps: Of those, the safe effort (rejected input or a failing controller).
        last: What happened to the last effort.
    """

    def __init__(
        self,
        controller: Controller,
        *,
        reference_index: int = REFERENCE_INDEX,
        guard: EffortGuardConfig | None = None,
        limits: PlausibilityLimits | None = None,
    ) -> None:
        if reference_index < 0:
            raise ValueError(f"reference_index must be >= 0, got {reference_index}")
        self.controller = controller
        lim = (limits or DEFAULT_LIMITS).sample_limits(controller.robot.dof)
        # (4*dof,) per-value limits of [x, xd, u_h, x_ref_r]; ref_future as x_ref_r.
        self._sample_max = np.concatenate([lim["x"], lim["xd"], lim["u_h"], lim["x_ref_r"]])
        self._ref_max = lim["x_ref_r"]
        if guard is not None:
            controller.set_guard(guard)
        self.reference_index = reference_index
        self.dof = controller.robot.dof
        self.reset()

    def reset(self) -> None:
        """Start a new episode: forget the last reference and the controller's state.

        The guard starts from rest: the first effort is rate-bounded from zero.
        """
        self._prev_ref: np.ndarray | None = None
        self.controller.reset()
        self.controller.guard.start_at_rest(1, self.dof)
        self.steps = 0
        self.nominal_steps = 0
        self.safe_steps = 0
        self.last = EffortOutcome()

    def safe(self, reason: str) -> np.ndarray:
        """The safe effort for a sample that must not reach the controller.

        Args:
            reason: Why (kept in :attr:`last`).

        Returns:
            (dof,) zero, reached at the guard's rate bound from the last effort (N).
        """
        self._prev_ref = None  # the next reference velocity does not span the bad sample
        self.steps += 1
        self.safe_steps += 1
        self.last = EffortOutcome(safe=True, reason=reason)
        return self.controller.guard.safe(1, self.dof)[0]

    def _reference_velocity(self, x_ref_r: np.ndarray, ref_future: np.ndarray | None) -> np.ndarray:
        dt = self.controller.robot.dt
        prev = self._prev_ref
        if ref_future is not None and len(ref_future):
            if prev is None:
                return (ref_future[0] - x_ref_r) / dt
            return (ref_future[0] - prev) / (2.0 * dt)
        if prev is None:
            return np.zeros(self.dof)
        return (x_ref_r - prev) / dt

    def step(
        self,
        x: np.ndarray,
        xd: np.ndarray,
        u_h: np.ndarray,
        x_ref_r: np.ndarray,
        ref_future: np.ndarray | None,
        forecast: np.ndarray,
    ) -> np.ndarray:
        """The effort for one sample (arrays (dof,), ``ref_future`` / ``forecast`` (N, dof)).

        The sample must be one the online predictor accepted; one with a non-finite or
        implausible value (the same limits) gets :meth:`safe` all the same, and so does a
        controller that raises.

        Returns:
            (dof,) u_r (N), through the controller's guard.

        Raises:
            ValueError: A forecast shorter than the controller's reference horizon or the
                reference index, or arrays of another dof.
        """
        d = self.dof
        x, xd, u_h, x_r = (
            np.asarray(a, dtype=np.float64).reshape(d) for a in (x, xd, u_h, x_ref_r)
        )
        fc = np.asarray(forecast, dtype=np.float64)
        rf = None if ref_future is None else np.asarray(ref_future, dtype=np.float64)
        ctrl = self.controller
        need = max(ctrl.reference_horizon, self.reference_index + 1)
        if fc.ndim != 2 or fc.shape[1] != d or fc.shape[0] < need:
            raise ValueError(f"forecast must have shape (N >= {need}, {d}), got {fc.shape}")
        sample = np.concatenate([x, xd, u_h, x_r])
        if not (np.isfinite(sample).all() and (rf is None or np.isfinite(rf).all())):
            return self.safe("non-finite sample")
        if (np.abs(sample) > self._sample_max).any() or (
            rf is not None and (np.abs(rf) > self._ref_max).any()
        ):
            return self.safe("implausible sample")
        try:
            u = self._controller_effort(x, xd, u_h, x_r, rf, fc)
        except (ValueError, ArithmeticError) as exc:
            log.warning("controller %s failed: %s", ctrl.name, exc)
            return self.safe(f"controller failed: {type(exc).__name__}: {exc}")
        guard = ctrl.guard
        replaced = bool(guard.last_replaced.any())
        self.last = EffortOutcome(
            limited=bool(guard.last_limited.any()),
            safe=replaced,
            reason="non-finite controller effort" if replaced else None,
        )
        self.steps += 1
        self.safe_steps += int(replaced)
        return u

    def _controller_effort(
        self,
        x: np.ndarray,
        xd: np.ndarray,
        u_h: np.ndarray,
        x_r: np.ndarray,
        rf: np.ndarray | None,
        fc: np.ndarray,
    ) -> np.ndarray:
        d, ctrl = self.dof, self.controller
        v_r = self._reference_velocity(x_r, rf)
        self._prev_ref = x_r.copy()
        finite = bool(np.isfinite(fc).all())
        if not finite:
            self.nominal_steps += 1
        z = np.concatenate([x, xd])[None]
        if ctrl.reference_horizon > 0:
            n = fc.shape[0]
            if rf is not None and len(rf) >= n:
                xr_traj = rf[None, :n]
                vr_traj = trajectory_velocity(xr_traj, x_r[None], ctrl.robot.dt)
            else:
                xr_traj = np.broadcast_to(x_r, (1, n, d))
                vr_traj = np.zeros((1, n, d))
            if finite:
                xh_traj = fc[None]
                vh_traj = trajectory_velocity(xh_traj, x[None], ctrl.robot.dt)
            else:
                xh_traj, vh_traj = xr_traj, vr_traj
            u = ctrl.effort_trajectory(
                z,
                xr_traj,
                vr_traj,
                xh_traj,
                vh_traj,
                u_h=u_h[None],
                x_ref_r_now=x_r[None],
                xd_ref_r_now=v_r[None],
            )
        else:
            x_h, v_h = x_r[None], v_r[None]
            if finite and ctrl.uses_human_reference:
                x_h, v_h = reference_and_velocity(
                    fc[None], x[None], self.reference_index, ctrl.robot.dt
                )
            u = ctrl.effort(z, x_r[None], v_r[None], x_h, v_h)
        return np.asarray(u, dtype=np.float64).reshape(d)


def build_assist(
    name: str,
    dof: int,
    *,
    reference_index: int = REFERENCE_INDEX,
    guard: EffortGuardConfig | None = None,
) -> OnlineAssist:
    """An :class:`OnlineAssist` of a registered controller on the paper's robot.

    Args:
        name: One of :data:`phri_intent.control.CONTROLLERS` (``cgt``, ``imp``, ``mg``,
            ``mpc``) with its default settings.
        dof: Degrees of freedom of the served model.
        reference_index: As :class:`OnlineAssist`.
        guard: Bounds of the effort guard (None: the defaults).

    Raises:
        ValueError: An unknown controller name.
    """
    if name not in CONTROLLERS:
        raise ValueError(f"controller must be one of {list(CONTROLLERS)}, got {name!r}")
    return OnlineAssist(
        make_controller(name, dof, reference_index=reference_index),
        reference_index=reference_index,
        guard=guard,
    )
