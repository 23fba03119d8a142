"""One entry point for recorded and stored episodes: :func:`load_episodes`.

It accepts any mix of

- a project dataset folder (``metadata.json`` + ``episodes.parquet``, :mod:`.storage`),
- CSV trial folders: one trial, a subject folder of trials or a root of subject folders
  (:mod:`.csv_logs`),
- ROS bags: a ROS 1 ``.bag`` file, a ROS 2 bag folder (``metadata.yaml``) or a ``.mcap``
  file (:mod:`.bags`, needs the ``bags`` extra),

detects the format of each path (folders are searched recursively, in natural order, so
``trial_2`` comes before ``trial_10``; hidden folders are skipped) and concatenates the
episodes. :func:`load_with_report` also returns how each log was aligned and what was
skipped.

With ``wrench=WrenchConfig(...)`` the human force of every episode read from a CSV log or
a bag is conditioned (tare, deadband, low-pass:
:func:`phri_intent.data.wrench.condition_episode`, the arithmetic the ROS node runs
online) after the plausibility checks of the raw log. Project datasets are not
conditioned: they store episodes as they were written (e.g. by ``serve --record``, whose
samples were conditioned upstream already, or by an earlier conditioned load).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from phri_intent.data import bags, csv_logs, plausibility, storage
from phri_intent.data.alignment import AlignmentReport
from phri_intent.data.episode import Episode
from phri_intent.data.logs import LogFormatError
from phri_intent.data.mapping import TopicMapping
from phri_intent.data.plausibility import PlausibilityLimits
from phri_intent.data.wrench import WrenchConfig, condition_episode

logger = logging.getLogger(__name__)

#: Formats :func:`detect_format` tells apart.
FORMATS: tuple[str, ...] = ("dataset", "csv", "bag")
SHORT_POLICIES: tuple[str, ...] = ("error", "skip")


@dataclass(frozen=True)
class SkippedEpisode:
    """An episode left out by :func:`load_with_report`.

    Attributes:
        episode_id: Its id.
        path: Where it was read from.
        n_samples: Its length (samples).
        reason: Why it was left out.
    """

    episode_id: str
    path: str
    n_samples: int
    reason: str


@dataclass(frozen=True)
class LoadReport:
    """What :func:`load_with_report` read.

    Attributes:
        episodes: The episodes kept, in discovery order.
        alignments: Topic alignment of every CSV / bag episode read (kept or skipped).
        skipped: Episodes left out (only with ``on_short="skip"``).
        sources: ``(format, path)`` of every log or dataset read, in order.
    """

    episodes: tuple[Episode, ...]
    alignments: tuple[AlignmentReport, ...]
    skipped: tuple[SkippedEpisode, ...]
    sources: tuple[tuple[str, str], ...]


def detect_format(path: str | Path, mapping: TopicMapping | None = None) -> str | None:
    """The format of one path itself (no search below it), or None.

    Returns:
        ``"dataset"`` (a project dataset folder), ``"csv"`` (a trial folder holding the
        mapping's pose CSV), ``"bag"`` (a ``.bag`` / ``.mcap`` / ``.db3`` file or a ROS 2
        bag folder) or None.
    """
    path = Path(path)
    if storage.is_dataset(path):
        return "dataset"
    if bags.is_bag(path):
        return "bag"
    if csv_logs.is_trial_folder(path, mapping):
        return "csv"
    return None


def discover(path: str | Path, mapping: TopicMapping | None = None) -> list[tuple[str, Path]]:
    """Every loadable log or dataset at or below ``path``, as ``(format, path)``.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        LogFormatError: ``path`` is a file of no known format.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    fmt = detect_format(path, mapping)
    if fmt is not None:
        return [(fmt, path)]
    if path.is_file():
        if path.name == "metadata.json" or path.name == storage.EPISODES_FILE:
            return discover(path.parent, mapping)
        if csv_logs.is_trial_folder(path.parent, mapping) and path.suffix == ".csv":
            return [("csv", path.parent)]
        raise LogFormatError(
            f"{path}: unknown file format; expected a dataset folder (metadata.json + "
            f"{storage.EPISODES_FILE}), a CSV trial folder, or a ROS bag "
            f"({', '.join(bags.BAG_SUFFIXES)} file or ROS 2 bag folder)"
        )
    found: list[tuple[str, Path]] = []
    for child in sorted(path.iterdir(), key=csv_logs.natural_key):
        if child.name.startswith("."):
            continue  # hidden: e.g. a dataset being written by storage.save_dataset
        if child.is_dir():
            found.extend(discover(child, mapping))
        elif detect_format(child, mapping) == "bag":
            found.append(("bag", child))
    return found


