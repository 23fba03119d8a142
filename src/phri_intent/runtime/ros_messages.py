"""Reading ROS messages without a ROS client library: stamps, frames, mapped fields.

A message is read by the dotted field names of the project's
:class:`~phri_intent.data.mapping.TopicMapping` (``pose.position.x``, ...), the same names
the CSV and bag readers use, with plain ``getattr``: any object with those attributes works
(rospy and rclpy messages alike; ``header.stamp`` may have ``secs / nsecs`` (ROS 1) or
``sec / nanosec`` (ROS 2)).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from phri_intent.data.mapping import ChannelSpec, quaternion_to_rpy


class MessageError(ValueError):
    """A message lacks a mapped field or a usable header stamp."""


def stamp_of(msg: Any) -> tuple[int, int]:
    """``(sec, nsec)`` of a message's ``header.stamp`` (ROS 1 or ROS 2 field names)."""
    stamp = getattr(getattr(msg, "header", None), "stamp", None)
    if stamp is None:
        raise MessageError(f"message {type(msg).__name__} has no header.stamp")
    sec = getattr(stamp, "secs", getattr(stamp, "sec", None))
    nsec = getattr(stamp, "nsecs", getattr(stamp, "nanosec", None))
    if sec is None or nsec is None:
        raise MessageError(f"header.stamp {stamp!r} has no secs/nsecs (or sec/nanosec)")
    return int(sec), int(nsec)


def stamp_seconds(sec: int, nsec: int) -> float:
    """A stamp in seconds, computed as the log readers do (so times agree bit for bit)."""
    return float(sec) + 1e-9 * float(nsec)


def frame_of(msg: Any) -> str:
    """The message's ``header.frame_id`` ('' when it has none)."""
    return str(getattr(getattr(msg, "header", None), "frame_id", "") or "")


def read_field(msg: Any, dotted: str) -> float:
    """The value of the dotted field ``dotted`` of ``msg``; MessageError when it has none."""
    obj = msg
    for part in dotted.split("."):
        if not hasattr(obj, part):
            raise MessageError(f"message {type(msg).__name__} has no field {dotted!r}")
        obj = getattr(obj, part)
    return float(obj)


def channel_value(msg: Any, spec: ChannelSpec) -> np.ndarray:
    """(n_axes,) values of one channel from one message (quaternion -> roll, pitch, yaw).

    Online there is no unwrapping over time (the offline readers unwrap roll/pitch/yaw),
    so a 6-DoF angle near +-pi can differ from the offline one by 2 pi.
    """
    vals = [read_field(msg, f) for f in spec.fields]
    if spec.quaternion is not None:
        q = np.array([[read_field(msg, f) for f in spec.quaternion]])
        vals.extend(quaternion_to_rpy(q)[0].tolist())
    return np.asarray(vals, dtype=np.float64)


def rpy_to_quaternion(rpy: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of fixed-axis XYZ roll, pitch, yaw (rad), the inverse of the readers'."""
    r, p, y = (0.5 * float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return np.array(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ]
    )


def field_or(msg: Any, dotted: str, default: float) -> float:
    """The mapped field ``dotted`` of ``msg``, or ``default`` when it has none."""
    try:
        return read_field(msg, dotted)
    except (MessageError, TypeError, ValueError):
        return default
