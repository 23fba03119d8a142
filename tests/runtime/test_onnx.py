from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("onnxruntime", reason="onnxruntime not installed (extra 'onnx')")
pytest.importorskip("onnx", reason="onnx not installed (extra 'onnx')")

from phri_intent.data.windows import episode_features, make_windows  # noqa: E402
from phri_intent.predict.baselines import make_baseline  # noqa: E402
from phri_intent.runtime.online import OnlinePredictor  # noqa: E402
from phri_intent.runtime.onnx_backend import (  # noqa: E402
    OnnxStreamingPredictor,
    OnnxWindowPredictor,
    export_onnx,
)


def test_window_export_matches_eager(tmp_path, small_lstm, make_episode):
    path = export_onnx(small_lstm, tmp_path / "w.onnx")
    onnx_pred = OnnxWindowPredictor(path, threads=1)
    assert onnx_pred.layout == small_lstm.layout
    w = make_windows([make_episode(80)], small_lstm.layout)
    eager = small_lstm.predict(w.features)
    got = onnx_pred.predict(w.features)  # batch > 1 although exported at batch 1
    assert got.shape == eager.shape and np.abs(eager - got).max() > 0  # a real model
    np.testing.assert_allclose(got, eager, rtol=0, atol=1e-5)
    # And behind the online predictor.
    online = OnlinePredictor(onnx_pred, reference_index=3)
    ep = make_episode(30)
    for i in range(len(ep)):
        fc = online.step(ep.t[i], ep.x[i], ep.xd[i], ep.u_h[i], ep.x_ref_r[i])
    np.testing.assert_allclose(fc.horizon, small_lstm.predict(online.window()[None])[0], atol=1e-5)


def test_streaming_cell_export_matches_eager(tmp_path, small_streaming, make_episode):
    path = export_onnx(small_streaming, tmp_path / "s.onnx")
    cell = OnnxStreamingPredictor(path)
    ep = make_episode(60, seed=2)
    full = small_streaming.predict_episode(ep)
    feats = episode_features(ep)
    cell.reset(1)
    steps = np.stack([cell.step(feats[i : i + 1])[0] for i in range(len(ep))])
    np.testing.assert_allclose(steps, full, rtol=0, atol=1e-5)


def test_onnx_errors(tmp_path, small_lstm):
    with pytest.raises(TypeError, match="not a learned"):
        export_onnx(make_baseline("hold", small_lstm.layout), tmp_path / "b.onnx")
    with pytest.raises(FileNotFoundError, match="no such file"):
        OnnxWindowPredictor(tmp_path / "missing.onnx")
    path = export_onnx(small_lstm, tmp_path / "w.onnx")
    with pytest.raises(ValueError, match="expected 'streaming'"):
        OnnxStreamingPredictor(path)
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"junk")
    with pytest.raises(ValueError, match="cannot be loaded"):
        OnnxWindowPredictor(bad)