def load_with_report(
    paths: str | Path | Sequence[str | Path],
    *,
    mapping: TopicMapping | None = None,
    min_length: int | None = None,
    on_short: str = "error",
    allow_nonfinite: bool = False,
    gap_factor: float = 2.5,
    limits: PlausibilityLimits | None = None,
    allow_implausible: bool = False,
    wrench: WrenchConfig | None = None,
) -> LoadReport:
    """Load episodes from any mix of datasets, CSV trial folders and bags, with a report.

    Args:
        paths: One path or several; folders are searched recursively.
        mapping: Topics / files and fields of CSV logs and bags (default: planar x, y).
        min_length: Shortest acceptable episode (samples), e.g. k + N = 175 for the paper's
            windows; None accepts any length >= 2.
        on_short: What to do with an episode shorter than ``min_length``: ``"error"``
            (raise) or ``"skip"`` (leave it out, list it in :attr:`LoadReport.skipped` and
            log a warning).
        allow_nonfinite: Accept NaN / inf in the predictor inputs (x, xd, u_h, x_ref_r).
            By default they are an error naming the file, field and row: a predictor must
            not silently train on them.
        gap_factor: CSV / bag sample gaps above ``gap_factor`` times the median period are
            counted in the alignment reports.
        limits: Plausibility limits every episode (and every log's topic alignment) is
            checked against (default
            :data:`phri_intent.data.plausibility.DEFAULT_LIMITS`).
        allow_implausible: Accept suspicious data (positions in mm, a truncated topic, ...)
            with a logged warning instead of an error; impossible values (beyond the
            limits' ``hard_factor``) are refused anyway.
        wrench: Conditioning of the human force ``u_h`` of every CSV / bag episode
            (:class:`phri_intent.data.wrench.WrenchConfig`: tare, deadband, low-pass,
            applied after the plausibility checks of the raw values); None or the
            default config (the identity) leave the logs as recorded. Not applied to
            project datasets. The config's ``dt`` is the sample period the filter
            assumes (the logs' rows, one per pose sample).

    Returns:
        The report; :attr:`LoadReport.episodes` holds the episodes in path order.

    Raises:
        FileNotFoundError: A path does not exist.
        LogFormatError: Nothing loadable was found, a log is malformed, two episodes share
            an id, or an episode is too short (with ``on_short="error"``).
        storage.DatasetError: A dataset folder is malformed.
        phri_intent.data.episode.EpisodeError: An input is not finite.
        phri_intent.data.plausibility.ImplausibleDataError: Data outside the limits; the
            message names the file, the episode, the field and the limit.
    """
    if on_short not in SHORT_POLICIES:
        raise ValueError(f"on_short must be one of {SHORT_POLICIES}, got {on_short!r}")
    if min_length is not None and min_length < 2:
        raise ValueError(f"min_length must be >= 2 samples or None, got {min_length}")
    path_list = [paths] if isinstance(paths, str | Path) else list(paths)
    if not path_list:
        raise ValueError("no paths given")
    mapping = mapping or TopicMapping()
    condition = None
    if wrench is not None and not wrench.is_identity:

        def condition(ep: Episode) -> Episode:
            return condition_episode(ep, wrench)

    sources: list[tuple[str, Path]] = []
    for p in path_list:
        found = discover(p, mapping)
        if not found:
            raise LogFormatError(
                f"{p}: no episodes found (looked for dataset folders with metadata.json, "
                f"CSV trial folders holding {mapping.x.file!r}, and ROS bags)"
            )
        sources.extend(found)

    loaded: list[Episode] = []
    alignments: list[AlignmentReport] = []
    for fmt, src in sources:
        if fmt == "dataset":
            for ep in storage.load_dataset(src):
                pq_file = str((src / storage.EPISODES_FILE).resolve())
                findings = plausibility.check_episode(
                    ep, limits, sources=dict.fromkeys(("x", "xd", "u_h", "x_ref_r"), pq_file)
                )
                plausibility.enforce(findings, allow_implausible=allow_implausible)
                loaded.append(ep)
        else:
            reader = csv_logs.read_trial if fmt == "csv" else bags.read_bag
            ep, rep = reader(
                src,
                mapping,
                allow_nonfinite=allow_nonfinite,
                gap_factor=gap_factor,
                limits=limits,
                allow_implausible=allow_implausible,
            )
            loaded.append(ep if condition is None else condition(ep))
            alignments.append(rep)

    seen: dict[str, str | None] = {}
    kept: list[Episode] = []
    skipped: list[SkippedEpisode] = []
    for ep in loaded:
        eid = ep.meta.episode_id
        if eid in seen:
            raise LogFormatError(
                f"episode id {eid!r} loaded twice: from {seen[eid]} and from {ep.meta.path}; "
                "pass each log once (ids are '<parent folder>/<trial or bag name>')"
            )
        seen[eid] = ep.meta.path
        if min_length is not None and len(ep) < min_length:
            reason = f"{len(ep)} samples, shorter than min_length = {min_length}"
            if on_short == "error":
                raise LogFormatError(
                    f"episode {eid!r} ({ep.meta.path}): {reason}; pass on_short='skip' to "
                    "leave such episodes out"
                )
            skipped.append(SkippedEpisode(eid, str(ep.meta.path), len(ep), reason))
            logger.warning("skipped episode %r (%s): %s", eid, ep.meta.path, reason)
            continue
        if not allow_nonfinite:
            ep.check_finite()
        kept.append(ep)
    return LoadReport(
        episodes=tuple(kept),
        alignments=tuple(alignments),
        skipped=tuple(skipped),
        sources=tuple((fmt, str(p)) for fmt, p in sources),
    )


def load_episodes(
    paths: str | Path | Sequence[str | Path],
    *,
    mapping: TopicMapping | None = None,
    min_length: int | None = None,
    on_short: str = "error",
    allow_nonfinite: bool = False,
    limits: PlausibilityLimits | None = None,
    allow_implausible: bool = False,
    wrench: WrenchConfig | None = None,
) -> list[Episode]:
    """Load episodes from datasets, CSV trial folders and ROS bags (format detected).

    Same arguments and errors as :func:`load_with_report`; skipped episodes are logged as
    warnings (use :func:`load_with_report` to get them as data).

    Returns:
        The episodes, in path order (folders: natural order).
    """
    return list(
        load_with_report(
            paths,
            mapping=mapping,
            min_length=min_length,
            on_short=on_short,
            allow_nonfinite=allow_nonfinite,
            limits=limits,
            allow_implausible=allow_implausible,
            wrench=wrench,
        ).episodes
    )


__all__ = [
    "FORMATS",
    "LoadReport",
    "SkippedEpisode",
    "detect_format",
    "discover",
    "load_episodes",
    "load_with_report",
]
