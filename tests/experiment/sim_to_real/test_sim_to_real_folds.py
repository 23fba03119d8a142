"""Sim-to-real folds: splits, recipes, one tiny fold end to end, the summary, the memory."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from s2r_synth import TINY, TINY_PRESET, synthetic_trial

from phri_intent.data.windows import split_validation
from phri_intent.experiment.protocols.sim_to_real import (
    MEMORY_ROWS,
    ROWS,
    FoldConfig,
    MemoryConfig,
    ScheduleConfig,
    SimToRealConfig,
    TwinConfig,
    fit_task_memory,
    person_folds,
    recipes,
    run_fold,
    summarize,
)
from phri_intent.predict.baselines import ConstantVelocity
from phri_intent.predict.config import ModelConfig
from phri_intent.predict.evaluate import evaluate
from phri_intent.predict.normalizer import Normalizer
from phri_intent.predict.window import LSTMPredictor
from phri_intent.report.sim_to_real import ROW_LABELS


def test_person_folds_hold_out_each_trial_within_its_person() -> None:
    eps = [synthetic_trial(f"a/{i}", "a") for i in range(3)]
    eps += [synthetic_trial(f"b/{i}", "b") for i in range(2)]
    eps.append(synthetic_trial("c/0", "c"))  # a single trial gives no fold
    folds = person_folds(eps)
    assert [test.meta.episode_id for _, test in folds] == ["a/0", "a/1", "a/2", "b/0", "b/1"]
    for train, test in folds:
        ids = {e.meta.episode_id for e in train}
        assert test.meta.episode_id not in ids
        assert {e.meta.subject for e in train} == {test.meta.subject}
        assert len(train) == (2 if test.meta.subject == "a" else 1)


def test_split_validation_cuts_out_the_middle_block() -> None:
    ep = synthetic_trial("a/0", "a", n=400)
    train, val = split_validation([ep], 0.25, TINY)
    assert [len(e) for e in train] == [150, 150] and len(val[0]) == 100
    np.testing.assert_array_equal(np.concatenate([train[0].x, val[0].x, train[1].x]), ep.x)
    assert [e.meta.episode_id for e in train] == ["a/0[head]", "a/0[rest]"]
    assert val[0].meta.episode_id == "a/0[val]"
    with pytest.raises(ValueError, match=r"a/0.*too short"):
        split_validation([synthetic_trial("a/0", "a", n=200)], 0.25, TINY)
    # two blocks, centred at 1/4 and 3/4, 12.5 % each; three training pieces around them
    ep = synthetic_trial("a/0", "a", n=800)
    train, val = split_validation([ep], 0.25, TINY, blocks=2)
    assert [len(e) for e in val] == [100, 100] and [len(e) for e in train] == [150, 300, 150]
    np.testing.assert_array_equal(val[0].x, ep.x[150:250])
    np.testing.assert_array_equal(val[1].x, ep.x[550:650])
    np.testing.assert_array_equal(
        np.concatenate([train[0].x, val[0].x, train[1].x, val[1].x, train[2].x]), ep.x
    )
    assert [e.meta.episode_id for e in val] == ["a/0[val0]", "a/0[val1]"]
    with pytest.raises(ValueError, match="blocks must be"):
        split_validation([ep], 0.25, TINY, blocks=0)


def test_recipes_are_named_and_read_their_schedules() -> None:
    cfg = SimToRealConfig(
        schedule=ScheduleConfig(epochs=3, fc_lr=1e-3, all_lr=2e-4, scratch_epochs=7),
        twins=TwinConfig(epochs=5, lr=4e-4),
    )
    got = {r.row: r for r in recipes(cfg)}
    assert list(got) == ["sim+ft-fc", "sim+ft-all", "sim+twin", "real-only"]
    assert (got["sim+ft-fc"].freeze, got["sim+ft-fc"].epochs, got["sim+ft-fc"].lr) == (
        "lstm",
        3,
        1e-3,
    )
    assert (got["sim+ft-all"].freeze, got["sim+ft-all"].lr) == ("none", 2e-4)
    assert got["sim+twin"].with_twins and (got["sim+twin"].epochs, got["sim+twin"].lr) == (5, 4e-4)
    assert got["real-only"].start == "scratch" and got["real-only"].lr is None
    assert got["real-only"].epochs == 7
    # the page names every row the protocol writes, and no name is a letter of a docs table
    assert set(ROW_LABELS) == set(ROWS)
    assert not any("(" in label[:1] for label in ROW_LABELS.values())


def test_run_fold_scores_every_row_and_untrained_model_equals_constant_velocity(
    tmp_path: Path,
) -> None:
    torch.set_num_threads(1)
    preset = tmp_path / "tiny.toml"
    preset.write_text(TINY_PRESET)
    cfg = SimToRealConfig(
        preset=str(preset),
        schedule=ScheduleConfig(epochs=2, scratch_epochs=2),
        folds=FoldConfig(stride=2, eval_stride=2),
        twins=TwinConfig(
            count=2,
            epochs=1,
            force_ratio=50.0,  # the synthetic trials' forces are no arm's
        ),
    )
    model_config, _ = cfg.configs()
    assert model_config == ModelConfig(hidden=8, layers=1, fc=(8,))
    # Zero-initialised residual head: the untrained model is constant velocity exactly.
    base = LSTMPredictor(model_config, TINY, Normalizer.identity(2), name="sim")
    trials = [synthetic_trial(f"p/{i}", "p", n=700, seed=i) for i in range(3)]
    fold = run_fold(base, trials[:2], trials[2], cfg)
    assert fold.test == "p/2" and fold.train == ["p/0", "p/1"]
    assert set(fold.scores) == set(ROWS)
    cv = fold.scores["constant-velocity"].trials[0].e_rms_mm
    assert fold.scores["sim-only"].trials[0].e_rms_mm == pytest.approx(cv, rel=1e-5)
    assert all(np.isfinite(v) for v in fold.val_e_rms_h50_mm.values())
    # Epoch 0 (the base model) is a candidate: a fine-tuned row is never worse than the base
    # model on the validation blocks it was selected by.
    val = fold.val_e_rms_h50_mm
    assert val["sim+ft-fc"] <= val["sim-only"] * (1 + 1e-5)
    assert val["sim+ft-all"] <= val["sim-only"] * (1 + 1e-5)
    assert set(fold.best_epoch) == {"sim+ft-fc", "sim+ft-all", "sim+twin", "real-only"}
    assert fold.best_epoch["sim+twin"] == cfg.twins.epochs  # the last epoch is kept
    assert fold.wall_s["twins"] > 0
    # Each memory row keeps one of the configured radii and is scored like the others.
    assert set(fold.memory_radius) == {f"{r}+mem" for r in MEMORY_ROWS}
    assert all(r in cfg.memory.radii for r in fold.memory_radius.values())
    for row in MEMORY_ROWS:
        assert np.isfinite(val[f"{row}+mem"])
    with pytest.raises(ValueError, match="also a training trial"):
        run_fold(base, trials, trials[0], cfg)

    s = summarize([fold, replace(fold, test="p/3")])
    assert set(s) == {"p", "pooled"} and s["pooled"]["n_trials"] == 2
    a = s["p"]["rows"]["sim+ft-fc"]["50"]["e_rms_mm"]
    c = s["p"]["rows"]["constant-velocity"]["50"]["e_rms_mm"]
    assert s["p"]["gain_h50"]["vs_constant_velocity"] == pytest.approx(1 - a / c)
    f = s["p"]["rows"]["sim+twin"]["50"]["e_rms_mm"]
    assert s["p"]["gain_h50"]["twin_vs_constant_velocity"] == pytest.approx(1 - f / c)


def test_task_memory_radius_is_cross_fitted_on_the_other_trials() -> None:
    cfg = SimToRealConfig(folds=FoldConfig(stride=2), memory=MemoryConfig(radii=(0.001, 1.0)))
    cv = ConstantVelocity(TINY)
    # Three repetitions of one path: each trial's future is in the other trials, so the
    # memory helps and the wide radius (no fading) must win the cross-fit.
    trials = [synthetic_trial(f"p/{i}", "p", n=700, seed=0) for i in range(3)]
    _, blocks = split_validation(trials, cfg.folds.val_fraction, TINY, cfg.folds.val_blocks)
    mp, radius, val = fit_task_memory(cv, trials, blocks, cfg)
    assert radius == 1.0 and len(mp.memory) > 0
    plain = evaluate(cv, blocks, horizons=(50,), stride=2).e_rms(50)[0]
    assert val < 0.5 * plain
    # One training trial: nothing to cross-fit; the first radius and no score.
    _, radius1, val1 = fit_task_memory(cv, trials[:1], blocks[:2], cfg)
    assert radius1 == 0.001 and np.isnan(val1)
