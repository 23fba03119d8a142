"""One conformance test over every predictor: baselines and the LSTM (fresh and reloaded)."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from predict_synth import TINY, TINY_MODEL, wavy_episode

from phri_intent.data.layout import FeatureLayout
from phri_intent.data.windows import make_windows
from phri_intent.predict.base import Predictor
from phri_intent.predict.baselines import BASELINES, make_baseline
from phri_intent.predict.checkpoint import load_predictor, save_checkpoint
from phri_intent.predict.model import OUTPUTS, LSTMPredictor, fit_normalizer
from phri_intent.predict.ridge import RidgeConfig, fit_ridge

torch.set_num_threads(1)


def _lstm(output: str) -> LSTMPredictor:
    cfg = replace(
        TINY_MODEL,
        output=output,
        inputs="absolute" if output == "absolute" else "relative",
        zero_init_head=False,
        layers=2,
        dropout=0.1,
    )
    w = make_windows([wavy_episode(0)], TINY, stride=4)
    torch.manual_seed(0)
    return LSTMPredictor(cfg, TINY, fit_normalizer(w.features, w.target, TINY, cfg))


def _reloaded(tmp: Path) -> Predictor:
    return load_predictor(save_checkpoint(tmp / "m.pt", _lstm("residual")))


def _lstm_impedance(_tmp: Path) -> LSTMPredictor:
    cfg = replace(TINY_MODEL, base="impedance", zero_init_head=False)
    w = make_windows([wavy_episode(0)], TINY, stride=4)
    torch.manual_seed(0)
    return LSTMPredictor(cfg, TINY, fit_normalizer(w.features, w.target, TINY, cfg))


def _ridge(tmp: Path) -> Predictor:
    fit = fit_ridge(
        [wavy_episode(0), wavy_episode(1)],
        None,
        config=RidgeConfig(history=12, every=3),
        layout=TINY,
    )
    return load_predictor(save_checkpoint(tmp / "r.pt", fit.predictor))


FACTORIES = {
    **{name: (lambda _t, n=name: make_baseline(n, TINY)) for name in BASELINES},
    **{f"lstm-{o}": (lambda _t, o=o: _lstm(o)) for o in OUTPUTS},
    "lstm-reloaded": _reloaded,
    "lstm-impedance": _lstm_impedance,
    "ridge-reloaded": _ridge,
}


@pytest.mark.parametrize("name", sorted(FACTORIES))
def test_predictor_conforms(name: str, tmp_path: Path) -> None:
    p = FACTORIES[name](tmp_path)
    assert isinstance(p, Predictor)
    assert isinstance(p.name, str) and p.name
    assert isinstance(p.layout, FeatureLayout) and p.layout == TINY
    w = make_windows([wavy_episode(3)], TINY, stride=7)
    n, d = TINY.horizon, TINY.dof
    for b in (1, 3):
        for ref in (None, w.ref_future[:b]):
            out = p.predict(w.features[:b], ref)
            assert out.shape == (b, n, d) and out.dtype == np.float64
            assert np.all(np.isfinite(out))
    # Batched and one-by-one forecasts agree, and the call has no hidden state.
    full = p.predict(w.features, w.ref_future)
    single = np.concatenate(
        [p.predict(w.features[i : i + 1], w.ref_future[i : i + 1]) for i in range(len(w))]
    )
    np.testing.assert_allclose(full, single, atol=1e-6)
    np.testing.assert_array_equal(p.predict(w.features, w.ref_future), full)
    # Forecasts start near the current position (all positions are absolute, in m).
    x_t = w.features[:, -1, TINY.group("x")]
    assert np.abs(full[:, 0] - x_t).max() < 1.0
