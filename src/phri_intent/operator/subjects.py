"""Simulated subjects: the :class:`SubjectProfile` of one person and the TOML registry.

The profiles shipped with the package live in ``phri_intent/operator/profiles/*.toml``
(:data:`SUBJECTS`, ``base`` first); :meth:`SubjectProfile.from_toml` reads any other.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import MISSING, asdict, dataclass, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

#: Detour styles: (ramp into the detour (s), ramp back to the path (s), extra time held at
#: full deviation (s)), before the per-trial spread.
DETOUR_STYLES: dict[str, tuple[float, float, float]] = {
    "smooth": (1.6, 1.6, 0.0),
    "sharp": (0.8, 0.9, 0.0),
    "wide": (2.2, 2.4, 0.6),
}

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
    "sensor_rate_hz": (0.0, 10000.0, "Hz"),
}


def check_range(owner: str, name: str, value: object, lo: float, hi: float, unit: str) -> float:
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
        sensor_rate_hz: Rate (Hz) at which the F/T sensor samples; the loop reads its
            latest sample, so below the loop rate some steps repeat the previous force
            exactly (:mod:`phri_intent.operator.sensor`; the recordings: about 100 Hz into
            the 125 Hz loop, 20 % repeats). 0 (the default): a new sample every step.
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
    sensor_rate_hz: float = 0.0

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
            v = check_range(f"SubjectProfile({self.name!r})", key, getattr(self, key), lo, hi, unit)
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


def _load_builtin_subjects() -> dict[str, SubjectProfile]:
    """Read the profiles shipped in ``phri_intent/operator/profiles/*.toml``, ``base`` first."""
    folder = resources.files("phri_intent.operator") / "profiles"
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
