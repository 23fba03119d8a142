"""Putting a log's topics onto one time base: linear interpolation at the pose times.

The topics of a recorded log are aligned **on time onto the pose timestamps**, never on
row number: each other topic is linearly interpolated at the pose times, and pose times
beyond a topic's first or last sample take that sample's value. How far that had to
reach is returned in a :class:`TopicAlignment` per topic, gathered in an
:class:`AlignmentReport` per episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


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
