from __future__ import annotations

import numpy as np
import pytest
import torch
from predict_synth import STREAM_LAYOUT as LAYOUT
from predict_synth import stream_episode as _episode

from phri_intent.data.windows import episode_features, make_windows
from phri_intent.predict.checkpoint import save_checkpoint
from phri_intent.predict.config import StreamingConfig
from phri_intent.predict.load import load_predictor
from phri_intent.predict.normalizer import Normalizer
from phri_intent.predict.streaming import StreamingLSTMPredictor

torch.set_num_threads(1)


def _predictor(seed: int = 0, **kw) -> StreamingLSTMPredictor:
    torch.manual_seed(seed)
    cfg = StreamingConfig(hidden=12, layers=2, fc=(12,), zero_init_head=False, **kw)
    norm = Normalizer(np.zeros(8), np.full(8, 0.3), np.zeros(2), np.full(2, 0.01))
    return StreamingLSTMPredictor(cfg, LAYOUT, norm)


def test_step_by_step_equals_full_sequence_forward():
    p = _predictor()
    feats = np.stack([episode_features(_episode(90, s, f"e{s}")) for s in (0, 1, 2)])
    full = p.predict_sequence(feats)  # (3, 90, N, d)
    p.reset(3)
    steps = np.stack([p.step(feats[:, i]) for i in range(90)], axis=1)
    np.testing.assert_allclose(steps, full, atol=1e-6)
    assert np.abs(full).max() > 0.01  # not trivially zero


def test_state_resets_between_episodes():
    p = _predictor()
    a = episode_features(_episode(60, 0, "a"))
    b = episode_features(_episode(40, 1, "b"))
    p.reset(1)
    for row in a:
        p.step(row[None])
    after_a = p.step(b[:1])
    p.reset(1)
    fresh = p.step(b[:1])
    np.testing.assert_allclose(fresh, p.predict_sequence(b[None, :1])[:, 0], atol=1e-6)
    assert np.abs(after_a - fresh).max() > 1e-6  # the carried state mattered ...
    # ... and reset() removed it.
    with pytest.raises(ValueError, match=r"shape \(1, 8\)"):
        p.step(b[:2])


def test_window_predict_warms_up_over_the_window():
    p = _predictor()
    ep = _episode(80, 3, "w")
    w = make_windows([ep], LAYOUT)
    out = p.predict(w.features[:5])
    for j in range(5):
        np.testing.assert_allclose(out[j], p.predict_sequence(w.features[j : j + 1])[0, -1])
    # Whole-episode forecasts differ from window warm-up ones (longer context) but exist
    # at every sample.
    assert p.predict_episode(ep).shape == (80, 10, 2)


def test_checkpoint_round_trip(tmp_path):
    p = _predictor(seed=4)
    path = save_checkpoint(tmp_path / "s.pt", p)
    q = load_predictor(path)
    assert isinstance(q, StreamingLSTMPredictor) and q.config == p.config
    feats = episode_features(_episode(50, 5, "c"))[None]
    np.testing.assert_array_equal(q.predict_sequence(feats), p.predict_sequence(feats))


def test_config_validation():
    with pytest.raises(ValueError, match="streaming.chunk"):
        StreamingConfig(chunk=0)
    with pytest.raises(ValueError, match="streaming.inputs"):
        StreamingConfig(inputs="relative")
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['foo'\]"):
        StreamingConfig.from_dict({"foo": 1})


def test_from_model_config_copies_architecture():
    from phri_intent.predict.config import ModelConfig

    mc = ModelConfig(hidden=32, layers=2, fc=(16, 8), output="relative", activation="tanh")
    sc = StreamingConfig.from_model_config(mc, chunk=60)
    assert (sc.hidden, sc.layers, sc.fc, sc.output, sc.activation, sc.chunk) == (
        32,
        2,
        (16, 8),
        "relative",
        "tanh",
        60,
    )
    with pytest.raises(ValueError, match="unknown streaming schedule"):
        StreamingConfig.from_model_config(mc, stride=2)
