import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from predict_synth import TINY, TINY_MODEL, TINY_TRAIN, wavy_episode

from phri_intent.data.windows import make_windows
from phri_intent.predict.checkpoint import save_checkpoint
from phri_intent.predict.evaluate import evaluate
from phri_intent.predict.load import load_lstm, load_predictor
from phri_intent.predict.window import fit_normalizer
from phri_intent.training.config import TrainConfig, load_preset
from phri_intent.training.loop import EpochStats
from phri_intent.training.window import train_model

torch.set_num_threads(1)

TRAIN = [wavy_episode(s) for s in range(3)]
VAL = [wavy_episode(10)]


def _train(**kw):
    train, val = kw.pop("train", TRAIN), kw.pop("val", VAL)
    args = {"model_config": TINY_MODEL, "train_config": TINY_TRAIN, "layout": TINY}
    args.update(kw)
    return train_model(train, val, **args)


def test_same_seed_same_weights_other_seed_other_weights() -> None:
    a, b = _train(), _train()
    c = _train(train_config=replace(TINY_TRAIN, seed=1))
    for (k, va), vb in zip(
        a.predictor.module.state_dict().items(),
        b.predictor.module.state_dict().values(),
        strict=True,
    ):
        assert torch.equal(va, vb), k
    assert [h.train_loss for h in a.history] == [h.train_loss for h in b.history]
    assert any(
        not torch.equal(va, vc)
        for va, vc in zip(
            a.predictor.module.state_dict().values(),
            c.predictor.module.state_dict().values(),
            strict=True,
        )
    )


def test_history_best_epoch_and_provenance() -> None:
    r = _train(train_config=replace(TINY_TRAIN, epochs=3))
    assert [h.epoch for h in r.history] == [0, 1, 2, 3]
    vals = [h.val_e_rms_mm for h in r.history]
    assert r.best_epoch == int(np.argmin(vals))
    # The returned weights are the best epoch's: re-scoring them gives its validation error.
    scored = evaluate(r.predictor, VAL, horizons=(TINY.horizon,), stride=TINY_TRAIN.val_stride)
    assert scored.e_rms(TINY.horizon)[0] == pytest.approx(vals[r.best_epoch], rel=1e-5)
    assert r.history[1].lr == pytest.approx(TINY_TRAIN.lr)
    assert r.history[2].lr == pytest.approx(TINY_TRAIN.lr * 0.05 ** (1 / 30))
    prov = r.predictor.provenance
    assert prov["train_episodes"] == ["wavy-0", "wavy-1", "wavy-2"] and prov["val_episodes"] == [
        "wavy-10"
    ]
    assert prov["best_epoch"] == r.best_epoch


def test_normalizer_is_fitted_on_training_episodes_only() -> None:
    r = _train()
    w_train = make_windows(TRAIN, TINY, stride=TINY_TRAIN.stride)
    expected = fit_normalizer(w_train.features, w_train.target, TINY, TINY_MODEL)
    np.testing.assert_allclose(r.predictor.normalizer.input_std, expected.input_std)
    np.testing.assert_allclose(r.predictor.normalizer.target_std, expected.target_std)
    w_all = make_windows(TRAIN + VAL, TINY, stride=TINY_TRAIN.stride)
    leaky = fit_normalizer(w_all.features, w_all.target, TINY, TINY_MODEL)
    assert not np.allclose(r.predictor.normalizer.input_std, leaky.input_std)
    assert r.predictor.provenance["n_train_windows"] == len(w_train)


def test_validation_episodes_must_be_held_out() -> None:
    with pytest.raises(ValueError, match="both in the training and the validation"):
        _train(val=[TRAIN[1]])


def test_training_learns_a_learnable_motion() -> None:
    # Sinusoidal motion: constant velocity (the untrained residual model) misses the
    # curvature that the force (M xdd + C xd) reveals; training must reduce the error.
    cfg = TrainConfig(epochs=6, batch_size=32, lr=1e-2, stride=1, val_stride=2, seed=0)
    r = _train(train=[wavy_episode(s, n=300) for s in range(4)], train_config=cfg)
    assert r.history[r.best_epoch].val_e_rms_mm < 0.8 * r.history[0].val_e_rms_mm


