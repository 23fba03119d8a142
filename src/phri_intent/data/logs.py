"""What every recorded-log reader shares: from raw topics to a checked episode.

A reader (:class:`LogReader`: CSV trial folders in :mod:`phri_intent.data.csv_logs`, ROS
bags in :mod:`phri_intent.data.bags`) reads a log's mapped topics as they were recorded
(:class:`RawLog`); :func:`logged_episode` then aligns them onto the pose timestamps
(:func:`phri_intent.data.alignment.align_onto`), names the nominal trajectory
(:func:`infer_trajectory`), builds the :class:`~phri_intent.data.episode.Episode` and
checks it against the plausibility limits (:mod:`phri_intent.data.plausibility`).

Time source: by default the message header stamps (``time_source="header"``). In the
project's recordings the four topics of one control step carry the same header stamp,
so the alignment is exact, while receive times (``Time``) drift by up to ~7 ms between
topics and can be 4 us apart. ``time_source="receive"`` uses the receive times.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from phri_intent.data import plausibility
from phri_intent.data.alignment import AlignmentReport, align_onto
from phri_intent.data.episode import Episode, EpisodeError, EpisodeMeta
from phri_intent.data.mapping import MAPPED_FIELDS, TopicMapping
from phri_intent.data.plausibility import PlausibilityLimits


class LogFormatError(ValueError):
    """A recorded log (CSV trial folder or ROS bag) cannot be read as an episode."""


@dataclass(frozen=True)
class RawLog:
    """One log's mapped topics as recorded, before alignment.

    Attributes:
        channels: Per mapped field (``x``, ``xd``, ``u_h``, ``x_ref_r``): its own absolute
            times (s), shape (n,), and values, shape (n, dof).
        sources: Per mapped field, the file or topic it was read from.
        episode_id: Id of the episode (``"<parent folder>/<trial or bag name>"``).
        subject: Who guided the robot (the parent folder's name).
        source: ``csv`` or ``bag``.
        path: Folder or bag it came from.
    """

    channels: dict[str, tuple[np.ndarray, np.ndarray]]
    sources: dict[str, str]
    episode_id: str
    subject: str
    source: str
    path: Path


class LogReader(ABC):
    """A reader of one recorded log: call it with the log's path to get its episode.

    Subclasses read the raw topics (:meth:`read_raw`); the call aligns and checks them
    (:func:`logged_episode`), the same for every log format.
    """

    @abstractmethod
    def read_raw(self, path: str | Path, mapping: TopicMapping, allow_nonfinite: bool) -> RawLog:
        """Read the mapped topics of the log at ``path`` (see :meth:`__call__`)."""

    def __call__(
        self,
        path: str | Path,
        mapping: TopicMapping | None = None,
        *,
        allow_nonfinite: bool = False,
        gap_factor: float = 2.5,
        controller: str = "cgt",
        limits: PlausibilityLimits | None = None,
        allow_implausible: bool = False,
    ) -> tuple[Episode, AlignmentReport]:
        """Read one log as an :class:`Episode`.

        Args:
            path: The log (a trial folder, a bag; see the reader).
            mapping: Files / topics and fields to read (default: the planar mapping).
            allow_nonfinite: Accept NaN / inf / empty values in mapped fields (they
                propagate into the episode); by default they are an error naming the
                file or topic, the field and the row or message.
            gap_factor: Sample gaps above ``gap_factor`` times the pose's median period
                are counted in the report.
            controller: Controller the trial was recorded with (the recordings: ``cgt``).
            limits: Plausibility limits (default
                :data:`phri_intent.data.plausibility.DEFAULT_LIMITS`).
            allow_implausible: Accept suspicious values (logged as warnings) instead of
                raising; impossible ones still raise.

        Returns:
            The episode (``t`` relative, starting at 0 s; ``u_r`` and ``x_ref_h`` NaN;
            ``meta.episode_id = "<parent folder>/<trial or bag name>"``,
            ``meta.subject`` the parent folder's name, ``meta.trajectory`` inferred by
            :func:`infer_trajectory`) and its alignment report.

        Raises:
            LogFormatError: A file, topic or field is missing, a value is not a number
                or is not finite, or times do not increase; the message names the file
                or topic, the field and the row or message.
            phri_intent.data.plausibility.ImplausibleDataError: Values or topic
                alignment outside the limits (the message names the file and field).
        """
        raw = self.read_raw(path, mapping or TopicMapping(), allow_nonfinite)
        return logged_episode(
            raw.channels,
            raw.sources,
            gap_factor=gap_factor,
            episode_id=raw.episode_id,
            subject=raw.subject,
            controller=controller,
            source=raw.source,
            path=raw.path,
            limits=limits,
            allow_implausible=allow_implausible,
        )


def first_not_increasing(t: np.ndarray) -> int | None:
    """Index of the first time of ``t`` (s, (T,)) not after the one before it, else None."""
    bad = np.diff(t) <= 0
    return int(np.argmax(bad)) + 1 if bool(np.any(bad)) else None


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
    times = {name: raw[name][0] for name in MAPPED_FIELDS}
    findings += plausibility.check_pose_coverage(ep, times, limits, sources=sources)
    plausibility.enforce(findings, allow_implausible=allow_implausible)
    return ep, AlignmentReport(episode_id, str(path), float(t_pose[0]), tuple(reports))
