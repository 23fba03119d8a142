"""load_episodes: format detection, discovery order, skipping short episodes, real data."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
import torch
from synth_logs import MakeTrial

from phri_intent.data.episode import Episode, EpisodeError
from phri_intent.data.io import detect_format, discover, load_episodes, load_with_report
from phri_intent.data.logs import LogFormatError
from phri_intent.data.storage import save_dataset
from phri_intent.data.wrench import WrenchConfig

torch.set_num_threads(1)


def test_one_trial_a_subject_and_a_root(tmp_path: Path, make_trial: MakeTrial) -> None:
    for rel in ("root/bob/trial_10", "root/bob/trial_2", "root/amy/trial_1"):
        make_trial(tmp_path / rel, n=20)
    ids = [e.meta.episode_id for e in load_episodes(tmp_path / "root")]
    assert ids == ["amy/trial_1", "bob/trial_2", "bob/trial_10"]
    assert [e.meta.episode_id for e in load_episodes(tmp_path / "root" / "bob")] == ids[1:]
    one = load_episodes(tmp_path / "root" / "bob" / "trial_2")
    assert [e.meta.subject for e in one] == ["bob"]
    both = load_episodes([tmp_path / "root/amy", str(tmp_path / "root/bob/trial_10")])
    assert [e.meta.episode_id for e in both] == ["amy/trial_1", "bob/trial_10"]


def test_mixed_formats_are_detected(tmp_path: Path, make_trial: MakeTrial) -> None:
    make_trial(tmp_path / "logs" / "amy" / "trial_1", n=20)
    eps = load_episodes(tmp_path / "logs")
    save_dataset([e.with_meta(episode_id="stored-1") for e in eps], tmp_path / "logs" / "ds")
    assert detect_format(tmp_path / "logs" / "ds") == "dataset"
    assert detect_format(tmp_path / "logs" / "amy" / "trial_1") == "csv"
    assert detect_format(tmp_path / "logs") is None
    report = load_with_report(tmp_path / "logs")
    assert [fmt for fmt, _ in report.sources] == ["csv", "dataset"]
    assert [e.meta.episode_id for e in report.episodes] == ["amy/trial_1", "stored-1"]
    np.testing.assert_array_equal(report.episodes[0].x, report.episodes[1].x)
    assert len(report.alignments) == 1  # datasets need no alignment
    # a file inside a dataset or trial folder points at that folder
    assert discover(tmp_path / "logs" / "ds" / "metadata.json") == [
        ("dataset", tmp_path / "logs" / "ds")
    ]


def test_no_trials_and_missing_paths(tmp_path: Path) -> None:
    (tmp_path / "empty" / "sub").mkdir(parents=True)
    (tmp_path / "empty" / "notes.txt").write_text("hello")
    with pytest.raises(LogFormatError, match="no episodes found.*current_pose.csv"):
        load_episodes(tmp_path / "empty")
    with pytest.raises(FileNotFoundError, match="nope"):
        load_episodes(tmp_path / "nope")
    with pytest.raises(LogFormatError, match="unknown file format"):
        load_episodes(tmp_path / "empty" / "notes.txt")
    with pytest.raises(ValueError, match="no paths"):
        load_episodes([])


def test_short_episodes_error_or_skip_with_report(
    tmp_path: Path, make_trial: MakeTrial, caplog: pytest.LogCaptureFixture
) -> None:
    make_trial(tmp_path / "s" / "trial_1", n=200)
    make_trial(tmp_path / "s" / "trial_2", n=100)
    assert len(load_episodes(tmp_path)) == 2  # no min_length: all kept
    with pytest.raises(LogFormatError, match=r"'s/trial_2'.*100 samples.*175.*on_short='skip'"):
        load_episodes(tmp_path, min_length=175)
    with caplog.at_level(logging.WARNING, logger="phri_intent.data.io"):
        report = load_with_report(tmp_path, min_length=175, on_short="skip")
    assert [e.meta.episode_id for e in report.episodes] == ["s/trial_1"]
    assert [(s.episode_id, s.n_samples) for s in report.skipped] == [("s/trial_2", 100)]
    assert "s/trial_2" in caplog.text
    with pytest.raises(ValueError, match="on_short"):
        load_episodes(tmp_path, on_short="drop")


def test_duplicate_ids_are_an_error(tmp_path: Path, make_trial: MakeTrial) -> None:
    folder = make_trial(tmp_path / "s" / "trial_1", n=20)
    with pytest.raises(LogFormatError, match="'s/trial_1' loaded twice"):
        load_episodes([folder, folder])


def test_nonfinite_in_a_dataset_is_an_error_by_default(
    tmp_path: Path, make_trial: MakeTrial
) -> None:
    ep = load_episodes(make_trial(tmp_path / "s" / "trial_1", n=20))[0]
    ep.xd[3, 1] = np.nan
    save_dataset([ep], tmp_path / "ds")
    with pytest.raises(EpisodeError, match=r"'xd'.*sample 3"):
        load_episodes(tmp_path / "ds")
    assert np.isnan(load_episodes(tmp_path / "ds", allow_nonfinite=True)[0].xd[3, 1])


def test_real_recordings(real_data_dir: Path) -> None:
    report = load_with_report(real_data_dir)
    eps = report.episodes
    lengths = {e.meta.episode_id: len(e) for e in eps}
    # One sample per row of each trial's current_pose.csv.
    assert lengths == {
        "adriano/trial_1": 4161,
        "adriano/trial_2": 4476,
        "adriano/trial_3": 3933,
        "davide/trial_1": 1992,
        "davide/trial_2": 1983,
        "davide/trial_3": 2499,
        "davide/trial_4": 2493,
        "davide/trial_5": 2494,
    }
    for e in eps:
        assert e.dof == 2
        e.check_finite()
        assert e.t[0] == 0.0
        assert 0.0075 < np.median(np.diff(e.t)) < 0.0085
        assert np.max(np.diff(e.t)) < 0.030
        assert np.max(np.abs(e.u_h)) < 60.0  # forces reach about 30 N
        assert e.meta.source == "csv" and e.meta.controller == "cgt"
    dur = {e.meta.episode_id: e.duration for e in eps}
    assert all(31 <= dur[f"adriano/trial_{i}"] <= 36 for i in (1, 2, 3))
    assert all(15 <= dur[f"davide/trial_{i}"] <= 17 for i in (1, 2))
    assert all(19 <= dur[f"davide/trial_{i}"] <= 21 for i in (3, 4, 5))
    trajectories = [e.meta.trajectory for e in eps]
    assert trajectories == ["curved"] * 3 + ["linear"] * 2 + ["sine"] * 3
    # adriano/trial_2's velocity, wrench and reference lack the pose's first sample
    a2 = next(a for a in report.alignments if a.episode_id == "adriano/trial_2")
    assert {t.field: t.n_samples for t in a2.topics} == {
        "x": 4476, "xd": 4475, "u_h": 4475, "x_ref_r": 4475
    }  # fmt: skip


def test_real_recordings_round_trip_through_storage(real_data_dir: Path, tmp_path: Path) -> None:
    eps = load_episodes(real_data_dir / "davide" / "trial_1")
    back = load_episodes(save_dataset(eps, tmp_path / "ds"))
    assert back[0].meta == eps[0].meta
    np.testing.assert_array_equal(back[0].u_h, eps[0].u_h)


# ---------------------------------------------------------------------------- wrench option
_FIELDS = ("t", "x", "xd", "u_h", "u_r", "x_ref_r", "x_ref_h")


def _same_bits(a: Episode, b: Episode) -> bool:
    return a.meta == b.meta and all(
        getattr(a, f).tobytes() == getattr(b, f).tobytes() for f in _FIELDS
    )


def test_wrench_default_leaves_the_recordings_bit_identical(real_data_dir: Path) -> None:
    raw = load_episodes(real_data_dir)
    eps = load_episodes(real_data_dir, wrench=WrenchConfig())  # the default config
    assert len(eps) == len(raw) == 8
    assert all(_same_bits(a, b) for a, b in zip(raw, eps, strict=True))
    # A tare over 0.5 s (62 samples) on a real trial: 0 N while the bias is measured, then
    # the raw force minus the mean of those samples (module docstring of data/wrench).
    trial = real_data_dir / "davide" / "trial_3"
    (before,) = load_episodes(trial)
    (tared,) = load_episodes(trial, wrench=WrenchConfig(tare_samples=62))
    bias = before.u_h[:62].mean(axis=0)
    np.testing.assert_array_equal(tared.u_h[:61], 0.0)
    np.testing.assert_allclose(tared.u_h[61:], before.u_h[61:] - bias, rtol=0, atol=1e-12)
    assert not np.array_equal(tared.u_h, before.u_h)


def test_wrench_conditions_csv_logs_not_datasets(tmp_path: Path, make_trial: MakeTrial) -> None:
    trial = make_trial(tmp_path / "logs" / "s" / "trial_1", n=120)
    (raw,) = load_episodes(trial)
    cfg = WrenchConfig(tare_samples=10, deadband_n=0.25)
    (ep,) = load_episodes(trial, wrench=cfg)
    # Tare then a continuous deadband, per axis: sign(g) * max(|g| - d, 0), g = f - bias.
    g = raw.u_h[9:] - raw.u_h[:10].mean(axis=0)
    np.testing.assert_array_equal(ep.u_h[:9], 0.0)
    np.testing.assert_allclose(
        ep.u_h[9:], np.sign(g) * np.maximum(np.abs(g) - 0.25, 0.0), rtol=0, atol=1e-12
    )
    assert np.abs(g).max() > 0.25  # the signal is not all inside the deadband
    for f in ("t", "x", "xd", "x_ref_r"):
        np.testing.assert_array_equal(getattr(ep, f), getattr(raw, f))
    # A project dataset is stored as written: the option leaves it alone.
    ds = save_dataset([raw], tmp_path / "ds")
    (stored,) = load_episodes(ds, wrench=cfg)
    assert _same_bits(stored, raw)