def test_init_really_continues_from_the_checkpoint(tmp_path: Path) -> None:
    first = _train(train_config=replace(TINY_TRAIN, epochs=3))
    path = save_checkpoint(tmp_path / "m.pt", first.predictor)
    loaded = load_predictor(path)
    other = [wavy_episode(s) for s in (20, 21)]
    cont = train_model(
        other,
        VAL,
        model_config=None,
        train_config=TINY_TRAIN,
        init=load_lstm(path),
        init_source=str(path),
    )
    assert cont.predictor.provenance["init"] == str(path)
    # Epoch 0 scores the loaded weights, unchanged.
    assert cont.history[0].val_e_rms_mm == pytest.approx(
        first.history[first.best_epoch].val_e_rms_mm, rel=1e-6
    )
    fresh = train_model(other, VAL, model_config=TINY_MODEL, train_config=TINY_TRAIN, layout=TINY)
    assert not math.isclose(cont.history[0].train_loss, fresh.history[0].train_loss, rel_tol=1e-3)
    # The normaliser is the loaded one, not refitted on the new data.
    np.testing.assert_array_equal(cont.predictor.normalizer.input_std, loaded.normalizer.input_std)
    # The predictor passed as init is not modified.
    cont2 = train_model(other, VAL, train_config=TINY_TRAIN, init=loaded)
    w = make_windows(VAL, TINY, stride=3)
    np.testing.assert_array_equal(loaded.predict(w.features), first.predictor.predict(w.features))
    assert cont2.predictor.module is not loaded.module
    with pytest.raises(ValueError, match="differs from the initial model's config"):
        train_model(
            other,
            VAL,
            model_config=replace(TINY_MODEL, hidden=4),
            train_config=TINY_TRAIN,
            init=load_lstm(path),
        )
    # The trainer takes a model object; loading a checkpoint is the loader's job.
    with pytest.raises(TypeError, match="load_lstm"):
        train_model(other, VAL, train_config=TINY_TRAIN, init=path)  # type: ignore[arg-type]


def test_on_epoch_may_stop_training() -> None:
    class Stop(Exception):
        pass

    seen: list[EpochStats] = []

    def hook(s: EpochStats) -> None:
        seen.append(s)
        if s.epoch == 1:
            raise Stop

    with pytest.raises(Stop):
        _train(train_config=replace(TINY_TRAIN, epochs=5), on_epoch=hook)
    assert [s.epoch for s in seen] == [0, 1]


def test_progress_bar_only_on_request(capsys) -> None:
    _train(train_config=replace(TINY_TRAIN, epochs=1))
    quiet = capsys.readouterr()
    assert quiet.out == "" and quiet.err == ""
    _train(train_config=replace(TINY_TRAIN, epochs=1), progress=True)
    loud = capsys.readouterr()
    assert loud.out == "" and "train" in loud.err and "val_mm" in loud.err


def test_rotation_augmentation_runs_and_is_seeded() -> None:
    cfg = replace(TINY_TRAIN, augment_rotation=True)
    a, b = _train(train_config=cfg), _train(train_config=cfg)
    assert a.history[-1].train_loss == b.history[-1].train_loss
    assert a.history[-1].train_loss != _train().history[-1].train_loss


def test_lr_schedule_and_config_validation() -> None:
    cfg = TrainConfig()
    assert cfg.lr_factor(1) == 1.0
    assert cfg.lr_factor(16) == pytest.approx(0.05**0.5)
    assert cfg.lr_factor(31) == pytest.approx(0.05)
    assert cfg.lr_factor(80) == pytest.approx(0.05)
    with pytest.raises(ValueError, match="train.optimizer must be one of"):
        TrainConfig(optimizer="lbfgs")
    with pytest.raises(ValueError, match="train.batch_size"):
        TrainConfig(batch_size=0)
    with pytest.raises(ValueError, match="train.lr_final_factor"):
        TrainConfig(lr_final_factor=0.0)
    assert TrainConfig.from_dict(cfg.to_dict()) == cfg


def test_presets_load_and_unknown_keys_are_named(tmp_path: Path) -> None:
    m, t = load_preset("paper")
    assert (m.layers, m.hidden, m.fc, t.epochs, t.batch_size) == (3, 250, (250, 200), 25, 64)
    assert (t.lr_final_factor, t.lr_decay_epochs) == (0.05, 30)
    q, _ = load_preset("quick")
    assert q.hidden < m.hidden
    f = tmp_path / "c.toml"
    f.write_text("[model]\nhidden = 32\n[train]\nepochs = 2\n")
    m2, t2 = load_preset(f)
    assert m2.hidden == 32 and t2.epochs == 2 and m2.layers == ModelConfigDefaults.layers
    f.write_text("[model]\nhiden = 32\n")
    with pytest.raises(ValueError, match=r"c\.toml \[model\]: unknown key\(s\) \['hiden'\]"):
        load_preset(f)
    f.write_text("[optim]\nlr = 1\n")
    with pytest.raises(ValueError, match=r"unknown table\(s\) \['optim'\]"):
        load_preset(f)
    f.write_text("[train]\noptimizer = 'rmsprop'\n")
    with pytest.raises(ValueError, match="train.optimizer"):
        load_preset(f)
    with pytest.raises(ValueError, match="neither a built-in preset"):
        load_preset("huge")


class ModelConfigDefaults:
    layers = 3
