from dataclasses import replace

import numpy as np
import pytest
import torch
from predict_synth import TINY, TINY_MODEL, wavy_episode

from phri_intent.data.windows import make_windows
from phri_intent.predict.baselines import ConstantVelocity, HoldPosition
from phri_intent.predict.config import ModelConfig
from phri_intent.predict.normalizer import Normalizer
from phri_intent.predict.window import IntentNet, LSTMPredictor, fit_normalizer

torch.set_num_threads(1)


def _windows(n_eps: int = 2):
    return make_windows([wavy_episode(s) for s in range(n_eps)], TINY, stride=3)


def _predictor(config: ModelConfig, seed: int = 0) -> LSTMPredictor:
    w = _windows()
    torch.manual_seed(seed)
    return LSTMPredictor(config, TINY, fit_normalizer(w.features, w.target, TINY, config))


def test_shapes_and_paper_sizes() -> None:
    p = _predictor(TINY_MODEL)
    w = _windows()
    out = p.predict(w.features)
    assert out.shape == (len(w), TINY.horizon, TINY.dof) and out.dtype == np.float64
    paper = IntentNet(ModelConfig(), TINY, Normalizer.identity(2))
    assert paper.lstm.num_layers == 3 and paper.lstm.hidden_size == 250
    widths = [m.out_features for m in paper.head if isinstance(m, torch.nn.Linear)]
    assert widths == [250, 200, TINY.horizon * TINY.dof]
    with pytest.raises(ValueError, match=r"\(B, 16, 8\)"):
        p.predict(w.features[:, :10])


@pytest.mark.parametrize(
    "base, baseline", [("constant-velocity", ConstantVelocity), ("hold", HoldPosition)]
)
def test_untrained_residual_model_is_its_baseline(base, baseline) -> None:
    p = _predictor(replace(TINY_MODEL, base=base))
    w = _windows()
    np.testing.assert_allclose(p.predict(w.features), baseline(TINY).predict(w.features), atol=1e-6)


def test_relative_model_is_translation_invariant() -> None:
    cfg = replace(TINY_MODEL, zero_init_head=False)
    p = _predictor(cfg)
    w = _windows()
    shift = np.array([0.3, -0.2], dtype=np.float32)
    moved = w.features.copy()
    for g in ("x", "x_ref_r"):
        moved[:, :, TINY.group(g)] += shift
    a, b = p.predict(w.features), p.predict(moved)
    assert np.abs(a).max() > 0
    np.testing.assert_allclose(b, a + shift, atol=2e-6)
    # An absolute model is not.
    pa = _predictor(replace(cfg, output="absolute", inputs="absolute"))
    assert np.abs(pa.predict(moved) - pa.predict(w.features) - shift).max() > 1e-3


def test_config_validation_names_the_field() -> None:
    with pytest.raises(ValueError, match="model.output must be one of"):
        ModelConfig(output="delta")
    with pytest.raises(ValueError, match="model.hidden"):
        ModelConfig(hidden=0)
    with pytest.raises(ValueError, match="model.dropout"):
        ModelConfig(dropout=1.0)
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['hiden'\]"):
        ModelConfig.from_dict({"hiden": 3})
    cfg = ModelConfig(fc=(4, 5))
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg


def test_normalizer_statistics_and_round_trip() -> None:
    w = _windows()
    cfg = replace(TINY_MODEL, output="absolute", inputs="absolute")
    n = fit_normalizer(w.features, w.target, TINY, cfg)
    flat = w.features.reshape(-1, TINY.n_features).astype(np.float64)
    np.testing.assert_allclose(n.input_mean, flat.mean(0), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(n.input_std, flat.std(0), rtol=1e-5)
    np.testing.assert_allclose(n.target_mean, w.target.reshape(-1, 2).mean(0), rtol=1e-6)
    back = Normalizer.from_dict(n.to_dict())
    np.testing.assert_array_equal(back.input_std, n.input_std)
    # Relative/residual frames are centred on zero (no preferred direction).
    r = fit_normalizer(w.features, w.target, TINY, TINY_MODEL)
    assert np.all(r.input_mean == 0) and np.all(r.target_mean == 0)
    with pytest.raises(ValueError, match="missing key"):
        Normalizer.from_dict({"input_mean": [0.0]})
    with pytest.raises(ValueError, match="positive"):
        Normalizer(np.zeros(8), np.zeros(8), np.zeros(2), np.ones(2))


def test_fc_head_is_a_separate_submodule() -> None:
    net = _predictor(TINY_MODEL).module
    lstm = {id(p) for p in net.lstm.parameters()}
    head = {id(p) for p in net.head.parameters()}
    assert lstm and head and not lstm & head
    assert lstm | head == {id(p) for p in net.parameters()}
    # The normaliser is not part of the weights (it is stored on its own).
    assert not any("mean" in k or "std" in k for k in net.state_dict())
