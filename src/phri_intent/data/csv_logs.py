"""Reading recorded trials: one folder of per-topic CSV files, exported from a rosbag.

A trial folder holds one CSV per ROS topic (``current_pose.csv``, ``current_velocity.csv``,
``human_wrench.csv``, ``robot_ref_pos.csv``). Each starts with ``Time`` (the receive time,
s) and ``header.seq``, then the flattened message fields (``header.stamp.secs``,
``pose.position.x``, ``twist.linear.x``, ``wrench.force.x``, ...).

The topics are aligned **on time onto the pose timestamps**, never on row number: each
other topic is linearly interpolated at the pose times, and pose times beyond a topic's
first or last sample take that sample's value. How far that had to reach is returned in an
:class:`AlignmentReport`. The same mapping and alignment serve the ROS bag reader
(:mod:`phri_intent.data.bags`), since a bag's message fields have the same dotted names.

Time source: by default the message header stamps (``time_source="header"``). In the
project's recordings the four topics of one control step carry the same header stamp,
so the alignment is exact, while receive times (``Time``) drift by up to ~7 ms between
topics and can be 4 us apart. ``time_source="receive"`` uses the ``Time`` column.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from phri_intent.data import plausibility
from phri_intent.data.episode import Episode, EpisodeError, EpisodeMeta
from phri_intent.data.plausibility import PlausibilityLimits

#: Episode fields a mapping fills, in order.
MAPPED_FIELDS: tuple[str, ...] = ("x", "xd", "u_h", "x_ref_r")
TIME_SOURCES: tuple[str, ...] = ("header", "receive")


class LogFormatError(ValueError):
    """A recorded log (CSV trial folder or ROS bag) cannot be read as an episode."""


@dataclass(frozen=True)
class ChannelSpec:
    """Where one episode field comes from: a topic / CSV file and its message fields.

    Attributes:
        topic: ROS topic name (used for bags), e.g. ``"/current_pose"``.
        file: CSV file name inside a trial folder (used for CSV logs), e.g.
            ``"current_pose.csv"``.
        fields: Flattened message fields, one per axis in axis order (x, y, z, ...), e.g.
            ``("pose.position.x", "pose.position.y")``.
        quaternion: Optional ``(x, y, z, w)`` quaternion fields; when given, the orientation
            is converted to roll, pitch, yaw (rad, fixed-axis XYZ as ROS' RPY, unwrapped
            over time) and appended after ``fields``.
    """

    topic: str
    file: str
    fields: tuple[str, ...]
    quaternion: tuple[str, str, str, str] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "fields", tuple(self.fields))
        if self.quaternion is not None:
            q = tuple(self.quaternion)
            if len(q) != 4 or not all(isinstance(s, str) and s for s in q):
                raise ValueError(
                    f"quaternion must name 4 fields (x, y, z, w), got {self.quaternion!r}"
                )
            object.__setattr__(self, "quaternion", q)
        if not isinstance(self.topic, str) or not self.topic:
            raise ValueError(f"topic must be a non-empty string, got {self.topic!r}")
        if not isinstance(self.file, str) or not self.file or "/" in self.file:
            raise ValueError(f"file must be a plain CSV file name, got {self.file!r}")
        if not all(isinstance(s, str) and s for s in self.fields):
            raise ValueError(f"fields must be non-empty strings, got {self.fields!r}")
        if self.n_axes < 1:
            raise ValueError("a channel needs at least one field or a quaternion")

    @property
    def n_axes(self) -> int:
        """Number of axes this channel yields (fields, plus 3 for a quaternion)."""
        return len(self.fields) + (3 if self.quaternion is not None else 0)

    @property
    def columns(self) -> tuple[str, ...]:
        """Every message field read (axis fields, then quaternion fields)."""
        return self.fields + (self.quaternion or ())


@dataclass(frozen=True)
class TopicMapping:
    """Which topic / file and which fields give x, xd, u_h and x_ref_r.

    The default is the project's planar (x, y) setup; :meth:`six_dof` adds z and the
    orientation / angular velocity / torque. Load one from TOML with :meth:`from_toml`.

    Attributes:
        x: Measured tip pose (m, and rad for orientation).
        xd: Measured tip velocity (m/s, rad/s).
        u_h: Human wrench at the F/T sensor (N, N m).
        x_ref_r: Nominal robot reference pose (m, rad).
        time_source: ``"header"`` (message header stamps) or ``"receive"`` (the CSV ``Time``
            column / the bag's receive time).
    """

    x: ChannelSpec = field(
        default_factory=lambda: ChannelSpec(
            "/current_pose", "current_pose.csv", ("pose.position.x", "pose.position.y")
        )
    )
    xd: ChannelSpec = field(
        default_factory=lambda: ChannelSpec(
            "/current_velocity", "current_velocity.csv", ("twist.linear.x", "twist.linear.y")
        )
    )
    u_h: ChannelSpec = field(
        default_factory=lambda: ChannelSpec(
            "/human_wrench", "human_wrench.csv", ("wrench.force.x", "wrench.force.y")
        )
    )
    x_ref_r: ChannelSpec = field(
        default_factory=lambda: ChannelSpec(
            "/robot_ref_pos", "robot_ref_pos.csv", ("pose.position.x", "pose.position.y")
        )
    )
    time_source: str = "header"

    def __post_init__(self) -> None:
        for name in MAPPED_FIELDS:
            if not isinstance(getattr(self, name), ChannelSpec):
                raise ValueError(
                    f"mapping field {name!r} must be a ChannelSpec, got {getattr(self, name)!r}"
                )
        dofs = {name: getattr(self, name).n_axes for name in MAPPED_FIELDS}
        if len(set(dofs.values())) != 1:
            raise ValueError(f"every mapped field must have the same number of axes, got {dofs}")
        if not 1 <= self.dof <= 6:
            raise ValueError(f"a mapping must give 1 to 6 axes, got {self.dof}")
        if self.time_source not in TIME_SOURCES:
            raise ValueError(f"time_source must be one of {TIME_SOURCES}, got {self.time_source!r}")

    @property
    def dof(self) -> int:
        """Degrees of freedom the mapping yields."""
        return self.x.n_axes

    def channel(self, name: str) -> ChannelSpec:
        """The channel of episode field ``name`` (``x``, ``xd``, ``u_h``, ``x_ref_r``)."""
        if name not in MAPPED_FIELDS:
            raise KeyError(f"unknown field {name!r}; allowed: {MAPPED_FIELDS}")
        spec: ChannelSpec = getattr(self, name)
        return spec

    @classmethod
    def planar(cls, time_source: str = "header") -> TopicMapping:
        """The project's default 2-DoF (x, y) mapping."""
        return cls(time_source=time_source)

    @classmethod
    def six_dof(cls, time_source: str = "header") -> TopicMapping:
        """A 6-DoF mapping: pose with roll/pitch/yaw, twist, force and torque.

        Position + orientation (quaternion -> roll, pitch, yaw), linear + angular velocity,
        force + torque. The angular velocity (rad/s) is used as is, not converted to
        roll/pitch/yaw rates.
        """
        pose_q = ("pose.orientation.x", "pose.orientation.y", "pose.orientation.z")
        pose_q4 = (*pose_q, "pose.orientation.w")
        xyz = ("x", "y", "z")
        return cls(
            x=ChannelSpec(
                "/current_pose",
                "current_pose.csv",
                tuple(f"pose.position.{a}" for a in xyz),
                pose_q4,
            ),
            xd=ChannelSpec(
                "/current_velocity",
                "current_velocity.csv",
                tuple(f"twist.linear.{a}" for a in xyz) + tuple(f"twist.angular.{a}" for a in xyz),
            ),
            u_h=ChannelSpec(
                "/human_wrench",
                "human_wrench.csv",
                tuple(f"wrench.force.{a}" for a in xyz) + tuple(f"wrench.torque.{a}" for a in xyz),
            ),
            x_ref_r=ChannelSpec(
                "/robot_ref_pos",
                "robot_ref_pos.csv",
                tuple(f"pose.position.{a}" for a in xyz),
                pose_q4,
            ),
            time_source=time_source,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain dict, the inverse of :meth:`from_dict` (and the TOML layout)."""
        out: dict[str, Any] = {"time_source": self.time_source}
        for name in MAPPED_FIELDS:
            c = self.channel(name)
            d: dict[str, Any] = {"topic": c.topic, "file": c.file, "fields": list(c.fields)}
            if c.quaternion is not None:
                d["quaternion"] = list(c.quaternion)
            out[name] = d
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, where: str = "mapping") -> TopicMapping:
        """Build a mapping from a dict laid out as :meth:`to_dict`.

        ``preset = "planar" | "6dof"`` starts from a preset; the tables ``[x]``, ``[xd]``,
        ``[u_h]``, ``[x_ref_r]`` then replace whole channels. Unknown keys are an error.
        """
        allowed = {"preset", "time_source", *MAPPED_FIELDS}
        unknown = sorted(set(d) - allowed)
        if unknown:
            raise ValueError(f"{where}: unknown keys {unknown}; allowed: {sorted(allowed)}")
        preset = d.get("preset", "planar")
        presets = {"planar": cls.planar, "6dof": cls.six_dof}
        if preset not in presets:
            raise ValueError(f"{where}: preset must be one of {sorted(presets)}, got {preset!r}")
        time_source = d.get("time_source", "header")
        base = presets[preset](time_source=time_source)
        channels: dict[str, ChannelSpec] = {}
        for name in MAPPED_FIELDS:
            if name not in d:
                channels[name] = base.channel(name)
                continue
            c = d[name]
            if not isinstance(c, Mapping):
                raise ValueError(f"{where}: [{name}] must be a table, got {c!r}")
            keys = {"topic", "file", "fields", "quaternion"}
            bad = sorted(set(c) - keys)
            missing = sorted({"topic", "file", "fields"} - set(c))
            if bad or missing:
                raise ValueError(
                    f"{where}: [{name}] has unknown keys {bad} / lacks keys {missing}; "
                    f"expected topic, file, fields and optionally quaternion"
                )
            q = c.get("quaternion")
            try:
                channels[name] = ChannelSpec(
                    topic=c["topic"],
                    file=c["file"],
                    fields=tuple(c["fields"]),
                    quaternion=None if q is None else tuple(q),
                )
            except ValueError as e:
                raise ValueError(f"{where}: [{name}]: {e}") from e
        try:
            return cls(time_source=time_source, **channels)
        except ValueError as e:
            raise ValueError(f"{where}: {e}") from e

    @classmethod
    def from_toml(cls, path: str | Path) -> TopicMapping:
        """Read a mapping from a TOML file (layout of :meth:`to_dict`, optional ``preset``)."""
        path = Path(path)
        try:
            d = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"{path}: not valid TOML: {e}") from e
        return cls.from_dict(d, where=str(path))


@dataclass(frozen=True)
class TopicAlignment:
    """How one topic was put onto the pose timestamps.

    Attributes:
        field: Episode field it fills (``x``, ``xd``, ``u_h``, ``x_ref_r``).
        source: File or topic it was read from.
        n_samples: Samples the topic has.
        median_dt_s: Median gap between its samples (s).
        max_dt_s: Largest gap between its samples (s).
        n_gaps: Gaps larger than ``gap_factor`` times the pose's median period.
        n_outside: Pose samples before the topic's first or after its last sample (they
            take its nearest value).
        max_offset_s: Largest distance from a pose time to the topic's nearest sample (s);
            0 when the topic was sampled at the pose times.
    """

    field: str
    source: str
    n_samples: int
    median_dt_s: float
    max_dt_s: float
    n_gaps: int
    n_outside: int
    max_offset_s: float


@dataclass(frozen=True)
class AlignmentReport:
    """Alignment of one episode's topics.

    Attributes:
        episode_id: The episode.
        path: Folder or bag it came from.
        t0_abs_s: Absolute time (s, epoch of the time source) of the first pose sample;
            the episode's ``t`` starts at 0.
        topics: One entry per mapped field.
    """

    episode_id: str
    path: str
    t0_abs_s: float
    topics: tuple[TopicAlignment, ...]

    @property
    def n_gaps(self) -> int:
        """Gaps over all topics."""
        return sum(a.n_gaps for a in self.topics)


def align_onto(
    t_target: np.ndarray,
    t_src: np.ndarray,
    values: np.ndarray,
    *,
    nominal_dt: float,
    gap_factor: float = 2.5,
    field_name: str = "",
    source: str = "",
) -> tuple[np.ndarray, TopicAlignment]:
    """Linearly interpolate a topic at the target (pose) times.

    Args:
        t_target: (T,) target times (s), strictly increasing.
        t_src: (S,) the topic's times (s), strictly increasing, S >= 1.
        values: (S, d) the topic's values.
        nominal_dt: The pose's median sample period (s), for gap counting.
        gap_factor: A gap counts when it exceeds ``gap_factor * nominal_dt``.
        field_name: Field name for the report.
        source: File / topic name for the report.

    Returns:
        (T, d) values at ``t_target`` (targets outside ``t_src``'s range take the nearest
        end value) and the topic's :class:`TopicAlignment`.
    """
    out = np.empty((t_target.size, values.shape[1]), dtype=np.float64)
    for j in range(values.shape[1]):
        out[:, j] = np.interp(t_target, t_src, values[:, j])  # holds end values outside
    dt = np.diff(t_src)
    idx = np.clip(np.searchsorted(t_src, t_target), 1, max(t_src.size - 1, 1))
    if t_src.size > 1:
        offset = np.minimum(np.abs(t_target - t_src[idx - 1]), np.abs(t_src[idx] - t_target))
    else:
        offset = np.abs(t_target - t_src[0])
    report = TopicAlignment(
        field=field_name,
        source=source,
        n_samples=int(t_src.size),
        median_dt_s=float(np.median(dt)) if dt.size else math.nan,
        max_dt_s=float(dt.max()) if dt.size else math.nan,
        n_gaps=int(np.sum(dt > gap_factor * nominal_dt)),
        n_outside=int(np.sum((t_target < t_src[0]) | (t_target > t_src[-1]))),
        max_offset_s=float(offset.max()) if offset.size else 0.0,
    )
    return out, report


def quaternion_to_rpy(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad) of unit quaternions, unwrapped along the first axis.

    Args:
        q: (T, 4) quaternions ``(x, y, z, w)`` (normalised here).

    Returns:
        (T, 3) fixed-axis XYZ angles (ROS' RPY: R = Rz(yaw) Ry(pitch) Rx(roll)), each
        unwrapped over time so that a roll near pi does not jump by 2 pi.
    """
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = (q / np.where(norm > 0, norm, 1.0)).T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.unwrap(np.stack([roll, pitch, yaw], axis=1), axis=0)


def channel_values(spec: ChannelSpec, columns: Mapping[str, np.ndarray]) -> np.ndarray:
    """The (S, n_axes) values of a channel from its raw message-field columns."""
    parts = [np.stack([columns[f] for f in spec.fields], axis=1)] if spec.fields else []
    if spec.quaternion is not None:
        parts.append(quaternion_to_rpy(np.stack([columns[f] for f in spec.quaternion], axis=1)))
    return np.concatenate(parts, axis=1).astype(np.float64)


def infer_trajectory(x_ref_r: np.ndarray, *, tol: float = 0.005) -> str:
    """Guess the nominal trajectory's name from the robot reference path.

    ``linear`` when the planar path stays within ``tol`` of its start-end chord,
    ``curved`` when it ends where it started (there and back), ``sine`` when it crosses
    its chord at least twice (an S-shape), else ``unknown``.

    Args:
        x_ref_r: (T, dof) nominal reference (m); the first two axes are used.
        tol: Distance tolerance (m).
    """
    if x_ref_r.shape[1] < 2 or not np.all(np.isfinite(x_ref_r[:, :2])):
        return "unknown"
    p = x_ref_r[:, :2]
    extent = float(np.max(np.ptp(p, axis=0)))
    if extent < tol:
        return "unknown"
    chord = p[-1] - p[0]
    if np.linalg.norm(chord) < max(tol, 0.05 * extent):
        return "curved"
    n = np.array([-chord[1], chord[0]]) / np.linalg.norm(chord)
    dev = (p - p[0]) @ n  # signed distance from the chord (m)
    if np.max(np.abs(dev)) < tol:
        return "linear"
    sign = np.sign(dev[np.abs(dev) > tol])
    crossings = int(np.sum(sign[1:] != sign[:-1]))
    return "sine" if crossings >= 1 and np.ptp(dev) > 2 * tol else "unknown"


def natural_key(path: Path) -> list[object]:
    """Sort key that orders ``trial_2`` before ``trial_10`` (compares each path part)."""
    key: list[object] = []
    for part in path.parts:
        key.append(
            tuple((0, int(s)) if s.isdigit() else (1, s) for s in re.split(r"(\d+)", part) if s)
        )
    return key


def is_trial_folder(path: Path, mapping: TopicMapping | None = None) -> bool:
    """True when ``path`` is a folder holding the pose CSV of ``mapping``."""
    mapping = mapping or TopicMapping()
    return path.is_dir() and (path / mapping.x.file).is_file()


def find_trials(root: str | Path, mapping: TopicMapping | None = None) -> list[Path]:
    """Trial folders at or below ``root``, in natural order (``trial_2`` before ``trial_10``).

    Args:
        root: A trial folder, a subject folder of trials, or a root of subject folders.
        mapping: Decides which file marks a trial folder (its pose CSV).
    """
    root = Path(root)
    mapping = mapping or TopicMapping()
    if is_trial_folder(root, mapping):
        return [root]
    found = [p.parent for p in root.rglob(mapping.x.file) if p.is_file()]
    return sorted(set(found), key=natural_key)


def _header_time(df: pd.DataFrame, path: Path) -> tuple[str, str]:
    for secs, nsecs in (
        ("header.stamp.secs", "header.stamp.nsecs"),
        ("header.stamp.sec", "header.stamp.nanosec"),
    ):
        if secs in df.columns and nsecs in df.columns:
            return secs, nsecs
    raise LogFormatError(
        f"{path}: no header stamp columns ('header.stamp.secs'/'header.stamp.nsecs' or "
        f"'header.stamp.sec'/'header.stamp.nanosec') for time_source='header'; it has columns "
        f"{list(df.columns)}; use time_source='receive' to align on the 'Time' column"
    )


def _numeric_column(df: pd.DataFrame, col: str, path: Path, allow_nonfinite: bool) -> np.ndarray:
    raw = df[col]
    values = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=np.float64)
    bad_text = np.isnan(values) & raw.notna().to_numpy() & (raw.astype(str).str.strip() != "")
    bad_text &= ~raw.astype(str).str.strip().str.lower().isin(["nan", "inf", "-inf"]).to_numpy()
    if bad_text.any():
        i = int(np.argmax(bad_text))
        raise LogFormatError(
            f"{path}: column {col!r}, data row {i} (line {i + 2}): {raw.iloc[i]!r} is not a number"
        )
    if not allow_nonfinite:
        bad = ~np.isfinite(values)
        if bad.any():
            i = int(np.argmax(bad))
            shown = "empty" if pd.isna(raw.iloc[i]) else repr(raw.iloc[i])
            raise LogFormatError(
                f"{path}: column {col!r}, data row {i} (line {i + 2}): {shown}; expected a "
                f"finite number ({int(bad.sum())} non-finite values in that column)"
            )
    return values


