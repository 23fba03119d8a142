"""What the node publishes each period (:class:`NodeOutput`), its poses, and its counters."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from phri_intent.runtime.online import Forecast
from phri_intent.runtime.ros_messages import rpy_to_quaternion


@dataclass(frozen=True, eq=False)
class NodeOutput:
    """What the adapter publishes for one control period.

    Attributes:
        stamp: ``(sec, nsec)`` of the pose the forecast was made at (the watchdog's:
            the last pose's plus the time elapsed), to stamp the messages.
        t: The same stamp in seconds.
        horizon: (N, dof) forecast positions (m); always finite.
        reference: (dof,) the CGT point, ``horizon[reference_index]`` (m).
        source: ``model``, ``fallback`` or ``watchdog``.
        reason: Why the fallback / watchdog was used, or a note; None when all is well.
        position: (3,) position of the last pose message (m): the axes not predicted.
        orientation: (4,) quaternion (x, y, z, w) of the last pose message.
        frame_id: Frame of the last pose message (the forecast's frame).
        events: Mode switches and dropped messages since the last output, as text.
        forecast: The OnlinePredictor's forecast (None for the watchdog's).
    """

    stamp: tuple[int, int]
    t: float
    horizon: np.ndarray
    reference: np.ndarray
    source: str
    reason: str | None
    position: np.ndarray
    orientation: np.ndarray
    frame_id: str
    events: tuple[str, ...] = ()
    forecast: Forecast | None = None


@dataclass
class NodeStats:
    """Counters reported in the diagnostics."""

    forecasts: int = 0
    model: int = 0
    fallback: int = 0
    watchdog: int = 0
    wrong_frame: int = 0
    bad_message: int = 0
    non_finite: int = 0
    bad_stamp: int = 0
    duplicates: int = 0
    decimated: int = 0
    time_jumps: int = 0
    forced_steps: int = 0
    input_errors: int = 0

    def as_dict(self) -> dict[str, int]:
        """The counters by name."""
        return {f.name: int(getattr(self, f.name)) for f in fields(self)}


def output_poses(out: NodeOutput, dof: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N, 3) and quaternions (N, 4) of the horizon's poses.

    The predicted axes (x, y[, z]) come from the forecast; the others from the last pose
    message. With dof 6 the orientation is the predicted roll, pitch, yaw.
    """
    n = out.horizon.shape[0]
    pos = np.repeat(out.position[None], n, axis=0)
    pos[:, : min(dof, 3)] = out.horizon[:, : min(dof, 3)]
    if dof >= 6:
        quat = np.stack([rpy_to_quaternion(r) for r in out.horizon[:, 3:6]])
    else:
        quat = np.repeat(out.orientation[None], n, axis=0)
    return pos, quat
