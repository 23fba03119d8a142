"""The person's hidden intention and trial timing: what one episode draws.

:func:`draw_trial` draws, in a fixed sequence from the episode's generator, the person's
gains, delays, margin and speed, their own clock around the reference (timing jitter,
stop-and-go bursts, the waits of a round trip), the slow wander of their path, the detour
around the obstacle, and the motor and sensor noise; :func:`required_duration` says how
long a subject needs to finish a task.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal
import scipy.special

from phri_intent.operator.objects import CarriedObject
from phri_intent.operator.subjects import DETOUR_STYLES, SubjectProfile
from phri_intent.tasks.instance import TaskInstance
from phri_intent.tasks.profiles import minimum_jerk

#: Shortest ramp into a detour (s), used when the obstacle is seen late.
_MIN_RAMP = 0.3
#: Corner frequency of the slow timing modulation (Hz).
_TIMING_HZ = 0.15
#: Corner frequency of the path wander (Hz).
_WANDER_HZ = 0.3
#: Fraction of the motion over which the wander fades in and out.
_WANDER_FADE = 0.1

#: A person who reaches the far end of a round trip after the reference has left it stays
#: there this long (s) before they come back ...
_HOLD_DWELL: tuple[float, float] = (0.3, 1.5)
#: ... and one who is there first leaves this long (s) after the reference does.
_HOLD_REACTION: tuple[float, float] = (0.1, 0.6)


def required_duration(subject: SubjectProfile, task: TaskInstance) -> float:
    """Time (s) this subject needs, at their nominal speed, to finish ``task`` and rest.

    A subject slower than the reference (``speed_factor < 1``) finishes after the task's
    reference does; pad the task (:func:`phri_intent.tasks.pad_task`) to this length to see
    them arrive. At a wait of the reference (``task.holds``, a round trip's far end) the
    person's delay there is counted at its longest (dwell or reaction).
    """
    still = task.duration - task.motion_end
    t_end = task.start_pause + subject.start_lag
    last = task.start_pause
    for stop, go in task.holds:  # a wait of the reference: the person syncs there
        t_end = max(
            go + _HOLD_REACTION[1], t_end + (stop - last) / subject.speed_factor + _HOLD_DWELL[1]
        )
        last = go
    return max(task.duration, t_end + (task.motion_end - last) / subject.speed_factor + still)


def _lowpass_noise(
    rng: np.random.Generator, n: int, dof: int, std: float, corner_hz: float, dt: float
) -> np.ndarray:
    """Stationary first-order low-pass (AR(1)) noise with the given std, shape (n, dof)."""
    a = float(np.exp(-2.0 * np.pi * corner_hz * dt))
    w = rng.standard_normal((n, dof))
    e0 = w[0] * std
    zi = (a * e0)[None, :]
    out = scipy.signal.lfilter([np.sqrt(1.0 - a * a) * std], [1.0, -a], w[1:], axis=0, zi=zi)[0]
    return np.concatenate([e0[None, :], out], axis=0)


def _smooth_noise(
    rng: np.random.Generator, n: int, dof: int, std: float, corner_hz: float, dt: float
) -> np.ndarray:
    """Smooth low-pass noise: white noise through three first-order lags, shape (n, dof).

    Three poles make its first difference smooth too (its derivative is used as a velocity).
    Scaled to the given stationary std and started after a warm-up, so it is stationary
    from the first sample.
    """
    a = float(np.exp(-2.0 * np.pi * corner_hz * dt))
    warm = int(np.ceil(10.0 / (1.0 - a)))
    b = [(1.0 - a) ** 3]
    den = np.poly([a, a, a])  # (1 - a q^-1)^3
    w = rng.standard_normal((n + warm, dof))
    y = scipy.signal.lfilter(b, den, w, axis=0)[warm:]
    impulse = scipy.signal.lfilter(b, den, np.eye(1, 20 * warm)[0])
    return y * (std / np.sqrt(np.sum(impulse**2)))


def _burst_train(
    rng: np.random.Generator, n: int, dt: float, amount: float, burst_s: float
) -> np.ndarray:
    """Pace factor of an intermittent mover, shape (n,), mean ~1.

    ``(1 - amount) + amount * g(t)``, where ``g`` is a train of bell-shaped (minimum-jerk
    speed profile) bursts, each of log-normal duration around ``burst_s`` followed by a
    pause of 0.2-1 times ``burst_s``, scaled so that every burst-plus-pause cycle averages
    1: the person keeps their mean pace but moves in submovements. The train starts at a
    random phase.
    """
    horizon = n * dt
    cycles = int(np.ceil(horizon / (0.5 * burst_s))) + 2
    # the phase first, then one (duration, pause) pair per cycle in time order, so that the
    # first cycles (and the first n samples) do not depend on the episode's length
    phase = rng.random()
    z = rng.standard_normal((cycles, 2))
    dur = burst_s * np.exp(0.3 * z[:, 0])
    gap = burst_s * (0.2 + 0.8 * scipy.special.ndtr(z[:, 1]))
    start = np.concatenate([[0.0], np.cumsum(dur + gap)[:-1]])
    start -= phase * (dur[0] + gap[0])
    t = np.arange(n) * dt
    k = np.clip(np.searchsorted(start, t, side="right") - 1, 0, cycles - 1)
    s = (t - start[k]) / dur[k]
    inside = (s >= 0.0) & (s < 1.0)
    g = np.where(inside, 30.0 * s**2 * (1.0 - s) ** 2 * (dur[k] + gap[k]) / dur[k], 0.0)
    return (1.0 - amount) + amount * g


@dataclass(frozen=True)
class Trial:
    """The per-episode draws of one subject on one task (documented on OperatorBatch)."""

    x_ref_h: np.ndarray  # (T, dof)
    xd_ref_h: np.ndarray  # (T, dof)
    K_h: float
    C_h: float
    grasp_time: float
    detour_start: float
    detour_end: float
    detour: np.ndarray  # (dof,)
    motor: np.ndarray  # (T, dof)
    sensor: np.ndarray  # (T, dof)


def _sync_at_holds(
    task: TaskInstance,
    tau: np.ndarray,
    rate: np.ndarray,
    integral: np.ndarray,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """The person's clock around the reference's waits (a round trip's far end).

    A person waits at the far end until the reference sets off back (plus a reaction), or,
    if they arrive after it has left, for a short dwell; then their own clock runs on from
    the reference's departure. So a laggard catches up at the turn, as adriano does (he
    arrives 6-7 s after his reference and leaves with it).
    """
    t = task.t
    for stop, go in task.holds:
        dwell, reaction = rng.uniform(*_HOLD_DWELL), rng.uniform(*_HOLD_REACTION)
        if tau[-1] < stop:
            break
        t_arrive = float(t[int(np.argmax(tau >= stop))])
        t_resume = max(go + reaction, t_arrive + dwell)
        after = go + np.maximum(0.0, integral - np.interp(t_resume, t, integral))
        waiting = (t >= t_arrive) & (t < t_resume)
        tau = np.where(t < t_arrive, tau, np.where(waiting, stop, after))
        rate = np.where(waiting, 0.0, rate)
    return tau, rate


def draw_trial(
    subject: SubjectProfile, task: TaskInstance, rng: np.random.Generator, obj: CarriedObject | None
) -> Trial:
    """Hidden intention, gains and noise of one episode (a fixed sequence of draws)."""
    t, dt, dof = task.t, task.dt, task.dof
    n = t.size
    v = subject.variability
    z = rng.standard_normal(9)
    k_h = subject.K_h * np.exp(v * z[0])
    c_h = subject.C_h * np.exp(v * z[1])
    delay = subject.reaction_delay * np.exp(v * z[2])
    margin = subject.detour_margin * np.exp(v * z[3])
    speed = subject.speed_factor * np.exp(0.5 * v * z[4])
    start_lag = subject.start_lag * np.exp(v * z[5])
    grasp = subject.grasp_delay * np.exp(v * z[6])
    ramp_scale = np.exp(0.5 * v * z[7])
    side_draw = rng.random()
    # One child stream per noise sequence, each filled in time order: the first n samples do
    # not depend on how long the (padded) episode is.
    r_timing, r_wander, r_motor, r_sensor, r_burst = rng.spawn(5)
    timing = _lowpass_noise(r_timing, n, 1, 1.0, _TIMING_HZ, dt)[:, 0]
    wander = _smooth_noise(r_wander, n, 2, subject.path_wander, _WANDER_HZ, dt)
    motor = _lowpass_noise(r_motor, n, dof, subject.motor_noise, subject.motor_noise_hz, dt)
    sensor = subject.sensor_noise * r_sensor.standard_normal((n, dof))
    if obj is not None:
        k_h *= obj.stiffness_scale
        c_h *= obj.stiffness_scale

    # The person's own clock tau(t) on the nominal timeline: still during the pause, waits
    # start_lag, then runs at a slowly modulated rate around speed_factor.
    jit = subject.timing_jitter
    rate = speed * np.exp(jit * timing - 0.5 * jit * jit)
    if subject.intermittency > 0:
        rate = rate * _burst_train(r_burst, n, dt, subject.intermittency, subject.burst_s)
    t_go = task.start_pause + start_lag
    # integral of the rate from t_go (trapezoidal; exact for a constant rate)
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1])) * dt])
    progress_time = np.maximum(0.0, integral - np.interp(t_go, t, integral))
    tau = np.minimum(t, task.start_pause) + progress_time
    rate = np.where(t >= t_go, rate, np.where(t < task.start_pause, 1.0, 0.0))
    if task.holds:
        tau, rate = _sync_at_holds(task, tau, rate, integral, rng.spawn(1)[0])
    # The person's path: the reference, or (a task made from a real trial) the recorded path.
    path = task.x_ref_r if task.x_path is None else task.x_path
    path_d = task.xd_ref_r if task.xd_path is None else task.xd_path
    x_plan = np.stack([np.interp(tau, t, path[:, j]) for j in range(dof)], axis=1)
    xd_plan = np.stack([np.interp(tau, t, path_d[:, j]) for j in range(dof)], axis=1)
    xd_plan *= rate[:, None]

    # Slow wander around the drawn path, faded in and out with the person's progress.
    progress = (tau - task.start_pause) / max(task.motion_end - task.start_pause, dt)
    env = (
        minimum_jerk(progress / _WANDER_FADE)[0] * minimum_jerk((1.0 - progress) / _WANDER_FADE)[0]
    )
    wander *= env[:, None]
    x_plan[:, :2] += wander
    # backward difference: causal, so it too does not depend on the episode's length
    xd_plan[:, :2] += np.diff(wander, axis=0, prepend=wander[:1]) / dt

    detour = np.zeros(dof)
    start = end = float("nan")
    obs = task.obstacle
    if obs is not None:
        if tau[-1] >= obs.t_pass:
            i_pass = int(np.argmax(tau >= obs.t_pass))
            t_pass = float(t[i_pass])  # when this person reaches the obstacle
        else:  # after the episode's end: extrapolate at their mean pace
            i_pass = n - 1
            t_pass = float(t[-1] + (obs.t_pass - tau[-1]) / speed)
        speed_at = float(np.linalg.norm(xd_plan[i_pass]))
        ramp_in, ramp_out, extra = (r * ramp_scale for r in DETOUR_STYLES[subject.detour_style])
        hold = 2.0 * obs.half_size / max(speed_at, 0.02) + extra
        full_from = t_pass - 0.5 * hold
        seen = obs.t_appear + delay
        start = max(full_from - ramp_in, seen)
        if start < t_pass + 0.5 * hold:  # else they saw it only once past it: no detour
            ramp_in = max(_MIN_RAMP, full_from - start)
            full_to = max(t_pass + 0.5 * hold, start + ramp_in)
            end = full_to + ramp_out
            side = (
                -np.sign(obs.offset)
                if abs(obs.offset) > 0.003
                else (1.0 if side_draw < 0.5 else -1.0)
            )
            detour = obs.normal * (obs.offset + side * (obs.half_size + margin))
            rise, rise_d, _ = minimum_jerk((t - start) / ramp_in)
            fall, fall_d, _ = minimum_jerk((t - full_to) / ramp_out)
            h = rise - fall
            hd = rise_d / ramp_in - fall_d / ramp_out
            x_plan = x_plan + h[:, None] * detour
            xd_plan = xd_plan + hd[:, None] * detour
        else:
            start = float("nan")
    return Trial(
        x_ref_h=x_plan,
        xd_ref_h=xd_plan,
        K_h=float(k_h),
        C_h=float(c_h),
        grasp_time=float(task.start_pause + grasp),
        detour_start=float(start),
        detour_end=float(end),
        detour=detour,
        motor=motor,
        sensor=sensor,
    )