def _read_topic_csv(
    path: Path, spec: ChannelSpec, time_source: str, allow_nonfinite: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Times (S,) and channel values (S, n_axes) of one topic's CSV."""
    try:
        df = pd.read_csv(path, dtype=str, keep_default_na=False, na_values=[""])
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
        raise LogFormatError(f"{path}: cannot be read as CSV: {e}") from e
    if time_source == "header":
        secs, nsecs = _header_time(df, path)
        time_cols: tuple[str, ...] = (secs, nsecs)
    else:
        time_cols = ("Time",)
    missing = [c for c in (*time_cols, *spec.columns) if c not in df.columns]
    if missing:
        raise LogFormatError(
            f"{path}: missing column(s) {missing}; it has columns {list(df.columns)}"
        )
    if len(df) < 1:
        raise LogFormatError(f"{path}: has no data rows")
    tcols = {c: _numeric_column(df, c, path, allow_nonfinite=False) for c in time_cols}
    if time_source == "header":
        t = tcols[time_cols[0]] + 1e-9 * tcols[time_cols[1]]
    else:
        t = tcols["Time"]
    cols = {c: _numeric_column(df, c, path, allow_nonfinite) for c in spec.columns}
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.argmax(dt <= 0)) + 1
        raise LogFormatError(
            f"{path}: {time_source} time must increase strictly; data row {i} (line {i + 2}) "
            f"at {t[i]!r} s does not come after row {i - 1} at {t[i - 1]!r} s"
        )
    return t, channel_values(spec, cols)


