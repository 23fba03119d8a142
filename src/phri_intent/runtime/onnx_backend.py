"""ONNX export of the predictors and ONNX Runtime inference (optional extra ``onnx``).

* Window model (:class:`~phri_intent.predict.window.LSTMPredictor`): one graph
  ``features (B, k, 4*dof) -> horizon (B, N, dof)``, normalisation and output decoding
  included, so a C++ controller can run it with ONNX Runtime alone.
* Streaming model (:class:`~phri_intent.predict.streaming.StreamingLSTMPredictor`): the
  one-step cell ``(features_t (B, 4*dof), h, c, prev_x (B, dof * (1 + L))) -> (horizon
  (B, N, dof), h, c, prev)``: ``prev_x`` is the previous position followed, for a base with
  an acceleration, by the last L velocities (metadata ``lag`` = L). A new episode starts
  with zero ``h, c`` and :func:`~phri_intent.predict.streaming.initial_prev` of its first
  sample (a zero first increment, as in the torch model).

The layout, name and kind are stored in the ONNX file's metadata, so
:class:`OnnxWindowPredictor` / :class:`OnnxStreamingPredictor` need only the path.
"""

from __future__ import annotations

import json
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from phri_intent.data.layout import FeatureLayout
from phri_intent.predict.base import check_windows
from phri_intent.predict.streaming import StreamingLSTMPredictor, initial_prev
from phri_intent.predict.window import LSTMPredictor

OPSET = 17


class OnnxUnavailableError(ImportError):
    """onnx / onnxruntime are not installed (``pip install 'phri-intent[onnx]'``)."""


class OnnxExportError(TypeError, ValueError):
    """A predictor with no ONNX export: not a window or streaming LSTM.

    A baseline or a ridge residual. A ``TypeError`` as before, and a ``ValueError`` so that
    the CLI reports it as a bad argument.
    """


def _ort() -> Any:
    try:
        import onnxruntime
    except ImportError as exc:
        raise OnnxUnavailableError(
            "onnxruntime is not installed; install the optional extra: "
            "pip install 'phri-intent[onnx]'"
        ) from exc
    return onnxruntime


