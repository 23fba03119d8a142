"""Plausibility limits of co-manipulation data: what a person guiding the arm can produce.

A log can be finite and well formed and still be wrong: positions in millimetres, a
velocity topic from another recording, a force sensor saturated at 1e6 N, a topic cut off
halfway. :class:`PlausibilityLimits` states what a co-manipulated arm can do;
:func:`check_episode` and :func:`check_alignment` list the :class:`Finding` s of one episode
against them, and :func:`enforce` turns the findings into an error or warnings.

Two grades:

- *suspicious* (a limit exceeded, e.g. positions in mm, 400 times the limit): an
  :class:`ImplausibleDataError` unless the caller passes ``allow_implausible=True``
  (``--allow-implausible`` on the command line), which logs a warning instead;
- *impossible* (a value beyond ``hard_factor`` times its limit, e.g. a force of 1e6 N or a
  position of 1e200 m, or a topic that does not overlap the poses at all): always an error,
  since such numbers would overflow the float32 features and the normaliser.

Default limits, from the project's recordings (``shared/data/real``, 8 trials of 2 persons,
measured with :func:`phri_intent.data.io.load_with_report`) and the paper (a UR5 moved by
a person at a few dm/s with forces of tens of N, 8 ms control period), with margin:

============================  ==============================  ===========================
limit                         measured in the recordings      default
============================  ==============================  ===========================
position ``|x|``, ``x_ref_r``   0.792 m (UR5 reach 0.85 m)      3.0 m
speed ``||xd||``                0.573 m/s (axis max 0.544)      2.0 m/s
force ``||u_h||``               31.7 N (axis max 30.1 N)        300 N
median sample period          8.00 ms (all topics)            1 ms to 50 ms
largest gap                   18.5 ms                         1.0 s
topic overlap                 >= 99.98 % of pose samples      95 %
topic samples / pose samples  >= 0.9998                       0.5
============================  ==============================  ===========================

The simulator stays inside them too (all subjects and trajectories, round trips and wide
obstacles: ``|x|`` 0.97 m, 0.61 m/s, 49.9 N). For 6-DoF logs the position, speed and force
limits apply to the translational axes (x, y, z); the rotational axes have their own
angular-speed and torque limits (angles are unwrapped, so they have none).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from phri_intent.data.alignment import TopicAlignment
from phri_intent.data.episode import Episode

logger = logging.getLogger(__name__)

#: How to accept suspicious data, for error messages.
ALLOW_HINT = "pass --allow-implausible (allow_implausible=True) to accept it"


class ImplausibleDataError(ValueError):
    """Data outside the plausibility limits: the message names the file, field and limit."""


@dataclass(frozen=True)
class PlausibilityLimits:
    """What a co-manipulated arm can do (see the module docstring for where they come from).

    Attributes:
        max_position_m: Largest ``|x|`` and ``|x_ref_r|`` on a translational axis (m).
        max_speed_m_s: Largest translational speed ``||xd||`` (m/s).
        max_force_n: Largest translational force ``||u_h||`` (N).
        max_angular_speed_rad_s: Largest angular speed on a rotational axis (rad/s).
        max_torque_nm: Largest torque on a rotational axis (N m).
        min_period_s: Shortest acceptable median sample period (s).
        max_period_s: Longest acceptable median sample period (s).
        max_gap_s: Longest acceptable gap between two pose samples (s).
        min_overlap: Smallest fraction of pose samples that must fall inside each other
            topic's time range (the rest take its nearest end value).
        min_sample_ratio: Smallest ratio of a topic's samples to the pose's samples.
        hard_factor: A value beyond ``hard_factor`` times its limit is impossible: an error
            even with ``allow_implausible``.
    """

    max_position_m: float = 3.0
    max_speed_m_s: float = 2.0
    max_force_n: float = 300.0
    max_angular_speed_rad_s: float = 10.0
    max_torque_nm: float = 100.0
    min_period_s: float = 0.001
    max_period_s: float = 0.05
    max_gap_s: float = 1.0
    min_overlap: float = 0.95
    min_sample_ratio: float = 0.5
    hard_factor: float = 1000.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"PlausibilityLimits.{f.name} must be a finite number, got {v!r}")
            if v <= 0 and f.name != "min_overlap":
                raise ValueError(f"PlausibilityLimits.{f.name} must be > 0, got {v!r}")
        if not 0.0 <= self.min_overlap <= 1.0:
            raise ValueError(
                f"PlausibilityLimits.min_overlap must be in [0, 1], got {self.min_overlap!r}"
            )
        if not self.min_sample_ratio <= 1.0:
            raise ValueError(
                "PlausibilityLimits.min_sample_ratio must be in (0, 1], got "
                f"{self.min_sample_ratio!r}"
            )
        if self.min_period_s >= self.max_period_s:
            raise ValueError(
                f"PlausibilityLimits.min_period_s ({self.min_period_s!r}) must be below "
                f"max_period_s ({self.max_period_s!r})"
            )
        if self.hard_factor < 1.0:
            raise ValueError(
                f"PlausibilityLimits.hard_factor must be >= 1, got {self.hard_factor!r}"
            )

    def sample_limits(self, dof: int) -> dict[str, np.ndarray]:
        """Per-axis magnitude limits of one sample, for the online path.

        Args:
            dof: Cartesian degrees of freedom (1 to 6).

        Returns:
            ``{"x", "xd", "u_h", "x_ref_r"}`` -> (dof,): position (m; rotational axes
            unlimited, inf), velocity (m/s, rad/s), force (N, N m) and reference (as x).
        """
        n_lin = min(dof, 3)
        n_rot = dof - n_lin
        pos = np.array([self.max_position_m] * n_lin + [math.inf] * n_rot)
        return {
            "x": pos,
            "x_ref_r": pos.copy(),
            "xd": np.array([self.max_speed_m_s] * n_lin + [self.max_angular_speed_rad_s] * n_rot),
            "u_h": np.array([self.max_force_n] * n_lin + [self.max_torque_nm] * n_rot),
        }


DEFAULT_LIMITS = PlausibilityLimits()


@dataclass(frozen=True)
class Finding:
    """One way an episode breaks the limits.

    Attributes:
        episode_id: The episode.
        where: The file (or folder / bag topic) the field came from.
        field: Episode field (``x``, ``xd``, ``u_h``, ``x_ref_r``, ``t``).
        message: What was found and what was expected.
        hard: True when impossible (an error even with ``allow_implausible``).
    """

    episode_id: str
    where: str
    field: str
    message: str
    hard: bool

    def __str__(self) -> str:
        return f"{self.where}: episode {self.episode_id!r}, field {self.field!r}: {self.message}"


#: Field -> (quantity, unit) of the magnitude checks.
_QUANTITY = {"x": ("position", "m"), "x_ref_r": ("position", "m"), "xd": ("speed", "m/s")}


def _where(ep: Episode, field: str, sources: Mapping[str, str] | None) -> str:
    base = ep.meta.path or f"episode {ep.meta.episode_id}"
    src = (sources or {}).get(field)
    if src and Path(src).is_absolute():
        return src
    return f"{base}/{src}" if src else base


def _row_norm(a: np.ndarray) -> np.ndarray:
    """Euclidean norm of each row of (T, n) without overflow (1e200 stays 1e200); NaN -> 0."""
    a = np.where(np.isnan(a), 0.0, np.abs(a))
    scale = a.max(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(scale[:, None] > 0, a / scale[:, None], 0.0)
    return scale * np.sqrt((ratio**2).sum(axis=1))


def _magnitude(
    ep: Episode,
    field: str,
    values: np.ndarray,
    limit: float,
    what: str,
    unit: str,
    limits: PlausibilityLimits,
    sources: Mapping[str, str] | None,
) -> Finding | None:
    """A finding when ``values`` ((T,) magnitudes, NaN ignored) exceed ``limit``."""
    with np.errstate(invalid="ignore", over="ignore"):
        mag = np.where(np.isfinite(values), values, 0.0)
    peak = float(mag.max()) if mag.size else 0.0
    if not peak > limit:
        return None
    i = int(np.argmax(mag))
    n = int(np.sum(mag > limit))
    hard = peak > limits.hard_factor * limit
    grade = (
        f"beyond {limits.hard_factor:g} x the limit: not a measurement"
        if hard
        else f"suspicious (wrong unit?); {ALLOW_HINT}"
    )
    return Finding(
        ep.meta.episode_id,
        _where(ep, field, sources),
        field,
        f"{what} of {peak:.6g} {unit} at sample {i} (t={ep.t[i]:.3f} s), {n} samples over "
        f"the limit of {limit:g} {unit}; expected at most {limit:g} {unit} ({grade})",
        hard,
    )


def check_episode(
    ep: Episode,
    limits: PlausibilityLimits | None = None,
    *,
    sources: Mapping[str, str] | None = None,
) -> list[Finding]:
    """The findings of one episode's values and sample times against the limits.

    Args:
        ep: The episode (non-finite values are ignored here: :meth:`Episode.check_finite`
            reports them).
        limits: The limits (default :data:`DEFAULT_LIMITS`).
        sources: Per field, the file or topic it came from (named in the findings): a
            name inside the episode's ``meta.path`` folder, or an absolute path.

    Returns:
        The findings, in field order; empty when the episode is plausible.
    """
    lim = limits or DEFAULT_LIMITS
    n_lin = min(ep.dof, 3)
    out: list[Finding | None] = []
    for field in ("x", "x_ref_r"):
        a = np.abs(getattr(ep, field)[:, :n_lin]).max(axis=1)
        out.append(_magnitude(ep, field, a, lim.max_position_m, "position", "m", lim, sources))
    speed = _row_norm(ep.xd[:, :n_lin])
    force = _row_norm(ep.u_h[:, :n_lin])
    out.append(_magnitude(ep, "xd", speed, lim.max_speed_m_s, "speed", "m/s", lim, sources))
    out.append(_magnitude(ep, "u_h", force, lim.max_force_n, "force", "N", lim, sources))
    if ep.dof > 3:
        w = np.abs(ep.xd[:, 3:]).max(axis=1)
        tq = np.abs(ep.u_h[:, 3:]).max(axis=1)
        out.append(
            _magnitude(
                ep, "xd", w, lim.max_angular_speed_rad_s, "angular speed", "rad/s", lim, sources
            )
        )
        out.append(_magnitude(ep, "u_h", tq, lim.max_torque_nm, "torque", "N m", lim, sources))
    dt = np.diff(ep.t)
    med = float(np.median(dt))
    if not lim.min_period_s <= med <= lim.max_period_s:
        out.append(
            Finding(
                ep.meta.episode_id,
                _where(ep, "x", sources),
                "t",
                f"median sample period {med * 1e3:.4g} ms; expected {lim.min_period_s * 1e3:g} "
                f"to {lim.max_period_s * 1e3:g} ms (times in the wrong unit?); {ALLOW_HINT}",
                False,
            )
        )
    gap = float(dt.max())
    if gap > lim.max_gap_s:
        i = int(np.argmax(dt))
        out.append(
            Finding(
                ep.meta.episode_id,
                _where(ep, "x", sources),
                "t",
                f"gap of {gap:.4g} s after sample {i} (t={ep.t[i]:.3f} s); expected at most "
                f"{lim.max_gap_s:g} s between samples; {ALLOW_HINT}",
                False,
            )
        )
    return [f for f in out if f is not None]


def check_alignment(
    ep: Episode,
    topics: Iterable[TopicAlignment],
    limits: PlausibilityLimits | None = None,
    *,
    sources: Mapping[str, str] | None = None,
) -> list[Finding]:
    """The findings of a log's topic alignment: topics that miss or barely cover the poses.

    Args:
        ep: The episode built from the topics.
        topics: Its :class:`phri_intent.data.alignment.TopicAlignment` entries.
        limits: The limits (default :data:`DEFAULT_LIMITS`).
        sources: Per field, the file or topic it came from.

    Returns:
        The findings: a topic with no time in common with the poses is impossible; one
        covering less than ``min_overlap`` of them, or with fewer than
        ``min_sample_ratio`` times their samples (a truncated topic), is suspicious.
    """
    lim = limits or DEFAULT_LIMITS
    n = len(ep)
    out: list[Finding] = []
    for tp in topics:
        field = tp.field
        if field == "x":
            continue
        where = _where(ep, field, sources or {field: tp.source})
        outside, n_samples = tp.n_outside, tp.n_samples
        overlap = 1.0 - outside / n
        if outside >= n:
            out.append(
                Finding(
                    ep.meta.episode_id,
                    where,
                    field,
                    f"its timestamps do not overlap the pose timestamps at all (0 of {n} pose "
                    "samples inside its time range); expected the topics of one recording",
                    True,
                )
            )
        elif overlap < lim.min_overlap:
            out.append(
                Finding(
                    ep.meta.episode_id,
                    where,
                    field,
                    f"covers only {overlap:.1%} of the pose samples ({outside} of {n} outside "
                    f"its time range); expected at least {lim.min_overlap:.0%} (a truncated "
                    f"or misaligned topic?); {ALLOW_HINT}",
                    False,
                )
            )
        elif n_samples < lim.min_sample_ratio * n:
            out.append(
                Finding(
                    ep.meta.episode_id,
                    where,
                    field,
                    f"has {n_samples} samples for {n} poses; expected at least "
                    f"{lim.min_sample_ratio:g} x as many (a truncated topic?); {ALLOW_HINT}",
                    False,
                )
            )
    return out


def check_pose_coverage(
    ep: Episode,
    times: Mapping[str, np.ndarray],
    limits: PlausibilityLimits | None = None,
    *,
    sources: Mapping[str, str] | None = None,
) -> list[Finding]:
    """The finding of a pose topic that stops (or starts) well inside the other topics.

    The poses are the episode's timeline, so :func:`check_alignment` cannot see a pose
    log cut short: every other topic still covers the poses it has. Here each other
    topic's own samples are counted against the pose time range instead.

    Args:
        ep: The episode built from the topics.
        times: Per field, the topic's own absolute times (s), shape (n,); ``x`` is the pose.
        limits: The limits (default :data:`DEFAULT_LIMITS`); ``min_overlap`` applies.
        sources: Per field, the file or topic it came from.

    Returns:
        One suspicious finding naming the pose source when another topic has more than
        ``1 - min_overlap`` of its samples outside the pose time range.
    """
    lim = limits or DEFAULT_LIMITS
    t_pose = times["x"]
    slack = 2.5 * float(np.median(np.diff(t_pose))) if t_pose.size > 1 else 0.0
    lo, hi = t_pose[0] - slack, t_pose[-1] + slack
    worst: tuple[float, str, np.ndarray] | None = None
    for field, t in times.items():
        if field == "x" or t.size == 0:
            continue
        inside = float(np.mean((t >= lo) & (t <= hi)))
        if inside < lim.min_overlap and (worst is None or inside < worst[0]):
            worst = (inside, field, t)
    if worst is None:
        return []
    inside, field, t = worst
    other = _where(ep, field, sources)
    return [
        Finding(
            ep.meta.episode_id,
            _where(ep, "x", sources),
            "x",
            f"the poses span {t_pose[0] - t_pose[0]:.3f}-{t_pose[-1] - t_pose[0]:.3f} s but "
            f"{other} runs {t[0] - t_pose[0]:.3f}-{t[-1] - t_pose[0]:.3f} s: only "
            f"{inside:.1%} of its samples fall in the pose time range; expected at least "
            f"{lim.min_overlap:.0%} (a truncated pose log?); {ALLOW_HINT}",
            False,
        )
    ]


def enforce(findings: Sequence[Finding], *, allow_implausible: bool = False) -> None:
    """Raise on the findings, or log the suspicious ones as warnings.

    Args:
        findings: From :func:`check_episode` / :func:`check_alignment`.
        allow_implausible: Accept suspicious findings (logged as warnings); impossible ones
            still raise.

    Raises:
        ImplausibleDataError: A hard finding, or any finding without ``allow_implausible``;
            the message is the first such finding (file, episode, field, limit), with a
            count of the others.
    """
    blocking = [f for f in findings if f.hard or not allow_implausible]
    if blocking:
        more = f" (and {len(blocking) - 1} more findings)" if len(blocking) > 1 else ""
        raise ImplausibleDataError(f"implausible data: {blocking[0]}{more}")
    for f in findings:
        logger.warning("implausible data accepted: %s", f)


def check_period(
    episodes: Sequence[Episode], dt: float, *, what: str, tolerance: float = 0.1
) -> None:
    """Refuse episodes sampled at another period than a model's layout expects.

    A window of k samples then spans another time than the model was trained on.

    Args:
        episodes: The data.
        dt: The model's sample period (s).
        what: The model, for the message (e.g. the checkpoint path and its window).
        tolerance: Accepted relative deviation of an episode's median period.

    Raises:
        ImplausibleDataError: An episode's median period deviates by more than
            ``tolerance``; the message names the episode's file.
    """
    for ep in episodes:
        med = float(np.median(np.diff(ep.t)))
        if abs(med - dt) > tolerance * dt:
            raise ImplausibleDataError(
                f"{ep.meta.path or ep.meta.episode_id}: episode {ep.meta.episode_id!r} is "
                f"sampled every {med * 1e3:.4g} ms, but {what} expects {dt * 1e3:g} ms "
                f"(within {tolerance:.0%}); resample the data or use a model of its period"
            )


__all__ = [
    "ALLOW_HINT",
    "DEFAULT_LIMITS",
    "Finding",
    "ImplausibleDataError",
    "PlausibilityLimits",
    "check_alignment",
    "check_episode",
    "check_period",
    "enforce",
]