def read_trial(
    folder: str | Path,
    mapping: TopicMapping | None = None,
    *,
    allow_nonfinite: bool = False,
    gap_factor: float = 2.5,
    controller: str = "cgt",
    limits: PlausibilityLimits | None = None,
    allow_implausible: bool = False,
) -> tuple[Episode, AlignmentReport]:
    """Read one trial folder of per-topic CSVs into an :class:`Episode`.

    Args:
        folder: The trial folder (``.../<subject>/<trial>``).
        mapping: Files and fields to read (default: the planar mapping).
        allow_nonfinite: Accept NaN / inf / empty cells in mapped columns (they propagate
            into the episode); by default they are an error naming file, column and row.
        gap_factor: Sample gaps above ``gap_factor`` times the pose's median period are
            counted in the report.
        controller: Controller the trial was recorded with (the recordings: ``cgt``).
        limits: Plausibility limits (default
            :data:`phri_intent.data.plausibility.DEFAULT_LIMITS`).
        allow_implausible: Accept suspicious values (logged as warnings) instead of
            raising; impossible ones still raise.

    Returns:
        The episode (``t`` relative, starting at 0 s; ``u_r`` and ``x_ref_h`` NaN;
        ``meta.episode_id = "<subject>/<trial>"``, ``meta.subject`` the parent folder's
        name, ``meta.trajectory`` inferred by :func:`infer_trajectory`) and its alignment
        report.

    Raises:
        LogFormatError: A file or column is missing, a value is not a number or is not
            finite, or times do not increase; the message names the file, column and row.
        phri_intent.data.plausibility.ImplausibleDataError: Values or topic alignment
            outside the limits (the message names the file and field).
    """
    folder = Path(folder)
    mapping = mapping or TopicMapping()
    if not folder.is_dir():
        raise LogFormatError(f"{folder}: not a trial folder (does not exist or is not a folder)")
    present = sorted(p.name for p in folder.iterdir())
    missing = [mapping.channel(n).file for n in MAPPED_FIELDS]
    missing = [f for f in dict.fromkeys(missing) if not (folder / f).is_file()]
    if missing:
        raise LogFormatError(f"{folder}: missing file(s) {missing}; the folder has {present}")
    subject = folder.resolve().parent.name or "unknown"
    episode_id = f"{subject}/{folder.name}"

    raw = {
        name: _read_topic_csv(
            folder / mapping.channel(name).file,
            mapping.channel(name),
            mapping.time_source,
            allow_nonfinite,
        )
        for name in MAPPED_FIELDS
    }
    t_pose, _ = raw["x"]
    if t_pose.size < 2:
        raise LogFormatError(f"{folder / mapping.x.file}: needs >= 2 samples, has {t_pose.size}")
    return logged_episode(
        raw,
        {name: mapping.channel(name).file for name in MAPPED_FIELDS},
        gap_factor=gap_factor,
        episode_id=episode_id,
        subject=subject,
        controller=controller,
        source="csv",
        path=folder,
        limits=limits,
        allow_implausible=allow_implausible,
    )


