"""Synthetic CSV trial folders with known signals, shared by the data tests."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

#: Type of the ``make_trial`` fixture (tests/data/conftest.py): writes a trial folder.
#: Kept here, not in conftest.py, so that test modules can import it by a unique module
#: name (``from conftest import ...`` picks whichever conftest was imported last).
MakeTrial = Callable[..., Path]

#: Files and fields of the planar mapping, with a linear signal a + b t for each field, so
#: that linear interpolation is exact and the aligned values are known in closed form.
SIGNALS: dict[str, dict[str, tuple[float, float]]] = {
    "current_pose.csv": {
        "pose.position.x": (-0.38, 0.05),
        "pose.position.y": (-0.59, -0.02),
        "pose.position.z": (0.045, 0.0),
    },
    "current_velocity.csv": {
        "twist.linear.x": (0.05, 0.01),
        "twist.linear.y": (-0.02, 0.003),
        "twist.linear.z": (0.0, 0.0),
    },
    "human_wrench.csv": {
        "wrench.force.x": (3.0, -2.0),
        "wrench.force.y": (-1.0, 5.0),
        "wrench.force.z": (0.5, 0.0),
    },
    "robot_ref_pos.csv": {
        "pose.position.x": (-0.39, 0.05),
        "pose.position.y": (-0.60, 0.0),
        "pose.position.z": (0.045, 0.0),
    },
}

T0 = 1659516728.9  # absolute start (s), as in the recordings


def signal(file: str, column: str, t: np.ndarray) -> np.ndarray:
    """The known value of ``column`` of ``file`` at relative times ``t`` (s)."""
    a, b = SIGNALS[file][column]
    return a + b * np.asarray(t)


def write_topic(path: Path, t_recv: np.ndarray, t_header: np.ndarray, cols: dict) -> None:
    """Write one topic CSV in the recordings' layout (absolute times)."""
    secs = np.floor(t_header).astype(np.int64)
    df = pd.DataFrame(
        {
            "Time": t_recv,
            "header.seq": 1504 + np.arange(t_recv.size),
            "header.stamp.secs": secs,
            "header.stamp.nsecs": np.round((t_header - secs) * 1e9).astype(np.int64),
            "header.frame_id": "",
            **cols,
        }
    )
    df.to_csv(path, index=False, float_format="%.17g")


def source_times(folder: Path, file: str) -> np.ndarray:
    """Header-stamp times of one topic CSV, relative to :data:`T0` (s)."""
    df = pd.read_csv(folder / file)
    return (df["header.stamp.secs"].to_numpy() - T0) + 1e-9 * df["header.stamp.nsecs"].to_numpy()


def expected_field(
    folder: Path, file: str, columns: tuple[str, ...], t_rel: np.ndarray
) -> np.ndarray:
    """Values the alignment must give at ``t_rel``: the linear signal, held beyond the
    topic's first / last sample."""
    ts = source_times(folder, file)
    tc = np.clip(t_rel, ts[0], ts[-1])
    return np.stack([signal(file, c, tc) for c in columns], axis=1)
