"""The episode: one trial of a person co-manipulating the robot, simulated or recorded.

Every reader (simulator, CSV folders, ROS bags, the project's Parquet datasets) returns
this one structure, so that windowing, training and evaluation never care where a
trial came from.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

#: Arrays every episode carries, with their unit, in storage order.
ARRAY_FIELDS: tuple[tuple[str, str], ...] = (
    ("x", "m"),  # measured tip position
    ("xd", "m/s"),  # measured tip velocity
    ("u_h", "N"),  # measured human force
    ("u_r", "N"),  # robot assistive effort (NaN where a log does not have it)
    ("x_ref_r", "m"),  # nominal robot reference (shown on the monitor)
    ("x_ref_h", "m"),  # ground-truth human intention (simulation only, else NaN)
)


class EpisodeError(ValueError):
    """An episode's arrays are malformed: wrong shape, wrong length or non-finite."""


@dataclass(frozen=True)
class EpisodeMeta:
    """Descriptive fields of an episode.

    Attributes:
        episode_id: Unique name inside a dataset (e.g. ``"sim-000012"``, ``"davide/trial_3"``).
        subject: Who guided the robot (simulated subject name or real person).
        trajectory: Nominal trajectory name (``linear``, ``curved``, ``sine``, ``eval``, or
            free text for real logs).
        controller: ``cgt``, ``imp``, ``mg`` or ``unknown``.
        seed: Seed of a simulated episode, None for recordings.
        source: ``sim``, ``csv``, ``bag`` or ``parquet``.
        obj: Co-carried object (``"panel"``) or None.
        predictor: Name of the predictor in the loop while it was recorded (``none`` if the
            controller took the nominal reference as the human's).
        path: File or folder it was read from, if any.
        robot_mass: Diagonal inertia M of the robot's impedance (kg, one per axis) when
            known: every simulated episode stores it (randomised robots and a co-carried
            object's mass included); None for recordings that do not say.
        robot_damping: Diagonal damping C (Ns/m, one per axis) when known, as ``robot_mass``.
    """

    episode_id: str
    subject: str = "unknown"
    trajectory: str = "unknown"
    controller: str = "unknown"
    seed: int | None = None
    source: str = "sim"
    obj: str | None = None
    predictor: str = "none"
    path: str | None = None
    robot_mass: tuple[float, ...] | None = None
    robot_damping: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        for name in ("robot_mass", "robot_damping"):
            value = getattr(self, name)
            if value is None:
                continue
            values = tuple(float(v) for v in value)  # a JSON list comes back as a tuple
            if not values or not all(np.isfinite(v) and v > 0 for v in values):
                raise ValueError(
                    f"episode {self.episode_id!r}: meta.{name} must be positive finite numbers "
                    f"(one per axis) or None, got {value!r}"
                )
            object.__setattr__(self, name, values)


@dataclass(frozen=True, eq=False)
class Episode:
    """One trial, sampled at (roughly) the 8 ms control period.

    Attributes:
        t: Sample times (s), shape (T,), strictly increasing.
        x: Tip position (m), shape (T, dof).
        xd: Tip velocity (m/s), shape (T, dof).
        u_h: Human force measured at the tip (N), shape (T, dof).
        u_r: Robot assistive effort (N), shape (T, dof); NaN when unknown.
        x_ref_r: Nominal robot reference (m), shape (T, dof).
        x_ref_h: Ground-truth human desired position (m), shape (T, dof); NaN when unknown
            (every real recording).
        meta: Descriptive fields.
    """

    t: np.ndarray
    x: np.ndarray
    xd: np.ndarray
    u_h: np.ndarray
    u_r: np.ndarray
    x_ref_r: np.ndarray
    x_ref_h: np.ndarray
    meta: EpisodeMeta = field(default_factory=lambda: EpisodeMeta("episode"))

    def __post_init__(self) -> None:
        where = f"episode {self.meta.episode_id!r}" + (
            f" ({self.meta.path})" if self.meta.path else ""
        )
        t = np.asarray(self.t, dtype=np.float64)
        if t.ndim != 1 or t.size < 2:
            raise EpisodeError(f"{where}: field 't' must be 1-D with >= 2 samples, got {t.shape}")
        if not np.all(np.isfinite(t)):
            raise EpisodeError(f"{where}: field 't' has non-finite times")
        if np.any(np.diff(t) <= 0):
            i = int(np.argmax(np.diff(t) <= 0))
            raise EpisodeError(
                f"{where}: field 't' must increase strictly; sample {i + 1} "
                f"({t[i + 1]!r} s) does not come after sample {i} ({t[i]!r} s)"
            )
        object.__setattr__(self, "t", t)
        dof = np.asarray(self.x).shape[-1] if np.asarray(self.x).ndim == 2 else -1
        for name, unit in ARRAY_FIELDS:
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != (t.size, dof) or dof < 1:
                raise EpisodeError(
                    f"{where}: field {name!r} ({unit}) must have shape ({t.size}, dof) with the "
                    f"dof of 'x', got {a.shape}"
                )
            object.__setattr__(self, name, a)

    @property
    def dof(self) -> int:
        """Number of Cartesian degrees of freedom."""
        return int(self.x.shape[1])

    def __len__(self) -> int:
        return int(self.t.size)

    @property
    def duration(self) -> float:
        """Length of the trial (s)."""
        return float(self.t[-1] - self.t[0])

    @property
    def has_intention(self) -> bool:
        """True where the ground-truth human intention is known (simulated episodes)."""
        return bool(np.all(np.isfinite(self.x_ref_h)))

    def check_finite(self, fields: tuple[str, ...] = ("x", "xd", "u_h", "x_ref_r")) -> None:
        """Raise :class:`EpisodeError` naming the first field and sample that is NaN or inf.

        Args:
            fields: The arrays that must be finite (the predictor's inputs by default).
        """
        for name in fields:
            a = getattr(self, name)
            bad = ~np.isfinite(a)
            if bad.any():
                row, col = (int(v) for v in np.argwhere(bad)[0])
                raise EpisodeError(
                    f"episode {self.meta.episode_id!r}"
                    + (f" ({self.meta.path})" if self.meta.path else "")
                    + f": field {name!r} has {int(bad.sum())} non-finite values, first at sample "
                    f"{row} (t={self.t[row]:.3f} s), axis {col}: {a[row, col]!r}; "
                    "expected finite numbers"
                )

    def slice(self, start: int, stop: int) -> Episode:
        """The samples ``start:stop`` as a new episode with the same metadata."""
        return replace(
            self,
            t=self.t[start:stop],
            x=self.x[start:stop],
            xd=self.xd[start:stop],
            u_h=self.u_h[start:stop],
            u_r=self.u_r[start:stop],
            x_ref_r=self.x_ref_r[start:stop],
            x_ref_h=self.x_ref_h[start:stop],
        )

    def with_meta(self, **changes: object) -> Episode:
        """A copy whose metadata has the given fields replaced."""
        return replace(self, meta=replace(self.meta, **changes))  # type: ignore[arg-type]


def axis_names(dof: int) -> tuple[str, ...]:
    """Names of the Cartesian axes for ``dof`` (2: x, y; 3: x, y, z; 6: + roll, pitch, yaw)."""
    names = ("x", "y", "z", "roll", "pitch", "yaw")
    if not 1 <= dof <= 6:
        raise ValueError(f"dof must be between 1 and 6, got {dof}")
    return names[:dof]