def logged_episode(
    raw: dict[str, tuple[np.ndarray, np.ndarray]],
    sources: dict[str, str],
    *,
    gap_factor: float,
    episode_id: str,
    subject: str,
    controller: str,
    source: str,
    path: Path,
    limits: PlausibilityLimits | None = None,
    allow_implausible: bool = False,
) -> tuple[Episode, AlignmentReport]:
    """Align a robot log's topics onto the pose times and build its episode.

    Shared by the CSV and the bag readers. A log has no robot effort and no ground-truth
    intention: both are NaN.

    Args:
        raw: Per mapped field (``x``, ``xd``, ``u_h``, ``x_ref_r``): its own absolute times
            (s), shape (n,), and values, shape (n, dof). The pose (``x``) needs >= 2
            samples; the episode's ``t`` starts at its first time.
        sources: Per mapped field, the file or topic it was read from (for the reports).
        gap_factor: Gaps above this many median pose periods are counted as gaps.
        episode_id: Id of the episode.
        subject: Who guided the robot.
        controller: Controller that ran while it was logged.
        source: ``csv`` or ``bag``.
        path: Folder or bag it came from.
        limits: Plausibility limits the values and the alignment are checked against
            (:mod:`phri_intent.data.plausibility`; default its ``DEFAULT_LIMITS``).
        allow_implausible: Log suspicious findings as warnings instead of raising.

    Raises:
        LogFormatError: The aligned arrays do not make an episode.
        phri_intent.data.plausibility.ImplausibleDataError: A finding (see ``enforce``).
    """
    t_pose = raw["x"][0]
    nominal_dt = float(np.median(np.diff(t_pose)))
    arrays: dict[str, np.ndarray] = {}
    reports = []
    for name in MAPPED_FIELDS:
        t_src, values = raw[name]
        arrays[name], rep = align_onto(
            t_pose,
            t_src,
            values,
            nominal_dt=nominal_dt,
            gap_factor=gap_factor,
            field_name=name,
            source=sources[name],
        )
        reports.append(rep)
    nan = np.full_like(arrays["x"], np.nan)
    meta = EpisodeMeta(
        episode_id=episode_id,
        subject=subject,
        trajectory=infer_trajectory(arrays["x_ref_r"]),
        controller=controller,
        source=source,
        path=str(path),
    )
    try:
        ep = Episode(
            t=t_pose - t_pose[0],
            x=arrays["x"],
            xd=arrays["xd"],
            u_h=arrays["u_h"],
            u_r=nan,
            x_ref_r=arrays["x_ref_r"],
            x_ref_h=nan.copy(),
            meta=meta,
        )
    except EpisodeError as e:
        raise LogFormatError(str(e)) from e
    findings = plausibility.check_episode(ep, limits, sources=sources)
    findings += plausibility.check_alignment(ep, reports, limits, sources=sources)
    plausibility.enforce(findings, allow_implausible=allow_implausible)
    return ep, AlignmentReport(episode_id, str(path), float(t_pose[0]), tuple(reports))


