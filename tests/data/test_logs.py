"""What every log reader shares: the trajectory guess, one reader frame, the old paths."""

from __future__ import annotations

import numpy as np

from phri_intent.data import bags, csv_logs
from phri_intent.data.logs import LogReader, infer_trajectory


def test_infer_trajectory() -> None:
    s = np.linspace(0, 1, 400)[:, None]
    line = np.hstack([0.5 * s, np.full_like(s, -0.6)])
    there_back = np.hstack([0.4 * np.sin(np.pi * s), -0.6 + 0.2 * np.sin(np.pi * s) ** 2])
    s_shape = np.hstack([0.5 * s, -0.6 + 0.15 * np.sin(2 * np.pi * s)])
    assert infer_trajectory(line) == "linear"
    assert infer_trajectory(there_back) == "curved"
    assert infer_trajectory(s_shape) == "sine"
    assert infer_trajectory(np.zeros((10, 2))) == "unknown"


def test_csv_and_bag_readers_share_one_frame() -> None:
    # One signature and one alignment path for both formats (data/logs.py).
    assert isinstance(csv_logs.read_trial, LogReader)
    assert isinstance(bags.read_bag, LogReader)
    assert type(csv_logs.read_trial).__call__ is type(bags.read_bag).__call__
