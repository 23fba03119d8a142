"""Which topics and message fields give an episode's arrays: :class:`TopicMapping`.

A recorded log (a folder of per-topic CSV files exported from a rosbag, or the bag
itself) holds one topic per measured signal, each with flattened message fields
(``pose.position.x``, ``twist.linear.x``, ``wrench.force.x``, ...). A
:class:`TopicMapping` names, for each episode field (``x``, ``xd``, ``u_h``,
``x_ref_r``), the topic / CSV file and the fields of its axes (:class:`ChannelSpec`),
and the time source (message header stamps or receive times).
:func:`channel_values` turns a channel's raw columns into its axes (a quaternion into
roll, pitch, yaw: :func:`quaternion_to_rpy`).
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: Episode fields a mapping fills, in order.
MAPPED_FIELDS: tuple[str, ...] = ("x", "xd", "u_h", "x_ref_r")
TIME_SOURCES: tuple[str, ...] = ("header", "receive")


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


def _channel(topic: str, file: str, fields: tuple[str, ...]) -> ChannelSpec:
    """A :class:`TopicMapping` field defaulting to a new ``ChannelSpec(topic, file, fields)``."""
    spec: ChannelSpec = field(default_factory=lambda: ChannelSpec(topic, file, fields))
    return spec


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

    x: ChannelSpec = _channel(
        "/current_pose", "current_pose.csv", ("pose.position.x", "pose.position.y")
    )
    xd: ChannelSpec = _channel(
        "/current_velocity", "current_velocity.csv", ("twist.linear.x", "twist.linear.y")
    )
    u_h: ChannelSpec = _channel(
        "/human_wrench", "human_wrench.csv", ("wrench.force.x", "wrench.force.y")
    )
    x_ref_r: ChannelSpec = _channel(
        "/robot_ref_pos", "robot_ref_pos.csv", ("pose.position.x", "pose.position.y")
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
