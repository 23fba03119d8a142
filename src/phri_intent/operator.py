"""The simulated person: hidden intention, arm dynamics (eq. 12), subjects and carried objects.

The person (paper II-B, III-A) watches the nominal reference on the monitor and follows it
with their own timing (a subject may run ahead of it or lag behind, and their pace wanders
slowly), wandering a little around the drawn line. When the obstacle appears, after a
reaction delay, they bend their desired path smoothly around it with their own margin and
then come back to the path. This desired trajectory ``x_ref_h`` is the ground-truth human
intention; the robot never sees it. Gains, delays, margin and speed vary from trial to trial
around the subject's values (``variability``). Calibration against the real recordings:
``docs/calibration.md``.

The arm acts on the robot tip as a spring-damper around the desired motion, eq. 12 with the
physical sign::

    u_h = K_h (x_ref_h - x) + C_h (xd_ref_h - xd)

The paper prints ``-C_h xd - K_h (x_ref_h - x) = u_h``, whose spring pushes *away* from the
desired position (a person could never track with it), so the stiffness sign is flipped.
Damping acts on the velocity error rather than on the absolute velocity: the person tracks
a moving target, and a damper on the absolute velocity would brake every planned motion
(the force would oppose the motion at constant speed), whereas the real recordings show a
force along the motion while davide follows the reference. The commanded force then goes
through a smooth saturation at the subject's ``max_force`` and a first-order muscle
activation lag, and low-pass (coloured) motor noise is added to it. The F/T sensor adds
white noise, and its driver may low-pass what it reports (``sensor_lowpass_hz``; the robot
reads the filtered force). Before the person takes hold of the handle (``grasp_delay`` after
the reference starts) the sensor reads exactly zero, as in the real logs (the driver's dead
band).

With a carried object (Case III: the 106 x 82 cm panel, held by the person at its far edge)
the hand force reaches the sensor through the panel, low-pass filtered by its compliance
(``transmission_tau``), the person holds it less stiffly (``stiffness_scale``), and the
sensor also measures the panel's inertial force ``-m_obj xdd``. That last term is how the
panel's mass loads the admittance-controlled robot; nothing else needs to model it.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import MISSING, asdict, dataclass, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import scipy.signal
import scipy.special

from phri_intent.tasks import TaskInstance, minimum_jerk

#: Detour styles: (ramp into the detour (s), ramp back to the path (s), extra time held at
#: full deviation (s)), before the per-trial spread.
DETOUR_STYLES: dict[str, tuple[float, float, float]] = {
    "smooth": (1.6, 1.6, 0.0),
    "sharp": (0.8, 0.9, 0.0),
    "wide": (2.2, 2.4, 0.6),
}

#: Shortest ramp into a detour (s), used when the obstacle is seen late.
_MIN_RAMP = 0.3
#: Corner frequency of the slow timing modulation (Hz).
_TIMING_HZ = 0.15
#: Corner frequency of the path wander (Hz).
_WANDER_HZ = 0.3
#: Fraction of the motion over which the wander fades in and out.
_WANDER_FADE = 0.1

#: Allowed range (inclusive) of every numeric SubjectProfile field, with its unit.
_SUBJECT_RANGES: dict[str, tuple[float, float, str]] = {
    "K_h": (1.0, 1.0e4, "N/m"),
    "C_h": (0.0, 1.0e3, "N s/m"),
    "reaction_delay": (0.0, 3.0, "s"),
    "speed_factor": (0.2, 3.0, ""),
    "start_lag": (0.0, 5.0, "s"),
    "grasp_delay": (0.0, 5.0, "s"),
    "timing_jitter": (0.0, 1.0, ""),
    "detour_margin": (0.0, 0.5, "m"),
    "path_wander": (0.0, 0.2, "m"),
    "motor_noise": (0.0, 50.0, "N"),
    "motor_noise_hz": (0.01, 50.0, "Hz"),
    "sensor_noise": (0.0, 10.0, "N"),
    "activation_tau": (0.0, 1.0, "s"),
    "max_force": (1.0, 500.0, "N"),
    "variability": (0.0, 1.0, ""),
    "intermittency": (0.0, 1.0, ""),
    "burst_s": (0.1, 5.0, "s"),
    "sensor_lowpass_hz": (0.0, 1000.0, "Hz"),
}


def _check_range(owner: str, name: str, value: object, lo: float, hi: float, unit: str) -> float:
    """Return ``value`` as float if it is a real number in [lo, hi], else raise ValueError."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{owner}.{name} must be a number, got {value!r}")
    v = float(value)
    if not (np.isfinite(v) and lo <= v <= hi):
        u = f" {unit}" if unit else ""
        raise ValueError(f"{owner}.{name} must be in [{lo:g}, {hi:g}]{u}, got {value!r}")
    return v


