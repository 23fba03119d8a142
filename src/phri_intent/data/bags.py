"""Reading recorded trials straight from ROS bags (optional extra: ``phri-intent[bags]``).

ROS 1 ``.bag`` files, ROS 2 bag folders (``metadata.yaml`` with sqlite3 ``.db3`` or
``.mcap`` storage) and bare ``.db3`` / ``.mcap`` files are read with ``rosbags``
(``rosbags.highlevel.AnyReader``), imported only when a bag is read.

Topics are picked by name with the same :class:`~phri_intent.data.mapping.TopicMapping`
as CSV logs (defaults ``/current_pose`` PoseStamped, ``/current_velocity`` TwistStamped,
``/human_wrench`` WrenchStamped, ``/robot_ref_pos`` PoseStamped); the message fields have
the same dotted names as the CSV columns. They are aligned onto the pose timestamps as
the CSVs are (:func:`~phri_intent.data.alignment.align_onto`). Time source:
``mapping.time_source = "header"`` (default) uses each message's ``header.stamp``;
``"receive"`` uses the time the recorder logged the message.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from phri_intent.data.logs import LogFormatError, LogReader, RawLog, first_not_increasing
from phri_intent.data.mapping import MAPPED_FIELDS, TopicMapping, channel_values

#: File suffixes read as bags.
BAG_SUFFIXES: tuple[str, ...] = (".bag", ".mcap", ".db3")


class BagSupportError(ImportError):
    """The optional ``rosbags`` package, needed to read ROS bags, is not installed."""


def is_bag(path: str | Path) -> bool:
    """True for a ``.bag`` / ``.mcap`` / ``.db3`` file or a ROS 2 bag folder."""
    path = Path(path)
    if path.is_file():
        return path.suffix in BAG_SUFFIXES
    return path.is_dir() and (path / "metadata.yaml").is_file()


def _import_rosbags() -> Any:
    try:
        from rosbags import highlevel, typesys
    except ImportError as e:
        raise BagSupportError(
            "reading ROS bags needs the optional 'rosbags' package: pip install 'phri-intent[bags]'"
        ) from e
    return highlevel, typesys


def _get_field(msg: Any, dotted: str, *, where: str) -> float:
    obj = msg
    for part in dotted.split("."):
        if not hasattr(obj, part):
            fields = [f for f in getattr(obj, "__dataclass_fields__", {})]
            raise LogFormatError(
                f"{where}: message has no field {dotted!r} (no {part!r} in "
                f"{type(obj).__name__}, which has {fields})"
            )
        obj = getattr(obj, part)
    try:
        return float(obj)
    except (TypeError, ValueError) as e:
        raise LogFormatError(f"{where}: field {dotted!r} is {obj!r}, not a number") from e


def _header_stamp(msg: Any, *, where: str) -> float:
    stamp = getattr(getattr(msg, "header", None), "stamp", None)
    if stamp is None:
        raise LogFormatError(
            f"{where}: message {type(msg).__name__} has no header.stamp for "
            "time_source='header'; use time_source='receive'"
        )
    sec = getattr(stamp, "sec", getattr(stamp, "secs", None))
    nsec = getattr(stamp, "nanosec", getattr(stamp, "nsecs", None))
    if sec is None or nsec is None:
        raise LogFormatError(f"{where}: header.stamp has no sec/nanosec fields: {stamp!r}")
    return float(sec) + 1e-9 * float(nsec)


class BagReader(LogReader):
    """Reads one ROS bag: a ROS 1 ``.bag`` file, a ROS 2 bag folder, a ``.db3`` / ``.mcap``.

    Calling it (:data:`read_bag`) returns the episode, with ``episode_id = "<parent
    folder>/<bag name>"``, ``subject`` the parent folder's name and ``source = "bag"``,
    and its alignment report; see :meth:`LogReader.__call__` for the arguments. It raises
    :class:`BagSupportError` when ``rosbags`` is not installed, and
    :class:`LogFormatError` when the bag cannot be opened, lacks a mapped topic (the
    message lists the topics it has), a field is missing or not finite, or times do not
    increase (the message names the bag, topic, field and message index).
    """

    def read_raw(self, path: str | Path, mapping: TopicMapping, allow_nonfinite: bool) -> RawLog:
        """Read the mapped topics of the bag ``path``."""
        highlevel, typesys = _import_rosbags()
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"{path}: no such bag")
        store = typesys.Stores.ROS1_NOETIC if path.suffix == ".bag" else typesys.Stores.ROS2_HUMBLE
        default_types = typesys.get_typestore(store)
        topics = {name: mapping.channel(name).topic for name in MAPPED_FIELDS}
        per_topic: dict[str, list[tuple[float, dict[str, float]]]] = {
            t: [] for t in topics.values()
        }
        try:
            reader = highlevel.AnyReader([path], default_typestore=default_types)
            reader.open()
        except Exception as e:  # rosbags raises several unrelated error types
            raise LogFormatError(f"{path}: cannot be opened as a ROS bag: {e}") from e
        try:
            have = {c.topic: c.msgtype for c in reader.connections}
            missing = [t for t in dict.fromkeys(topics.values()) if t not in have]
            if missing:
                raise LogFormatError(
                    f"{path}: bag has no topic(s) {missing}; it has "
                    f"{[f'{t} ({m})' for t, m in sorted(have.items())]}"
                )
            needed: dict[str, set[str]] = {t: set() for t in per_topic}
            for name, topic in topics.items():
                needed[topic].update(mapping.channel(name).columns)
            conns = [c for c in reader.connections if c.topic in per_topic]
            for conn, stamp_ns, raw in reader.messages(connections=conns):
                where = f"{path}: topic {conn.topic!r} message {len(per_topic[conn.topic])}"
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                except Exception as e:
                    raise LogFormatError(f"{where}: cannot be decoded: {e}") from e
                if mapping.time_source == "header":
                    t_msg = _header_stamp(msg, where=where)
                else:
                    t_msg = 1e-9 * stamp_ns
                per_topic[conn.topic].append(
                    (
                        t_msg,
                        {f: _get_field(msg, f, where=where) for f in sorted(needed[conn.topic])},
                    )
                )
        finally:
            reader.close()

        raw_channels: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for name, topic in topics.items():
            spec = mapping.channel(name)
            samples = per_topic[topic]
            if not samples:
                raise LogFormatError(f"{path}: topic {topic!r} has no messages")
            t = np.array([s[0] for s in samples], dtype=np.float64)
            cols: Mapping[str, np.ndarray] = {
                f: np.array([s[1][f] for s in samples], dtype=np.float64) for f in spec.columns
            }
            if not allow_nonfinite:
                for f, v in cols.items():
                    bad = ~np.isfinite(v)
                    if bad.any():
                        i = int(np.argmax(bad))
                        raise LogFormatError(
                            f"{path}: topic {topic!r} field {f!r}, message {i}: {v[i]!r}; "
                            f"expected a finite number ({int(bad.sum())} non-finite)"
                        )
            j = first_not_increasing(t)
            if j is not None:
                raise LogFormatError(
                    f"{path}: topic {topic!r}: {mapping.time_source} time must increase "
                    f"strictly; message {j} at {t[j]!r} s does not come after message {j - 1} "
                    f"at {t[j - 1]!r} s"
                )
            raw_channels[name] = (t, channel_values(spec, cols))

        t_pose = raw_channels["x"][0]
        if t_pose.size < 2:
            raise LogFormatError(f"{path}: topic {topics['x']!r} needs >= 2 messages")
        subject = path.resolve().parent.name or "unknown"
        bag_name = path.name if path.is_dir() else path.stem
        return RawLog(
            channels=raw_channels,
            sources=dict(topics),
            episode_id=f"{subject}/{bag_name}",
            subject=subject,
            source="bag",
            path=path,
        )


#: Read one ROS bag as an :class:`~phri_intent.data.episode.Episode` (see :class:`BagReader`).
read_bag = BagReader()


__all__ = ["BAG_SUFFIXES", "BagReader", "BagSupportError", "is_bag", "read_bag"]
