"""One conformance test over every predictor kind (Gymnasium's ``check_env`` for predictors).

Every kind the library offers: each baseline of ``BASELINES``, the intention baseline,
the window LSTM (every output, both learned bases and the intention base, reloaded), the
streaming LSTM (fresh and reloaded), the ridge model, memory-wrapped predictors (window
and streaming) and the ONNX twins (skipped without onnxruntime). Each is checked for
shape, finiteness, determinism, layout, its checkpoint round trip where it has one, and
``step`` == ``predict`` where it streams, by the library's own checker
(:func:`phri_intent.predict.check.check_predictor`), which a user runs on their own class.
"""

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from predict_synth import TINY, TINY_MODEL, wavy_episode

from phri_intent.data.windows import make_windows
from phri_intent.predict.base import Predictor, is_streaming
from phri_intent.predict.baselines import BASELINES, make_baseline
from phri_intent.predict.check import PredictorCheckError, check_predictor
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
        model_config=RidgeConfig(history=12, every=3),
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


@pytest.mark.parametrize("name", sorted(FACTORIES))
def test_predictor_conforms(name: str, tmp_path: Path) -> None:
    # The library's own checker (phri_intent.predict.check), on the tests' windows and on
    # the checker's probe windows; ``rebuild`` holds the construction to its seeds.
    p = FACTORIES[name](tmp_path)
    assert p.layout == TINY
    w = make_windows([wavy_episode(3)], TINY, stride=7)
    check_predictor(p, w, rebuild=lambda: FACTORIES[name](tmp_path))
    check_predictor(p)


class _Mm:
    """A forecast in mm: breaks the units rule."""

    name = "in-mm"
    layout = TINY

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        return 1000.0 * make_baseline("hold", TINY).predict(features)


class _Short(_Mm):
    """One step short of the horizon: breaks the shape rule."""

    name = "short"

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        return make_baseline("hold", TINY).predict(features)[:, :-1]


class _Nan(_Mm):
    name = "nan"

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        out = make_baseline("hold", TINY).predict(features)
        out[0, -1, 0] = np.nan
        return out


class _Float32(_Mm):
    name = "f32"

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        return make_baseline("hold", TINY).predict(features).astype(np.float32)


class _Stateful(_Mm):
    """Drifts from call to call: breaks the no-hidden-state rule."""

    name = "stateful"
    calls = 0

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        self.calls += 1
        return make_baseline("hold", TINY).predict(features) + 1e-3 * self.calls


class _Lax(_Mm):
    """Takes any window length: breaks the bad-input rule."""

    name = "lax"

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        x_t = np.asarray(features, dtype=np.float64)[:, -1, TINY.group("x")]
        return np.repeat(x_t[:, None], TINY.horizon, axis=1)


class _NoName:
    layout = TINY

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        return make_baseline("hold", TINY).predict(features)


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (_Mm(), "must be absolute and in m"),
        (_Short(), r"shape \(B, N, dof\)"),
        (_Nan(), "NaN or inf"),
        (_Float32(), "float64"),
        (_Stateful(), "hidden state"),
        (_Lax(), "expected a ValueError"),
        (_NoName(), "'name' must be a non-empty str"),
    ],
)
def test_checker_names_what_is_wrong(bad: object, match: str) -> None:
    with pytest.raises(PredictorCheckError, match=match):
        check_predictor(bad)


class _Forgetful:
    """Its episode specialisation is another predictor: breaks the episode-aware rule."""

    name = "forgetful"
    layout = TINY

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        return make_baseline("hold", TINY).predict(features)

    def for_episode(self, ep: object) -> Predictor:
        return make_baseline("hold", TINY)


def test_checker_catches_a_specialisation_that_is_another_predictor() -> None:
    with pytest.raises(PredictorCheckError, match="for_episode must return a Predictor"):
        check_predictor(_Forgetful())


def test_checker_catches_step_that_differs_from_predict() -> None:
    p = make_baseline("impedance", TINY)
    step = p.step  # type: ignore[attr-defined]
    p.step = lambda f: step(f) + 1e-3  # type: ignore[attr-defined]
    with pytest.raises(PredictorCheckError, match="step over a window"):
        check_predictor(p)


def test_every_kind_is_covered_and_loadable() -> None:
    # Every checkpoint kind has its loader, and the streaming kinds are recognised as such.
    assert set(LOADERS) == set(KINDS)
    assert is_streaming(_streaming()) and is_streaming(make_baseline("impedance", TINY))
    assert not is_streaming(_lstm("residual")) and not is_streaming(make_baseline("hold", TINY))
    assert is_streaming(_memory(_streaming())) and not is_streaming(_memory(_lstm("residual")))