@dataclass(frozen=True)
class SubjectProfile:
    """How one (simulated) person moves and pushes.

    Attributes:
        name: Registry name.
        description: One line on who this is.
        K_h: Arm stiffness around the desired position (N/m), eq. 12.
        C_h: Arm damping on the velocity error (N s/m), eq. 12.
        reaction_delay: Time from the obstacle appearing to the start of the detour (s).
        speed_factor: Speed relative to the nominal timing (1: on time; < 1 lags behind).
        start_lag: Delay of the person's start after the reference starts (s).
        grasp_delay: Time after the reference starts at which the hand takes hold (s);
            the sensor reads zero before.
        timing_jitter: Relative spread of the slow (0.15 Hz) modulation of the person's
            speed; they run ahead and fall behind by this fraction.
        detour_margin: Clearance kept from the obstacle's edge (m).
        detour_style: ``smooth``, ``sharp`` or ``wide`` (:data:`DETOUR_STYLES`).
        path_wander: Standard deviation of the slow (0.3 Hz) wander of the person's desired
            path around the drawn one while they move (m): nobody follows a line exactly.
        motor_noise: Standard deviation of the coloured force noise of the arm (N).
        motor_noise_hz: Corner frequency of that noise (Hz).
        sensor_noise: Standard deviation of the white F/T sensor noise (N).
        activation_tau: Time constant of the muscle activation lag (s).
        max_force: Force the person saturates at (N), smoothly:
            ``|u| -> |u| / sqrt(1 + (|u| / max_force)^2)``.
        variability: Trial-to-trial relative spread (log-normal) of the gains, delays,
            margin and speed.
        intermittency: Fraction of the person's pace that comes in bursts (0: smooth, the
            default; 1: they stop between bursts). People track intermittently, in
            submovements of bell-shaped speed; adriano's logs move in stop-and-go bursts of
            about half a second, with accelerations 2-3x those of a smooth follower.
            Optional in a TOML profile.
        burst_s: Mean duration of one burst (s); the pause after it lasts 0.2-1 times that.
            Optional in a TOML profile.
        sensor_lowpass_hz: Corner frequency (Hz) of the first-order low-pass the F/T
            sensor's driver applies to the force it reports, noise included, before the
            robot's admittance reads it (discrete pole ``exp(-2 pi f_c dt)``); 0 (the
            default): none. The real recordings' force is low-passed upstream with a pole of
            0.529 per 8 ms (f_c = 12.7 Hz), and their velocity is as smooth as that force
            driving the admittance makes it (``docs/calibration.md``, "Rollout baselines").
            Optional in a TOML profile.
    """

    name: str
    description: str
    K_h: float
    C_h: float
    reaction_delay: float
    speed_factor: float
    start_lag: float
    grasp_delay: float
    timing_jitter: float
    detour_margin: float
    detour_style: str
    path_wander: float
    motor_noise: float
    motor_noise_hz: float
    sensor_noise: float
    activation_tau: float
    max_force: float
    variability: float
    intermittency: float = 0.0
    burst_s: float = 0.6
    sensor_lowpass_hz: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ValueError(f"SubjectProfile.name must be a non-empty string, got {self.name!r}")
        if not isinstance(self.description, str):
            raise ValueError(
                f"SubjectProfile.description must be a string, got {self.description!r}"
            )
        if self.detour_style not in DETOUR_STYLES:
            raise ValueError(
                f"SubjectProfile.detour_style must be one of {', '.join(DETOUR_STYLES)}, got "
                f"{self.detour_style!r}"
            )
        for key, (lo, hi, unit) in _SUBJECT_RANGES.items():
            v = _check_range(
                f"SubjectProfile({self.name!r})", key, getattr(self, key), lo, hi, unit
            )
            object.__setattr__(self, key, v)

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        """All field names (a TOML profile may leave out the :meth:`optional_keys`)."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def optional_keys(cls) -> tuple[str, ...]:
        """Fields with a default, which a TOML profile may leave out."""
        return tuple(f.name for f in fields(cls) if f.default is not MISSING)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, where: str = "subject profile") -> SubjectProfile:
        """Build from a mapping with exactly the fields of this class.

        Args:
            d: Field name -> value.
            where: What the mapping came from, for error messages.

        Raises:
            ValueError: A key is missing or unknown (naming it and the allowed keys), or a
                value is out of range.
        """
        allowed = cls.keys()
        unknown = sorted(set(d) - set(allowed))
        if unknown:
            raise ValueError(
                f"{where}: unknown key(s) {', '.join(unknown)}; allowed keys: {', '.join(allowed)}"
            )
        required = [k for k in allowed if k not in cls.optional_keys()]
        missing = [k for k in required if k not in d]
        if missing:
            raise ValueError(
                f"{where}: missing key(s) {', '.join(missing)}; required keys: "
                f"{', '.join(required)} (optional: {', '.join(cls.optional_keys())})"
            )
        try:
            return cls(**dict(d))
        except ValueError as err:
            raise ValueError(f"{where}: {err}") from None

    @classmethod
    def from_toml(cls, path: str | Path) -> SubjectProfile:
        """Read a profile from a TOML file of top-level ``key = value`` lines.

        Raises:
            ValueError: Unreadable TOML, a missing or unknown key, or a bad value; the
                message names the file.
        """
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except OSError as err:
            raise ValueError(f"cannot read subject profile {p}: {err}") from None
        except tomllib.TOMLDecodeError as err:
            raise ValueError(f"subject profile {p} is not valid TOML: {err}") from None
        return cls.from_dict(data, where=f"subject profile {p}")

    def to_toml(self) -> str:
        """The profile as TOML text that :meth:`from_toml` reads back to an equal profile."""
        lines = []
        for key, value in asdict(self).items():
            if isinstance(value, str):
                lines.append(f"{key} = {_toml_string(value)}")
            else:
                lines.append(f"{key} = {float(value)!r}")
        return "\n".join(lines) + "\n"

    def save(self, path: str | Path) -> None:
        """Write :meth:`to_toml` to ``path``."""
        Path(path).write_text(self.to_toml(), encoding="utf-8")


def _toml_string(s: str) -> str:
    """A TOML basic string."""
    escaped = s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{escaped}"'


@dataclass(frozen=True)
class CarriedObject:
    """An object co-carried by the robot (rigidly, at the F/T sensor) and the person.

    Attributes:
        name: Registry name.
        mass: Mass (kg); the sensor measures its inertial force ``-mass * xdd``. Keep it
            below the robot's impedance inertia, since the simulator feeds back the last
            step's acceleration.
        size: Length and width of the object (m).
        grasp_offset: Distance from the sensor to where the person holds it (m).
        transmission_tau: Time constant of the first-order lag with which the hand force
            reaches the sensor through the object's compliance (s).
        stiffness_scale: Factor on the person's K_h and C_h when holding the object instead
            of the handle at the tip.
    """

    name: str
    mass: float
    size: tuple[float, float]
    grasp_offset: float
    transmission_tau: float
    stiffness_scale: float

    def __post_init__(self) -> None:
        owner = f"CarriedObject({self.name!r})"
        if not isinstance(self.name, str) or not self.name.strip():
            raise ValueError(f"CarriedObject.name must be a non-empty string, got {self.name!r}")
        object.__setattr__(self, "mass", _check_range(owner, "mass", self.mass, 0.0, 50.0, "kg"))
        size = tuple(self.size)
        if len(size) != 2:
            raise ValueError(f"{owner}.size must be (length, width) in m, got {self.size!r}")
        object.__setattr__(
            self,
            "size",
            tuple(_check_range(owner, "size", v, 1e-3, 10.0, "m") for v in size),
        )
        for key, lo, hi, unit in (
            ("grasp_offset", 0.0, 10.0, "m"),
            ("transmission_tau", 0.0, 2.0, "s"),
            ("stiffness_scale", 0.01, 2.0, ""),
        ):
            object.__setattr__(
                self, key, _check_range(owner, key, getattr(self, key), lo, hi, unit)
            )


#: Carried objects by name. The panel of Case III (106 x 82 cm): an aluminium composite
#: sheet of about 3 kg, held by the person at its far edge.
OBJECTS: dict[str, CarriedObject] = {
    "panel": CarriedObject(
        name="panel",
        mass=3.0,
        size=(1.06, 0.82),
        grasp_offset=1.06,
        transmission_tau=0.12,
        stiffness_scale=0.6,
    ),
}


def get_object(name: str) -> CarriedObject:
    """The registered object ``name``; ValueError listing the names if unknown."""
    if name not in OBJECTS:
        raise ValueError(f"unknown object {name!r}; allowed: {', '.join(sorted(OBJECTS))}")
    return OBJECTS[name]


def _load_builtin_subjects() -> dict[str, SubjectProfile]:
    """Read the profiles shipped in ``phri_intent/subjects/*.toml``, ``base`` first."""
    folder = resources.files("phri_intent") / "subjects"
    out: dict[str, SubjectProfile] = {}
    for entry in sorted(folder.iterdir(), key=lambda e: (e.name != "base.toml", e.name)):
        if not entry.name.endswith(".toml"):
            continue
        with resources.as_file(entry) as path:
            profile = SubjectProfile.from_toml(path)
        if profile.name != entry.name[: -len(".toml")]:
            raise ValueError(f"subject profile {entry.name} names itself {profile.name!r}")
        out[profile.name] = profile
    return out


#: Simulated subjects by name: ``base`` (davide-like; trains the base model) and five
#: transfer subjects for Case II.
SUBJECTS: dict[str, SubjectProfile] = _load_builtin_subjects()


def get_subject(name: str) -> SubjectProfile:
    """The registered subject ``name``; ValueError listing the names if unknown."""
    if name not in SUBJECTS:
        raise ValueError(f"unknown subject {name!r}; allowed: {', '.join(SUBJECTS)}")
    return SUBJECTS[name]


#: A person who reaches the far end of a round trip after the reference has left it stays
#: there this long (s) before they come back ...
_HOLD_DWELL: tuple[float, float] = (0.3, 1.5)
#: ... and one who is there first leaves this long (s) after the reference does.
_HOLD_REACTION: tuple[float, float] = (0.1, 0.6)


def follow_recording(subject: SubjectProfile) -> SubjectProfile:
    """The subject as the person of a task made from a recorded trial.

    A recorded path (:func:`phri_intent.tasks.task_from_episode`) already has the recorded
    person's pace, start and stop-and-go bursts, so the simulated person runs on the
    recording's clock (``speed_factor`` 1, no start lag, no bursts of their own), keeping
    their arm (gains, lag, noise, timing jitter) and taking hold of the handle within 0.1 s.
    """
    return replace(
        subject,
        speed_factor=1.0,
        start_lag=0.0,
        intermittency=0.0,
        grasp_delay=min(subject.grasp_delay, 0.1),
    )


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


class OperatorModel(Protocol):
    """What the simulator needs from an operator: the intention and the measured force."""

    x_ref_h: np.ndarray
    xd_ref_h: np.ndarray

    def force(self, i: int, x: np.ndarray, xd: np.ndarray, xdd: np.ndarray) -> np.ndarray:
        """Force the F/T sensor measures at step ``i`` (N), (B, dof)."""
        ...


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


def _decay(tau: float, dt: float) -> float:
    """Pole of the exact first-order lag with time constant ``tau`` (0 for no lag)."""
    return float(np.exp(-dt / tau)) if tau > 0 else 0.0


@dataclass(frozen=True)
class _Trial:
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


def _draw_trial(
    subject: SubjectProfile, task: TaskInstance, rng: np.random.Generator, obj: CarriedObject | None
) -> _Trial:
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
    return _Trial(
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


class OperatorBatch:
    """B simulated people, one per episode, stepped together by the simulator.

    Everything that does not depend on the robot state is drawn in :meth:`create`;
    :meth:`force` then costs a few numpy operations on (B, dof) arrays per step.

    Attributes:
        subjects: The B subject profiles.
        obj: The carried object, or None.
        dt: Sample period (s).
        x_ref_h: (B, T, dof) desired position of each person, the ground-truth intention (m).
        xd_ref_h: (B, T, dof) its velocity (m/s).
        K_h: (B,) stiffness of each trial (N/m), after the per-trial spread and the object.
        C_h: (B,) damping of each trial (N s/m).
        grasp_time: (B,) time the hand takes hold (s); the force is zero before.
        detour_start: (B,) time the person starts bending around the obstacle (s); NaN if no
            detour.
        detour_end: (B,) time they are back on their path (s); NaN if no detour.
        detour: (B, dof) full displacement of the detour (m); zero if none.
    """

    def __init__(
        self,
        subjects: Sequence[SubjectProfile],
        trials: Sequence[_Trial],
        obj: CarriedObject | None,
        dt: float,
    ) -> None:
        """Use :meth:`create`."""
        self.subjects = tuple(subjects)
        self.obj = obj
        self.dt = float(dt)
        self.x_ref_h = np.stack([tr.x_ref_h for tr in trials])
        self.xd_ref_h = np.stack([tr.xd_ref_h for tr in trials])
        self.K_h = np.array([tr.K_h for tr in trials])
        self.C_h = np.array([tr.C_h for tr in trials])
        self.grasp_time = np.array([tr.grasp_time for tr in trials])
        self.detour_start = np.array([tr.detour_start for tr in trials])
        self.detour_end = np.array([tr.detour_end for tr in trials])
        self.detour = np.stack([tr.detour for tr in trials])
        b, n, dof = self.x_ref_h.shape
        t = np.arange(n) * self.dt
        contact = (t[None, :] >= self.grasp_time[:, None] - 1e-9).astype(np.float64)  # (B, T)
        # Step-major (T, B, ...) copies so that force() slices contiguous rows.
        k = self.K_h[:, None, None]
        c = self.C_h[:, None, None]
        motor = np.stack([tr.motor for tr in trials])
        drive = k * self.x_ref_h + c * self.xd_ref_h + motor
        self._drive = np.ascontiguousarray(np.transpose(drive, (1, 0, 2)))
        self._contact = np.ascontiguousarray(contact.T[:, :, None])  # (T, B, 1)
        sensor = np.stack([tr.sensor for tr in trials]) * contact[:, :, None]
        self._sensor = np.ascontiguousarray(np.transpose(sensor, (1, 0, 2)))
        self._k = self.K_h[:, None]
        self._c = self.C_h[:, None]
        self._inv_fmax2 = 1.0 / np.array([s.max_force for s in self.subjects])[:, None] ** 2
        self._a_act = np.array([_decay(s.activation_tau, self.dt) for s in self.subjects])[:, None]
        self._a_obj = _decay(obj.transmission_tau, self.dt) if obj is not None else 0.0
        self._mass = obj.mass if obj is not None else 0.0
        # the sensor driver's low-pass, per episode (pole 0: none)
        self._a_sens = np.array(
            [
                _decay(1.0 / (2.0 * np.pi * s.sensor_lowpass_hz), self.dt)
                if s.sensor_lowpass_hz > 0
                else 0.0
                for s in self.subjects
            ]
        )[:, None]
        self._filter_sensor = bool(np.any(self._a_sens > 0.0))
        self._y_sens = np.zeros((b, dof))
        self._shape = (b, dof)
        self._n = n
        self._y_act = np.zeros((b, dof))
        self._y_obj = np.zeros((b, dof))
        self._next = 0

    @classmethod
    def create(
        cls,
        subjects: Sequence[SubjectProfile],
        tasks: Sequence[TaskInstance],
        rngs: Sequence[np.random.Generator],
        obj: CarriedObject | None = None,
    ) -> OperatorBatch:
        """Draw B people, one per (subject, task, rng).

        Args:
            subjects: B subject profiles (may repeat).
            tasks: B tasks with equal length T, dof and dt (pad with
                :func:`phri_intent.tasks.pad_task`).
            rngs: B generators; episode b draws only from ``rngs[b]``, so an episode does not
                depend on the others in the batch.
            obj: Object co-carried by everyone in the batch, or None.

        Returns:
            The batch.

        Raises:
            ValueError: Lengths differ, the batch is empty, or the tasks differ in T, dof or dt.
        """
        n_b = len(subjects)
        if n_b == 0:
            raise ValueError("OperatorBatch.create needs at least one episode, got none")
        if len(tasks) != n_b or len(rngs) != n_b:
            raise ValueError(
                f"OperatorBatch.create needs one task and one rng per subject: got "
                f"{n_b} subjects, {len(tasks)} tasks, {len(rngs)} rngs"
            )
        first = tasks[0]
        for b, task in enumerate(tasks):
            if len(task) != len(first):
                lengths = sorted({len(tk) for tk in tasks})
                raise ValueError(
                    f"OperatorBatch.create needs tasks of equal length T; task {b} "
                    f"({task.name!r}) has {len(task)} samples, task 0 has {len(first)} "
                    f"(lengths {lengths}); pad them with phri_intent.tasks.pad_task"
                )
            if task.dof != first.dof:
                raise ValueError(
                    f"task {b} has dof {task.dof}, task 0 has {first.dof}; they must match"
                )
            if not np.isclose(task.dt, first.dt):
                raise ValueError(f"task {b} has dt {task.dt} s, task 0 has {first.dt} s")
        for b, s in enumerate(subjects):
            if not isinstance(s, SubjectProfile):
                raise ValueError(f"subjects[{b}] must be a SubjectProfile, got {type(s).__name__}")
        trials = [
            _draw_trial(s, tk, r, obj) for s, tk, r in zip(subjects, tasks, rngs, strict=True)
        ]
        return cls(subjects, trials, obj, first.dt)

    @property
    def batch_size(self) -> int:
        """Number of episodes B."""
        return self._shape[0]

    def force(self, i: int, x: np.ndarray, xd: np.ndarray, xdd: np.ndarray) -> np.ndarray:
        """The force the robot's F/T sensor measures at step ``i`` (N).

        The muscle and object lags are filters with state, so call this once per step in
        order, ``i = 0, 1, ..., T - 1``; calling with ``i = 0`` starts over.

        Args:
            i: Step index.
            x: (B, dof) tip position at step i (m).
            xd: (B, dof) tip velocity at step i (m/s).
            xdd: (B, dof) tip acceleration of the last step (m/s^2).

        Returns:
            (B, dof) measured human force (N).

        Raises:
            ValueError: A step out of order or beyond T, or arrays of the wrong shape.
        """
        if not 0 <= i < self._n:
            raise ValueError(f"step {i} is outside the episodes: 0 <= i < T = {self._n}")
        if i == 0:
            self._y_act[:] = 0.0
            self._y_obj[:] = 0.0
            self._y_sens[:] = 0.0
        elif i != self._next:
            raise ValueError(
                f"OperatorBatch.force must be called for steps 0, 1, 2, ... in order; expected "
                f"step {self._next} (or 0 to start over), got {i}"
            )
        if x.shape != self._shape or xd.shape != self._shape or xdd.shape != self._shape:
            raise ValueError(
                f"x, xd, xdd must have shape (B, dof) = {self._shape}, got {x.shape}, "
                f"{xd.shape}, {xdd.shape}"
            )
        self._next = i + 1
        # eq. 12 with the physical sign: K_h (x_ref_h - x) + C_h (xd_ref_h - xd) + noise
        u = (self._drive[i] - self._k * x - self._c * xd) * self._contact[i]
        # smooth saturation of the magnitude at max_force: |u| -> |u| / sqrt(1 + |u|^2/fmax^2)
        # (sqrt and division are correctly rounded, so the result does not depend on B)
        u /= np.sqrt(1.0 + np.sum(u * u, axis=1, keepdims=True) * self._inv_fmax2)
        y = self._y_act
        y *= self._a_act
        y += (1.0 - self._a_act) * u
        if self._a_obj > 0.0 or self._mass > 0.0:
            y2 = self._y_obj
            y2 *= self._a_obj
            y2 += (1.0 - self._a_obj) * y
            measured = y2 - self._mass * xdd + self._sensor[i]
        else:
            measured = y + self._sensor[i]
        if not self._filter_sensor:
            return measured
        # the sensor driver's first-order low-pass, from rest at step 0
        ys = self._y_sens
        ys *= self._a_sens
        ys += (1.0 - self._a_sens) * measured
        return ys.copy()
