from pathlib import Path

import numpy as np
import pytest

from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.protocols.streaming_vs_window import (
    equal_time_epochs,
    real_split,
    recommend,
    score,
)
from phri_intent.metrics import HORIZONS

LAYOUT = FeatureLayout(dof=2, window=16, horizon=max(HORIZONS), dt=0.008)


def _episode(n: int = 120) -> Episode:
    t = np.arange(n) * 0.008
    x = np.stack([0.1 * t, -0.2 * t], axis=1)
    return Episode(
        t=t,
        x=x,
        xd=np.gradient(x, 0.008, axis=0),
        u_h=np.zeros_like(x),
        u_r=np.full_like(x, np.nan),
        x_ref_r=x,
        x_ref_h=np.full_like(x, np.nan),
        meta=EpisodeMeta("e"),
    )


def test_score_is_zero_for_the_true_future_and_the_offset_otherwise() -> None:
    ep = _episode()
    k, n = LAYOUT.window, LAYOUT.horizon
    steps = np.arange(k - 1, len(ep) - n)
    truth = ep.x[steps[:, None] + np.arange(1, n + 1)[None, :]]
    s = score([truth], [ep], LAYOUT)
    assert set(s["e_rms_mm"]) == {str(h) for h in HORIZONS}
    assert all(v == 0.0 for v in s["e_rms_mm"].values())
    off = score([truth + np.array([0.003, 0.004])], [ep], LAYOUT)
    assert off["e_rms_mm"]["5"] == pytest.approx(5.0)
    assert off["e_max_mm"]["5"] == pytest.approx(5.0)


def _result(name: str, window: float, streaming: float) -> dict:
    return {
        "dataset": name,
        "window": {"e_rms_mm": {"20": window}},
        "streaming-equal-time": {"e_rms_mm": {"20": streaming}},
    }


def test_recommend_streaming_only_within_ten_percent_everywhere() -> None:
    choice, why = recommend([_result("real", 1.0, 1.05), _result("sim", 2.0, 2.1)])
    assert choice == "streaming" and "real: 1.05, sim: 1.05" in why
    choice, why = recommend([_result("real", 1.0, 1.05), _result("sim", 2.0, 2.4)])
    assert choice == "window" and "sim: 1.20" in why


def test_equal_time_epochs_is_bounded() -> None:
    assert equal_time_epochs(4, 10.0, 5.0) == 8
    assert equal_time_epochs(4, 1.0, 5.0) == 4  # never fewer than the window's epochs
    assert equal_time_epochs(4, 100.0, 1.0) == 40  # at most ten times as many
    assert equal_time_epochs(4, 1.0, 0.0) == 40


def test_real_split_of_a_missing_folder_is_none(tmp_path: Path) -> None:
    assert real_split(tmp_path / "absent") is None


def test_real_split_of_the_recordings(real_data_dir: Path) -> None:
    split = real_split(real_data_dir)
    assert split is not None
    train, val, test = split
    assert [e.meta.episode_id for e in test] == ["adriano/trial_3", "davide/trial_5"]
    assert [e.meta.episode_id for e in val] == ["adriano/trial_2"]
    assert len(train) == 5
