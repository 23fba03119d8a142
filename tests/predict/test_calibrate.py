"""Per-step shrinkage of a learned residual towards its base."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from predict_synth import TINY, TINY_MODEL, wavy_episode

from phri_intent.data.windows import make_windows
from phri_intent.predict.baselines import make_baseline
from phri_intent.predict.calibrate import calibrate_residual, with_residual_gain
from phri_intent.predict.checkpoint import save_checkpoint
from phri_intent.predict.config import ModelConfig
from phri_intent.predict.load import load_predictor
from phri_intent.predict.ridge import RidgeConfig, fit_ridge
from phri_intent.predict.window import LSTMPredictor, fit_normalizer

torch.set_num_threads(1)


def _lstm() -> LSTMPredictor:
    cfg = replace(TINY_MODEL, base="impedance", zero_init_head=False)
    w = make_windows([wavy_episode(0)], TINY, stride=4)
    torch.manual_seed(0)
    return LSTMPredictor(cfg, TINY, fit_normalizer(w.features, w.target, TINY, cfg))


def _ridge() -> object:
    eps = [wavy_episode(s) for s in range(3)]
    return fit_ridge(
        eps, None, model_config=RidgeConfig(history=12, every=3), layout=TINY
    ).predictor


@pytest.mark.parametrize("make", [_lstm, _ridge])
def test_weights_zero_and_one_are_the_base_and_the_raw_model(make: object) -> None:
    model = make()  # type: ignore[operator]
    w = make_windows([wavy_episode(7)], TINY, stride=3)
    n = TINY.horizon
    zero = with_residual_gain(model, np.zeros(n))
    one = with_residual_gain(model, np.ones(n))
    np.testing.assert_allclose(
        zero.predict(w.features), make_baseline("impedance", TINY).predict(w.features), atol=1e-6
    )
    np.testing.assert_allclose(one.predict(w.features), model.predict(w.features), atol=1e-12)


@pytest.mark.parametrize("make", [_lstm, _ridge])
def test_calibrated_model_is_never_worse_than_base_or_raw_per_step(
    make: object, tmp_path: Path
) -> None:
    model = make()  # type: ignore[operator]
    val = make_windows([wavy_episode(8), wavy_episode(9)], TINY, stride=2)
    cal_model, cal = calibrate_residual(model, val)
    assert cal.gain.shape == (TINY.horizon,) and np.all((cal.gain >= 0) & (cal.gain <= 1))

    def per_step(pred: np.ndarray) -> np.ndarray:
        return ((pred - val.target) ** 2).sum(axis=(0, 2))

    mine = per_step(cal_model.predict(val.features))
    base = per_step(make_baseline("impedance", TINY).predict(val.features))
    raw = per_step(model.predict(val.features))
    assert np.all(mine <= np.minimum(base, raw) * (1 + 1e-5) + 1e-14)
    # The weights travel with the checkpoint.
    back = load_predictor(save_checkpoint(tmp_path / "m.pt", cal_model))
    np.testing.assert_allclose(back.predict(val.features), cal_model.predict(val.features))


def test_bad_weights_are_refused() -> None:
    with pytest.raises(ValueError, match=r"residual_gain must hold values in \[0, 1\]"):
        ModelConfig(residual_gain=(0.5, 1.5))
    with pytest.raises(ValueError, match="needs output = 'residual'"):
        ModelConfig(output="absolute", residual_gain=(0.5,))
    with pytest.raises(ValueError, match="3 values for a horizon of N = 8"):
        with_residual_gain(_lstm(), np.ones(3))
    absolute = LSTMPredictor(replace(TINY_MODEL, output="absolute"), TINY, _lstm().normalizer)
    with pytest.raises(ValueError, match="only a residual model"):
        calibrate_residual(absolute, make_windows([wavy_episode(1)], TINY, stride=5))
