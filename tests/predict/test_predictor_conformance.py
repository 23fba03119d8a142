"""One conformance test over every predictor kind (Gymnasium's ``check_env`` for predictors).

Every kind the library offers: each baseline of ``BASELINES``, the intention baseline,
the window LSTM (every output, both learned bases and the intention base, reloaded), the
streaming LSTM (fresh and reloaded), the ridge model, memory-wrapped predictors (window
and streaming) and the ONNX twins (skipped without onnxruntime). Each is checked for
shape, finiteness, determinism, layout, its checkpoint round trip where it has one, and
``step`` == ``predict`` where it streams.
"""

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from predict_synth import TINY, TINY_MODEL, wavy_episode

from phri_intent.data.layout import FeatureLayout
from phri_intent.data.windows import make_windows
from phri_intent.predict.base import Predictor, StreamingPredictor, is_streaming
from phri_intent.predict.baselines import BASELINES, make_baseline
from phri_intent.predict.checkpoint import KINDS, save_checkpoint
from phri_intent.predict.config import OUTPUTS, StreamingConfig
from phri_intent.predict.intention import IntentionBaseline
from phri_intent.predict.load import LOADERS, load_predictor
from phri_intent.predict.memory import TaskMemory, with_memory
from phri_intent.predict.ridge import RidgeConfig, fit_ridge
from phri_intent.predict.streaming import StreamingLSTMPredictor
from phri_intent.predict.window import LSTMPredictor, fit_normalizer
from phri_intent.training.streaming import fit_stream_normalizer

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


def _lstm_intention() -> LSTMPredictor:
    cfg = replace(TINY_MODEL, base="intention", target="intention", zero_init_head=False)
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


def _streaming(base: str = "impedance") -> StreamingLSTMPredictor:
    cfg = StreamingConfig(hidden=8, layers=2, fc=(8,), base=base, zero_init_head=False)
    torch.manual_seed(0)
    return StreamingLSTMPredictor(cfg, TINY, fit_stream_normalizer([wavy_episode(0)], TINY, cfg))


def _streaming_reloaded(tmp: Path) -> Predictor:
    return load_predictor(save_checkpoint(tmp / "s.pt", _streaming()))


def _memory(base: Predictor) -> Predictor:
    return with_memory(base, TaskMemory.fit(base, [wavy_episode(4), wavy_episode(5)], stride=3))


def _onnx(make: Callable[[], Any]) -> Callable[[Path], Predictor]:
    def factory(_tmp: Path) -> Predictor:
        pytest.importorskip("onnx", reason="the optional extra 'onnx' is not installed")
        pytest.importorskip("onnxruntime", reason="onnxruntime is not installed")
        from phri_intent.runtime.onnx_backend import to_onnx

        return to_onnx(make())

    return factory


FACTORIES: dict[str, Callable[[Path], Any]] = {
    **{name: (lambda _t, n=name: make_baseline(n, TINY)) for name in BASELINES},
    **{f"lstm-{o}": (lambda _t, o=o: _lstm(o)) for o in OUTPUTS},
    "lstm-reloaded": _reloaded,
    "lstm-impedance": _lstm_impedance,
    "lstm-intention-reloaded": lambda t: load_predictor(
        save_checkpoint(t / "i.pt", _lstm_intention())
    ),
    "intention-baseline": lambda _t: IntentionBaseline(TINY),
    "onnx-intention": _onnx(_lstm_intention),
    "ridge-reloaded": _ridge,
    "streaming-impedance": lambda _t: _streaming(),
    "streaming-constant-velocity": lambda _t: _streaming("constant-velocity"),
    "streaming-reloaded": _streaming_reloaded,
    "memory-window": lambda _t: _memory(_lstm("residual")),
    "memory-rollout": lambda _t: _memory(make_baseline("impedance", TINY)),
    "memory-streaming": lambda _t: _memory(_streaming()),
    "onnx-window": _onnx(lambda: _lstm("residual")),
    "onnx-streaming": _onnx(_streaming),
}

#: How close ``step`` over a window's k samples must come to ``predict`` (float32 models).
_STEP_EQUALS_PREDICT_ATOL = 1e-6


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
    # Deterministic: the same construction (same seeds) forecasts the same, bit for bit.
    np.testing.assert_array_equal(FACTORIES[name](tmp_path).predict(w.features, w.ref_future), full)
    # A learned predictor survives its checkpoint round trip unchanged.
    if hasattr(p, "to_checkpoint"):
        again = load_predictor(save_checkpoint(tmp_path / "round-trip.pt", p))
        assert type(again) is type(p) and again.name == p.name and again.layout == p.layout
        np.testing.assert_array_equal(again.predict(w.features, w.ref_future), full)
    # A streaming predictor fed a window's k samples one by one forecasts what predict does.
    assert is_streaming(p) == isinstance(p, StreamingPredictor)
    if is_streaming(p):
        p.reset(len(w))
        for i in range(TINY.window):
            out = p.step(w.features[:, i])
        assert out.shape == (len(w), n, d) and out.dtype == np.float64
        np.testing.assert_allclose(out, full, atol=_STEP_EQUALS_PREDICT_ATOL)


def test_every_kind_is_covered_and_loadable() -> None:
    # Every checkpoint kind has its loader, and the streaming kinds are recognised as such.
    assert set(LOADERS) == set(KINDS)
    assert is_streaming(_streaming()) and is_streaming(make_baseline("impedance", TINY))
    assert not is_streaming(_lstm("residual")) and not is_streaming(make_baseline("hold", TINY))
    assert is_streaming(_memory(_streaming())) and not is_streaming(_memory(_lstm("residual")))
