"""A recorded CSV trial as the stream of messages the node would have received (replay)."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from phri_intent.data.mapping import MAPPED_FIELDS, TopicMapping


@dataclass(frozen=True)
class ReplayMessage:
    """One message of a recorded trial, as its CSV row has it.

    Attributes:
        channel: ``x``, ``xd``, ``u_h`` or ``x_ref_r``.
        stamp: ``(sec, nsec)`` header stamp.
        receive_time: The recorder's ``Time`` (s).
        frame_id: ``header.frame_id``.
        fields: Every flattened message field of the row (``pose.position.x``, ...).
    """

    channel: str
    stamp: tuple[int, int]
    receive_time: float
    frame_id: str
    fields: dict[str, float]


def trial_messages(folder: str | Path, mapping: TopicMapping | None = None) -> list[ReplayMessage]:
    """The messages of a CSV trial folder, in header-stamp order (pose first on ties).

    Args:
        folder: A trial folder of per-topic CSVs (see :mod:`phri_intent.data.csv_logs`).
        mapping: Files per channel (default planar mapping).

    Raises:
        FileNotFoundError: A topic's CSV is missing.
        ValueError: A CSV lacks the header stamp columns.
    """
    import pandas as pd

    mapping = mapping or TopicMapping()
    folder = Path(folder)
    out: list[tuple[int, int, int, ReplayMessage]] = []
    for order, channel in enumerate(MAPPED_FIELDS):
        path = folder / mapping.channel(channel).file
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such file (channel {channel!r})")
        df = pd.read_csv(path, keep_default_na=False)
        for col in ("header.stamp.secs", "header.stamp.nsecs"):
            if col not in df.columns:
                raise ValueError(f"{path}: no column {col!r}")
        value_cols = [
            c
            for c in df.columns
            if c not in ("Time", "header.seq", "header.frame_id")
            and not c.startswith("header.stamp")
        ]
        secs = df["header.stamp.secs"].to_numpy(dtype=np.int64)
        nsecs = df["header.stamp.nsecs"].to_numpy(dtype=np.int64)
        recv = df["Time"].to_numpy(dtype=np.float64) if "Time" in df.columns else np.zeros(len(df))
        frames = df["header.frame_id"].astype(str).to_numpy() if "header.frame_id" in df else None
        vals = {c: pd.to_numeric(df[c]).to_numpy(dtype=np.float64) for c in value_cols}
        for i in range(len(df)):
            out.append(
                (
                    int(secs[i]),
                    int(nsecs[i]),
                    order,
                    ReplayMessage(
                        channel,
                        (int(secs[i]), int(nsecs[i])),
                        float(recv[i]),
                        "" if frames is None else str(frames[i]),
                        {c: float(v[i]) for c, v in vals.items()},
                    ),
                )
            )
    out.sort(key=lambda r: (r[0], r[1], r[2]))
    return [r[3] for r in out]


def set_field(msg: Any, dotted: str, value: float) -> None:
    """Set the field ``dotted`` (e.g. ``pose.position.x``) of a ROS message to ``value``."""
    *path, last = dotted.split(".")
    obj = msg
    for part in path:
        obj = getattr(obj, part)
    setattr(obj, last, value)


def wait_for_subscribers(
    pubs: Mapping[str, Any],
    count: Callable[[Any], int],
    min_subscribers: int,
    what: str,
    topics: Mapping[str, str],
) -> None:
    """Wait (up to 30 s) until each publisher has ``min_subscribers`` (both ROS replays).

    Args:
        pubs: Publisher per channel.
        count: The subscribers a publisher has (the client library's own call).
        min_subscribers: How many to wait for on every topic.
        what: What is counted, as the error names it (``subscriber`` / ``subscription``).
        topics: Topic per channel (named in the error).

    Raises:
        TimeoutError: Fewer than ``min_subscribers`` on some topic after 30 s.
    """
    deadline = time.monotonic() + 30.0
    while any(count(p) < min_subscribers for p in pubs.values()):
        if time.monotonic() > deadline:
            raise TimeoutError(
                f"fewer than {min_subscribers} {what}(s) on {list(topics.values())} after 30 s"
            )
        time.sleep(0.05)


def publish_at_stamps(
    built: Sequence[tuple[ReplayMessage, Any]],
    publish: Callable[[str, Any], None],
    *,
    rate_scale: float = 1.0,
    on_publish: Callable[[ReplayMessage, float], None] | None = None,
    idle: Callable[[float], None] | None = None,
) -> int:
    """Publish a replay's messages spaced as their header stamps (both ROS nodes' replays).

    Args:
        built: (message, the ROS message built from it) pairs, in stamp order.
        publish: Sends one ROS message on a channel (``x``, ``xd``, ``u_h``, ``x_ref_r``).
        rate_scale: Faster (> 1) or slower (< 1) than recorded.
        on_publish: Called with each message and its ``time.perf_counter()`` once sent.
        idle: Called, instead of sleeping, with the time left (s) before the next message
            is due; it must return within that time (a receiver's poll in this thread).

    Returns:
        Messages published.
    """
    if not built:
        return 0
    first = built[0][0]
    t0 = float(first.stamp[0]) + 1e-9 * first.stamp[1]
    start = time.perf_counter() + 0.05
    for m, msg in built:
        due = start + (float(m.stamp[0]) + 1e-9 * m.stamp[1] - t0) / rate_scale
        while (wait := due - time.perf_counter()) > 0:
            if idle is not None:
                idle(wait)
            else:
                time.sleep(min(wait, 0.002) if wait > 0.0005 else 0)
        publish(m.channel, msg)
        if on_publish is not None:
            on_publish(m, time.perf_counter())
    return len(built)
