"""The closed loop of Fig. 1, stepped for a batch of episodes at once.

:func:`closed_loop` takes the parts as objects: an operator model
(:class:`phri_intent.operator.OperatorModel`, the force the F/T sensor reads), a controller
(:class:`phri_intent.control.base.Controller`, with the impedance model it runs), the padded
tasks (the nominal references) and optionally a predictor. It knows nothing of how they
were drawn; :mod:`phri_intent.sim.batch` builds them from a :class:`SimConfig`.

The predictor may be the :class:`IntentionOracle`: the loop then hands the controller the
operator's own hidden intention ahead, ``ops.x_ref_h[i+1 .. i+N]`` (held after the end), in
place of a forecast: what a perfect forecast of the intention would give. It runs only
here; its ``predict`` refuses recorded windows (:class:`OracleError`).

A :class:`phri_intent.predict.guard.ForecastGuard` may stand between the forecast and the
controller (``guard=``): it sees each forecast with the current state and the nominal
path ahead, and may hand the controller a safer one; it counts every fallback.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from phri_intent.control.base import Controller
from phri_intent.control.reference import reference_and_velocity, trajectory_velocity
from phri_intent.data.layout import FeatureLayout
from phri_intent.operator import OperatorModel
from phri_intent.predict.base import REFERENCE_INDEX, Predictor
from phri_intent.predict.guard import ForecastGuard
from phri_intent.tasks.instance import TaskInstance

#: Steps between two progress callbacks.
_PROGRESS_EVERY = 100


class OracleError(ValueError):
    """The intention oracle was asked to forecast outside the simulator."""


class IntentionOracle:
    """The perfect forecast of the intention: the simulator's hidden ``x_ref_h`` ahead.

    A :class:`~phri_intent.predict.base.Predictor` by interface, so it takes a predictor's
    place in :func:`closed_loop` (which recognises it and reads the operator's intention
    itself); it has no forecast of its own to give from recorded windows.

    Args:
        layout: The loop's layout (window k, horizon N, dof, dt): it is consulted when any
            predictor would be, from step k - 1 on.
    """

    name = "oracle"

    def __init__(self, layout: FeatureLayout) -> None:
        self.layout = layout

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        """Always refuses: the intention is hidden inside the simulator.

        Raises:
            OracleError: Always.
        """
        raise OracleError(
            "the intention oracle forecasts the simulated person's hidden intention x_ref_h; "
            "it runs only inside the simulator (phri_intent.sim.closed_loop / simulate), "
            "not on recorded windows"
        )


@dataclass(frozen=True, eq=False)
class LoopTrace:
    """What the closed loop recorded, step-major.

    Attributes:
        x: (T, B, d) tip position at each step (m).
        xd: (T, B, d) tip velocity (m/s).
        u_h: (T, B, d) force the F/T sensor measured (N).
        u_r: (T, B, d) robot effort (N).
    """

    x: np.ndarray
    xd: np.ndarray
    u_h: np.ndarray
    u_r: np.ndarray


def closed_loop(
    ctrl: Controller,
    ops: OperatorModel,
    padded: Sequence[TaskInstance],
    *,
    predictor: Predictor | None = None,
    window: int = 125,
    horizon: int = 50,
    reference_index: int = REFERENCE_INDEX,
    progress: Callable[[int, int], None] | None = None,
    guard: ForecastGuard | None = None,
    lengths: Sequence[int] | None = None,
) -> LoopTrace:
    """Step B episodes of the closed loop together, from rest on the nominal reference.

    Each 8 ms step: the operator's force at the tip (``ops.force``), the predictor's
    forecast (if any, and only for a controller that reads a human reference) from the last
    ``window`` samples, the controller's effort, and one exact step of the robot's impedance
    law (``ctrl.robot``, eq. 1-2).

    Args:
        ctrl: The controller, with the impedance model it runs.
        ops: The B people (:class:`phri_intent.operator.OperatorModel`), one per task.
        padded: B tasks of equal length T (:func:`phri_intent.tasks.pad_task`): the nominal
            references.
        predictor: Forecaster of the person's motion, or None (the nominal reference is
            taken as the human's), or the :class:`IntentionOracle` (the operator's hidden
            intention ahead, ``ops.x_ref_h``).
        window: k, past samples the predictor needs before it is consulted.
        horizon: N, samples it predicts (and the reference ahead a horizon controller reads).
        reference_index: Which predicted point the controller takes as the human reference.
        progress: Called with (steps done, total steps) every 100 steps and at the end.
        guard: Checks each forecast before the controller reads it (reset here for the B
            episodes; its counters say how often it fell back), or None.
        lengths: Each episode's own length (samples, at most T), or None (all T). The
            steps after it are padding that the caller drops: without a guard the
            predictor is not run on them (the nominal reference ahead stands in for its
            forecast), which changes nothing that is kept. With a guard every step is
            forecast as before, since the guard's counters count every step.

    Returns:
        The recorded states and forces.

    Raises:
        ValueError: The predictor returns the wrong shape.
    """
    robot = ctrl.robot
    use_pred = predictor is not None and ctrl.uses_human_reference
    pred_name = predictor.name if use_pred and predictor is not None else "none"
    d, k, N = robot.dof, window, horizon
    j = reference_index
    dt = robot.dt
    B = len(padded)
    T = len(padded[0])

    # References as (T, B, d): each step reads one contiguous (B, d) block.
    ref = np.ascontiguousarray(np.stack([p.x_ref_r for p in padded], axis=1))
    ref_d = np.ascontiguousarray(np.stack([p.xd_ref_r for p in padded], axis=1))
    ref_dd = np.ascontiguousarray(np.stack([p.xdd_ref_r for p in padded], axis=1))

    rec_x = np.empty((T, B, d))
    rec_xd = np.empty((T, B, d))
    rec_uh = np.empty((T, B, d))
    rec_ur = np.empty((T, B, d))
    # A controller with a horizon (the MPC, an online alpha) reads whole trajectories.
    horizon_ctrl = ctrl.reference_horizon > 0
    oracle = use_pred and isinstance(predictor, IntentionOracle)
    if oracle:
        # The operator's intention ahead, held after the end: (B, T + N, d).
        x_h_all = np.asarray(ops.x_ref_h, dtype=np.float64)
        if x_h_all.shape[:2] != (B, T) or x_h_all.shape[2] != d:
            raise ValueError(
                f"the operator's intention x_ref_h has shape {x_h_all.shape}; the oracle needs "
                f"(B, T, dof) = {(B, T, d)}"
            )
        intent_ahead = np.concatenate([x_h_all, np.repeat(x_h_all[:, -1:], N, axis=1)], axis=1)
    # With no predictor the nominal path ahead is the forecast the guard watches.
    guard_nominal = guard is not None and predictor is None and ctrl.uses_human_reference
    if guard is not None:
        guard.reset(B)
    # Steps up to which each episode is live (its own length); the predictor skips the rest.
    live_until = np.full(B, T) if lengths is None else np.asarray(lengths, dtype=int)
    if live_until.shape != (B,) or np.any(live_until > T):
        raise ValueError(f"lengths must be B = {B} lengths of at most T = {T} samples")
    skip_padding = guard is None and bool(np.any(live_until < T))
    if use_pred:
        # Every sample's features, (B, T, 4d) float32 as the training windows are: the window
        # ending at step i is the view feats[:, i-k+1:i+1] (no copying of history).
        feats = np.zeros((B, T, 4 * d), dtype=np.float32)
    if use_pred or horizon_ctrl or guard_nominal:
        # Nominal reference ahead, held after the end: (B, T + N, d).
        ref_ahead = np.concatenate(
            [ref.transpose(1, 0, 2), np.repeat(ref[-1][:, None, :], N, axis=1)], axis=1
        )
    if horizon_ctrl:
        # Its velocity ahead (at rest after the end), (B, T + N, d).
        refd_ahead = np.concatenate([ref_d.transpose(1, 0, 2), np.zeros((B, N, d))], axis=1)

    z = np.concatenate([ref[0], np.zeros((B, d))], axis=1)  # at rest on the reference
    xdd = np.zeros((B, d))
    for i in range(T):
        x, xd = z[:, :d], z[:, d:]
        u_h = ops.force(i, x, xd, xdd)  # (B, d) N, what the F/T sensor reads
        x_r, xd_r = ref[i], ref_d[i]
        x_h, xd_h = x_r, xd_r  # no forecast: the nominal reference is taken as the human's
        forecast = None
        forecast_v: np.ndarray | None = None
        if use_pred:
            row = feats[:, i]
            row[:, :d] = x
            row[:, d : 2 * d] = xd
            row[:, 2 * d : 3 * d] = u_h
            row[:, 3 * d :] = x_r
            if i >= k - 1:
                if oracle:
                    pred = intent_ahead[:, i + 1 : i + N + 1]
                else:
                    # A contiguous copy (B*k*4d floats): torch's LSTM runs several times
                    # slower on the strided view of the (B, T, 4d) history.
                    live = np.flatnonzero(live_until > i) if skip_padding else None
                    if live is None or live.size == B:
                        past = np.ascontiguousarray(feats[:, i - k + 1 : i + 1])
                        pred = predictor.predict(  # type: ignore[union-attr]
                            past, ref_ahead[:, i + 1 : i + N + 1]
                        )
                    else:
                        # Finished episodes' steps are padding: the nominal path ahead
                        # stands in for their forecast (nothing of them is kept).
                        pred = ref_ahead[:, i + 1 : i + N + 1].copy()
                        if live.size:
                            past = np.ascontiguousarray(feats[live, i - k + 1 : i + 1])
                            sub = predictor.predict(  # type: ignore[union-attr]
                                past, ref_ahead[live, i + 1 : i + N + 1]
                            )
                            if np.shape(sub) != (live.size, N, d):
                                raise ValueError(
                                    f"predictor {pred_name!r} returned shape {np.shape(sub)}, "
                                    f"expected (B, N, dof) = {(live.size, N, d)}"
                                )
                            pred[live] = sub
                if np.shape(pred) != (B, N, d):
                    raise ValueError(
                        f"predictor {pred_name!r} returned shape {np.shape(pred)}, expected "
                        f"(B, N, dof) = {(B, N, d)}"
                    )
                forecast = np.asarray(pred, dtype=np.float64)
                if guard is not None:
                    forecast = guard(forecast, x, xd, u_h)
                x_h, xd_h = reference_and_velocity(forecast, x, j, dt)
        elif guard_nominal and i >= k - 1:
            assert guard is not None
            guarded = guard(ref_ahead[:, i + 1 : i + N + 1], x, xd, u_h)
            fell_back = guard.weight > 0
            if fell_back.any():
                # The nominal reference where the guard keeps it, its fallback elsewhere.
                forecast = np.where(
                    fell_back[:, None, None], guarded, ref_ahead[:, i + 1 : i + N + 1]
                )
                gx, gv = reference_and_velocity(forecast, x, j, dt)
                x_h = np.where(fell_back[:, None], gx, x_r)
                xd_h = np.where(fell_back[:, None], gv, xd_r)
                if horizon_ctrl:
                    vr = refd_ahead[:, i + 1 : i + N + 1]
                    gvt = trajectory_velocity(forecast, x, dt)
                    forecast_v = np.where(fell_back[:, None, None], gvt, vr)
        if horizon_ctrl:
            xr_traj = ref_ahead[:, i + 1 : i + N + 1]
            vr_traj = refd_ahead[:, i + 1 : i + N + 1]
            if forecast is None:
                xh_traj, vh_traj = xr_traj, vr_traj
            elif guard_nominal:
                assert forecast_v is not None
                xh_traj, vh_traj = forecast, forecast_v
            else:
                xh_traj, vh_traj = forecast, trajectory_velocity(forecast, x, dt)
            u_r = ctrl.effort_trajectory(
                z, xr_traj, vr_traj, xh_traj, vh_traj, u_h=u_h, x_ref_r_now=x_r, xd_ref_r_now=xd_r
            )
        else:
            u_r = ctrl.effort(z, x_r, xd_r, x_h, xd_h)
        rec_x[i] = x
        rec_xd[i] = xd
        rec_uh[i] = u_h
        rec_ur[i] = u_r
        eq = ctrl.equilibrium(x_r, xd_r, ref_dd[i])
        z_next = robot.step(z, u_h, u_r, *eq) if eq is not None else robot.step(z, u_h, u_r)
        xdd = (z_next[:, d:] - xd) / dt  # mean acceleration over the step
        z = z_next
        if progress is not None and ((i + 1) % _PROGRESS_EVERY == 0 or i + 1 == T):
            progress(i + 1, T)

    return LoopTrace(x=rec_x, xd=rec_xd, u_h=rec_uh, u_r=rec_ur)