def read_trials(
    root: str | Path,
    mapping: TopicMapping | None = None,
    *,
    allow_nonfinite: bool = False,
    gap_factor: float = 2.5,
    limits: PlausibilityLimits | None = None,
    allow_implausible: bool = False,
) -> list[tuple[Episode, AlignmentReport]]:
    """Read every trial folder at or below ``root`` (see :func:`find_trials`), in order.

    Raises:
        LogFormatError: No trial folder was found (the message lists the file looked for),
            or one trial cannot be read.
    """
    mapping = mapping or TopicMapping()
    trials = find_trials(root, mapping)
    if not trials:
        raise LogFormatError(
            f"{root}: no trial folders found (looked for folders holding {mapping.x.file!r})"
        )
    return [
        read_trial(
            p,
            mapping,
            allow_nonfinite=allow_nonfinite,
            gap_factor=gap_factor,
            limits=limits,
            allow_implausible=allow_implausible,
        )
        for p in trials
    ]


__all__ = [
    "AlignmentReport",
    "ChannelSpec",
    "LogFormatError",
    "TopicAlignment",
    "TopicMapping",
    "align_onto",
    "find_trials",
    "infer_trajectory",
    "is_trial_folder",
    "natural_key",
    "quaternion_to_rpy",
    "read_trial",
    "read_trials",
]
