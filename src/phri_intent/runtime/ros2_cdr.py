"""The node's output messages as CDR bytes, written with numpy (no ROS needed).

rclpy builds a ``PoseArray`` of 50 poses from Python objects and serializes it field by
field: about 0.7 ms plus 0.9 ms per step here, most of the 8 ms period's share the node
has. The ROS 2 node instead writes the serialized message itself and publishes the bytes
(``Publisher.publish(bytes)``, rclpy since Galactic), which takes microseconds. The
layout is XCDR1 little endian, what every ROS 2 middleware puts on the wire and
``rosbag2`` stores: the 4-byte encapsulation header ``00 01 00 00``, then each field
aligned to its own size counted from after that header. The test checks the bytes
against ``rosbags``' own serializer and back.

The inputs come in the same way (raw subscriptions): :func:`read_stamped` reads a
PoseStamped, TwistStamped or WrenchStamped in about 2 us, where rclpy's conversion to
its Python message objects takes 17-30 us a message, four messages a step.
"""

from __future__ import annotations

import struct
from types import SimpleNamespace

import numpy as np

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR_LE


def _pad(n: int, align: int) -> int:
    return (-n) % align


def _header(stamp: tuple[int, int], frame_id: str) -> bytes:
    """std_msgs/Header: sec int32, nanosec uint32, frame_id string (length incl. NUL)."""
    name = frame_id.encode() + b"\x00"
    return struct.pack("<iII", stamp[0], stamp[1], len(name)) + name


def pose_array(stamp: tuple[int, int], frame_id: str, pos: np.ndarray, quat: np.ndarray) -> bytes:
    """CDR of a geometry_msgs/PoseArray.

    Args:
        stamp: ``(sec, nanosec)`` of the header.
        frame_id: The header's frame.
        pos: (N, 3) positions (m).
        quat: (N, 4) orientations (x, y, z, w).
    """
    body = bytearray(_header(stamp, frame_id))
    body += b"\x00" * _pad(len(body), 4)
    body += struct.pack("<I", pos.shape[0])
    body += b"\x00" * _pad(len(body), 8)
    poses = np.concatenate([pos, quat], axis=1).astype("<f8", copy=False)  # (N, 7)
    return _ENCAPSULATION + bytes(body) + poses.tobytes()


def pose_stamped(stamp: tuple[int, int], frame_id: str, pos: np.ndarray, quat: np.ndarray) -> bytes:
    """CDR of a geometry_msgs/PoseStamped (``pos`` (3,), ``quat`` (4,) x, y, z, w)."""
    body = bytearray(_header(stamp, frame_id))
    body += b"\x00" * _pad(len(body), 8)
    pose = np.concatenate([pos, quat]).astype("<f8", copy=False)
    return _ENCAPSULATION + bytes(body) + pose.tobytes()


def read_pose_array(data: bytes) -> tuple[tuple[int, int], str, np.ndarray]:
    """``(stamp, frame_id, (N, 7) poses)`` of a PoseArray's CDR (little endian).

    Raises:
        ValueError: Not a little-endian CDR PoseArray.
    """
    if data[:2] != _ENCAPSULATION[:2]:
        raise ValueError(f"not little-endian CDR: encapsulation {data[:4].hex()}")
    body = memoryview(data)[4:]
    sec, nsec, n_name = struct.unpack_from("<iII", body, 0)
    off = 12 + n_name
    frame = bytes(body[12 : off - 1]).decode()
    off += _pad(off, 4)
    (n,) = struct.unpack_from("<I", body, off)
    off += 4
    off += _pad(off, 8)
    if len(body) < off + 56 * n:
        raise ValueError(f"PoseArray of {n} poses needs {off + 56 * n} bytes, got {len(body)}")
    poses = np.frombuffer(body, dtype="<f8", count=7 * n, offset=off).reshape(n, 7)
    return (sec, nsec), frame, poses.astype(np.float64)


#: The 3-vectors after the header of each stamped input type (then a quaternion for a pose).
STAMPED_FIELDS: dict[str, tuple[str, str]] = {
    "PoseStamped": ("pose", "position"),
    "TwistStamped": ("twist", "linear"),
    "WrenchStamped": ("wrench", "force"),
}
_SECOND = {"PoseStamped": "orientation", "TwistStamped": "angular", "WrenchStamped": "torque"}
_XYZ = struct.Struct("<3d")


def read_stamped(data: bytes, type_name: str) -> SimpleNamespace:
    """A geometry_msgs PoseStamped, TwistStamped or WrenchStamped from its CDR bytes.

    Args:
        data: The serialized message (little-endian CDR, as a raw subscription gets it).
        type_name: ``PoseStamped``, ``TwistStamped`` or ``WrenchStamped``.

    Returns:
        An attribute tree with the message's field names (``header.stamp.sec``,
        ``header.stamp.nanosec``, ``header.frame_id``, ``pose.position.x``, ...), what the
        node's core reads of an rclpy message.

    Raises:
        ValueError: Not little-endian CDR, or too short for the type.
    """
    if type_name not in STAMPED_FIELDS:
        raise ValueError(f"type {type_name!r}: expected one of {sorted(STAMPED_FIELDS)}")
    if data[:2] != _ENCAPSULATION[:2]:
        raise ValueError(f"not little-endian CDR: encapsulation {bytes(data[:4]).hex()}")
    n_values = 7 if type_name == "PoseStamped" else 6
    if len(data) < 16:
        raise ValueError(f"{type_name} of {len(data)} bytes: shorter than its header")
    sec, nsec, n_name = struct.unpack_from("<iII", data, 4)
    off = 16 + n_name
    end = off + _pad(off - 4, 8) + 8 * n_values
    if n_name < 1 or len(data) < end:
        raise ValueError(f"{type_name} needs {end} bytes, got {len(data)}")
    frame = bytes(data[16 : off - 1]).decode(errors="replace")
    off = end - 8 * n_values
    a = _XYZ.unpack_from(data, off)
    outer, first = STAMPED_FIELDS[type_name]
    if n_values == 7:
        q = struct.unpack_from("<4d", data, off + 24)
        second = SimpleNamespace(x=q[0], y=q[1], z=q[2], w=q[3])
    else:
        b = _XYZ.unpack_from(data, off + 24)
        second = SimpleNamespace(x=b[0], y=b[1], z=b[2])
    body = SimpleNamespace(**{first: SimpleNamespace(x=a[0], y=a[1], z=a[2])})
    setattr(body, _SECOND[type_name], second)
    header = SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nsec), frame_id=frame)
    return SimpleNamespace(header=header, **{outer: body})


__all__ = ["STAMPED_FIELDS", "pose_array", "pose_stamped", "read_pose_array", "read_stamped"]