class _StreamingCell(nn.Module):
    """One step of a :class:`~phri_intent.predict.streaming.StreamingNet`, state explicit."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(
        self, features_t: torch.Tensor, h: torch.Tensor, c: torch.Tensor, prev_x: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        out, (h2, c2, x) = self.net(features_t[:, None, :], (h, c, prev_x))
        return out[:, 0], h2, c2, x


def export_onnx(
    predictor: Any, path: str | Path, *, opset: int = OPSET, source: str | None = None
) -> Path:
    """Export a window or streaming predictor to an ONNX file.

    Args:
        predictor: An :class:`~phri_intent.predict.window.LSTMPredictor` or a
            :class:`~phri_intent.predict.streaming.StreamingLSTMPredictor`.
        path: Output ``.onnx`` file (parent folders are created).
        opset: ONNX opset version.
        source: Where the predictor came from, for the error message (e.g.
            ``--model ridge.pt``).

    Returns:
        The path written.

    Raises:
        OnnxExportError: Not a window or streaming LSTM (a baseline, a ridge residual);
            the message names ``source``, the kind and the predictor.
        OnnxUnavailableError: The ``onnx`` package is missing.
    """
    try:
        import onnx
    except ImportError as exc:
        raise OnnxUnavailableError(
            "onnx is not installed; install the optional extra: pip install 'phri-intent[onnx]'"
        ) from exc
    if not isinstance(predictor, LSTMPredictor | StreamingLSTMPredictor):
        kind = getattr(predictor, "kind", None) or "baseline"
        raise OnnxExportError(
            f"{source or 'export_onnx'}: holds a {kind!r} predictor ({type(predictor).__name__} "
            f"{getattr(predictor, 'name', '')!r}): it is not a learned window or streaming "
            "LSTM; only those checkpoints (train --mode window or streaming) export to ONNX"
        )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    layout: FeatureLayout = predictor.layout
    f = layout.n_features
    module = predictor.module
    was_training = module.training
    module.eval()
    try:
        with warnings.catch_warnings():
            # The legacy (TorchScript) exporter warns that it is legacy, and about LSTM
            # batch sizes (our initial state is zero, so any batch works; tested).
            warnings.simplefilter("ignore")
            if isinstance(predictor, LSTMPredictor):
                kind = "window"
                torch.onnx.export(
                    module,
                    (torch.zeros(1, layout.window, f),),
                    str(path),
                    input_names=["features"],
                    output_names=["horizon"],
                    dynamic_axes={"features": {0: "batch"}, "horizon": {0: "batch"}},
                    opset_version=opset,
                    dynamo=False,
                )
            else:
                kind = "streaming"
                cfg = predictor.config
                h = torch.zeros(cfg.layers, 1, cfg.hidden)
                torch.onnx.export(
                    _StreamingCell(module),
                    (torch.zeros(1, f), h, h.clone(), torch.zeros(1, layout.dof * (1 + cfg.lag))),
                    str(path),
                    input_names=["features_t", "h", "c", "prev_x"],
                    output_names=["horizon", "h_out", "c_out", "x_out"],
                    dynamic_axes={
                        "features_t": {0: "batch"},
                        "h": {1: "batch"},
                        "c": {1: "batch"},
                        "prev_x": {0: "batch"},
                        "horizon": {0: "batch"},
                        "h_out": {1: "batch"},
                        "c_out": {1: "batch"},
                        "x_out": {0: "batch"},
                    },
                    opset_version=opset,
                    dynamo=False,
                )
    finally:
        module.train(was_training)
    model = onnx.load(str(path))
    meta = {"phri_intent_kind": kind, "layout": json.dumps(layout.to_dict())}
    meta["name"] = str(predictor.name)
    if isinstance(predictor, StreamingLSTMPredictor):
        meta["layers"] = str(predictor.config.layers)
        meta["hidden"] = str(predictor.config.hidden)
        meta["lag"] = str(predictor.config.lag)
    for key, value in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(model, str(path))
    return path


def _session(path: str | Path, threads: int, want_kind: str) -> tuple[Any, dict[str, str]]:
    ort = _ort()
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"ONNX model {path}: no such file")
    if threads < 1:
        raise ValueError(f"threads must be >= 1, got {threads}")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    try:
        sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # ORT raises its own exception types for bad files
        raise ValueError(f"ONNX model {path}: cannot be loaded ({exc})") from exc
    meta = dict(sess.get_modelmeta().custom_metadata_map)
    kind = meta.get("phri_intent_kind")
    if kind != want_kind:
        raise ValueError(
            f"ONNX model {path}: metadata kind {kind!r}, expected {want_kind!r} "
            "(export it with phri_intent.runtime.onnx_backend.export_onnx)"
        )
    return sess, meta


class OnnxWindowPredictor:
    """A window model exported by :func:`export_onnx`, run by ONNX Runtime (CPU).

    Implements the :class:`~phri_intent.predict.base.Predictor` protocol.

    Args:
        path: The ``.onnx`` file.
        threads: ONNX Runtime intra-op threads (1: one core, lowest jitter).

    Raises:
        OnnxUnavailableError: onnxruntime is missing.
        FileNotFoundError, ValueError: The file is missing or not a window export.
    """

    def __init__(self, path: str | Path, *, threads: int = 1) -> None:
        self.path = Path(path)
        self._sess, meta = _session(self.path, threads, "window")
        self.layout = FeatureLayout.from_dict(json.loads(meta["layout"]))
        self.name = meta.get("name", "lstm") + "-onnx"

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        """(B, k, 4*dof) windows -> (B, N, dof) absolute positions (m), float64."""
        del ref_future
        k, f = self.layout.window, self.layout.n_features
        x = np.ascontiguousarray(features, dtype=np.float32)
        if x.ndim != 3 or x.shape[1:] != (k, f):
            raise ValueError(f"{self.name}: features must have shape (B, {k}, {f}), got {x.shape}")
        out = self._sess.run(None, {"features": x})[0]
        return np.asarray(out, dtype=np.float64)


class OnnxStreamingPredictor:
    """A streaming cell exported by :func:`export_onnx`, run by ONNX Runtime (CPU).

    Offers the stateful ``reset(batch)`` / ``step(features_t)`` API of
    :class:`~phri_intent.predict.streaming.StreamingLSTMPredictor`, so
    :class:`~phri_intent.runtime.online.OnlinePredictor` can drive it, plus ``predict``
    on windows (run from a zero state over each window, as the torch model does).
    """

    def __init__(self, path: str | Path, *, threads: int = 1) -> None:
        self.path = Path(path)
        self._sess, meta = _session(self.path, threads, "streaming")
        self.layout = FeatureLayout.from_dict(json.loads(meta["layout"]))
        self.name = meta.get("name", "lstm-streaming") + "-onnx"
        self._layers = int(meta["layers"])
        self._hidden = int(meta["hidden"])
        self._lag = int(meta.get("lag", "0"))  # files of older releases carry no lag
        self.reset(1)

    def reset(self, batch: int = 1) -> None:
        """Start ``batch`` new episodes."""
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        self._batch = batch
        self._h = np.zeros((self._layers, batch, self._hidden), dtype=np.float32)
        self._c = np.zeros_like(self._h)
        self._x: np.ndarray | None = None

    def step(self, features_t: np.ndarray) -> np.ndarray:
        """(B, 4*dof) current samples -> (B, N, dof) horizons (m), float64."""
        x = np.ascontiguousarray(features_t, dtype=np.float32)
        if x.shape != (self._batch, self.layout.n_features):
            raise ValueError(
                f"{self.name}: features_t must have shape ({self._batch}, "
                f"{self.layout.n_features}) after reset({self._batch}), got {x.shape}"
            )
        prev = self._x if self._x is not None else initial_prev(x, self.layout, self._lag)
        out, self._h, self._c, self._x = self._sess.run(
            None, {"features_t": x, "h": self._h, "c": self._c, "prev_x": prev}
        )
        return np.asarray(out, dtype=np.float64)

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        """(B, k, 4*dof) windows -> (B, N, dof): each window run from a zero state."""
        del ref_future
        x = check_windows(self.name, self.layout, features, np.float32)
        self.reset(x.shape[0])
        out = np.empty((x.shape[0], self.layout.horizon, self.layout.dof))
        for i in range(x.shape[1]):
            out = self.step(x[:, i])
        return out


def to_onnx(predictor: Any, *, threads: int = 1) -> OnnxWindowPredictor | OnnxStreamingPredictor:
    """The ONNX Runtime twin of a learned predictor (exported to a temporary file).

    Args:
        predictor: A window or streaming predictor.
        threads: ONNX Runtime intra-op threads.

    Returns:
        :class:`OnnxWindowPredictor` or :class:`OnnxStreamingPredictor`; outputs agree
        with the torch model to about 1e-6 m.
    """
    with tempfile.TemporaryDirectory(prefix="phri-onnx-") as tmp:
        path = export_onnx(predictor, Path(tmp) / "model.onnx")
        if isinstance(predictor, StreamingLSTMPredictor):
            return OnnxStreamingPredictor(path, threads=threads)
        return OnnxWindowPredictor(path, threads=threads)
