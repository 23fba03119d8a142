"""Reading recorded trials: one folder of per-topic CSV files, exported from a rosbag.

A trial folder holds one CSV per ROS topic (``current_pose.csv``, ``current_velocity.csv``,
``human_wrench.csv``, ``robot_ref_pos.csv``). Each starts with ``Time`` (the receive time,
s) and ``header.seq``, then the flattened message fields (``header.stamp.secs``,
``pose.position.x``, ``twist.linear.x``, ``wrench.force.x``, ...): which files and fields
are read is a :class:`~phri_intent.data.mapping.TopicMapping`.

The topics are aligned on time onto the pose timestamps
(:mod:`phri_intent.data.alignment`), as a ROS bag's are (:mod:`phri_intent.data.bags`,
whose message fields have the same dotted names); the steps every log reader shares are
in :mod:`phri_intent.data.logs`. Time source: by default the message header stamps
(``time_source="header"``); ``time_source="receive"`` uses the ``Time`` column.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np
import pandas as pd

from phri_intent.data.alignment import AlignmentReport
from phri_intent.data.episode import Episode
from phri_intent.data.logs import LogFormatError, LogReader, RawLog, first_not_increasing
from phri_intent.data.mapping import (
    MAPPED_FIELDS,
    ChannelSpec,
    TopicMapping,
    channel_values,
)
from phri_intent.data.plausibility import PlausibilityLimits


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


def _check_rows(path: Path) -> None:
    """Every data line has the header's number of fields (a cut line is refused).

    pandas fills the missing fields of a short line with NaN and reads on; a log cut in the
    middle of a line (a recorder killed, a copy interrupted) would then lose its tail
    silently, or keep a half-written row whose mapped fields happen to be complete.

    Raises:
        LogFormatError: The file is not text, or a line has fewer or more fields than the
            header (names the file, the line and the first missing field).
    """
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            rows = csv.reader(fh)
            header = next(rows, None)
            if header is None:
                return  # empty: pandas says so
            for row in rows:
                if not row:
                    continue  # a blank line (pandas skips it too)
                if len(row) < len(header):
                    missing = header[len(row)]
                    raise LogFormatError(
                        f"{path}: line {rows.line_num} has {len(row)} of the header's "
                        f"{len(header)} fields: field {missing!r} and the ones after it are "
                        f"missing (its last field is {row[-1]!r}); the file was cut in the "
                        "middle of a line? Remove that line or re-export the log"
                    )
                if len(row) > len(header):
                    raise LogFormatError(
                        f"{path}: line {rows.line_num} has {len(row)} fields, the header "
                        f"{len(header)} ({header[-1]!r} is the last named field)"
                    )
    except (UnicodeDecodeError, csv.Error) as e:
        raise LogFormatError(f"{path}: cannot be read as CSV: {e}") from e


def _read_topic_csv(
    path: Path, spec: ChannelSpec, time_source: str, allow_nonfinite: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Times (S,) and channel values (S, n_axes) of one topic's CSV."""
    _check_rows(path)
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
    i = first_not_increasing(t)
    if i is not None:
        raise LogFormatError(
            f"{path}: {time_source} time must increase strictly; data row {i} (line {i + 2}) "
            f"at {t[i]!r} s does not come after row {i - 1} at {t[i - 1]!r} s"
        )
    return t, channel_values(spec, cols)


class TrialReader(LogReader):
    """Reads one trial folder of per-topic CSVs (``.../<subject>/<trial>``).

    Calling it (:data:`read_trial`) returns the episode, with ``meta.episode_id =
    "<subject>/<trial>"`` and ``meta.source = "csv"``, and its alignment report; see
    :meth:`LogReader.__call__` for the arguments. A file or column that is missing, a
    value that is not a number or not finite, or times that do not increase raise a
    :class:`LogFormatError` naming the file, column and row.
    """

    def read_raw(self, path: str | Path, mapping: TopicMapping, allow_nonfinite: bool) -> RawLog:
        """Read the mapped CSV files of the trial folder ``path``."""
        folder = Path(path)
        if not folder.is_dir():
            raise LogFormatError(
                f"{folder}: not a trial folder (does not exist or is not a folder)"
            )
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
            raise LogFormatError(
                f"{folder / mapping.x.file}: needs >= 2 samples, has {t_pose.size}"
            )
        return RawLog(
            channels=raw,
            sources={name: mapping.channel(name).file for name in MAPPED_FIELDS},
            episode_id=episode_id,
            subject=subject,
            source="csv",
            path=folder,
        )


#: Read one trial folder of per-topic CSVs into an :class:`Episode` (see
#: :class:`TrialReader`).
read_trial = TrialReader()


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
    "TrialReader",
    "find_trials",
    "is_trial_folder",
    "natural_key",
    "read_trial",
    "read_trials",
]
