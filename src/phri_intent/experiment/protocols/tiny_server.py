"""A tiny streaming LSTM served on loopback: the server the soak and fuzz benches talk to."""

from __future__ import annotations

import shutil
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from phri_intent.data.layout import FeatureLayout
from phri_intent.predict.base import Predictor
from phri_intent.predict.checkpoint import save_checkpoint
from phri_intent.predict.config import StreamingConfig
from phri_intent.predict.normalizer import Normalizer
from phri_intent.predict.streaming import StreamingLSTMPredictor
from phri_intent.runtime.server import serve


def tiny_streaming(layout: FeatureLayout) -> Predictor:
    """A 4-unit streaming LSTM with random weights (the stateful path, cheaply)."""
    torch.manual_seed(0)
    cfg = StreamingConfig(hidden=4, layers=1, fc=(4,), zero_init_head=False, chunk=30, warmup=5)
    d = layout.dof
    norm = Normalizer(np.zeros(4 * d), np.full(4 * d, 0.5), np.zeros(d), np.full(d, 0.01))
    return StreamingLSTMPredictor(cfg, layout, norm)


@dataclass
class TinyServer:
    """A server of :func:`tiny_streaming` on loopback, in a daemon thread.

    Attributes:
        endpoint: Its ``tcp://127.0.0.1:<port>`` endpoint.
        folder: The temporary folder of its checkpoint (removed by :meth:`close`).
        stop: Set to stop it.
        thread: The thread it serves in.
        box: ``summary`` (what ``serve`` returned) or ``error`` (what it raised), once it ends.
    """

    endpoint: str
    folder: Path
    stop: threading.Event
    thread: threading.Thread
    box: dict[str, Any]

    def close(self, *, timeout_s: float) -> None:
        """Stop the server, wait for it (up to ``timeout_s``) and remove its checkpoint."""
        self.stop.set()
        self.thread.join(timeout=timeout_s)
        shutil.rmtree(self.folder, ignore_errors=True)


def start_tiny_server(port: int, prefix: str, **serve_kwargs: Any) -> TinyServer:
    """Start a :class:`TinyServer` on ``port`` (the soak's and the server fuzz bench's).

    Args:
        port: Loopback TCP port.
        prefix: Prefix of the checkpoint's temporary folder.
        **serve_kwargs: More keywords of :func:`~phri_intent.runtime.server.serve`
            (``controller``, ``guard``); it polls every 20 ms.
    """
    folder = Path(tempfile.mkdtemp(prefix=prefix))
    ckpt = save_checkpoint(folder / "tiny.pt", tiny_streaming(FeatureLayout()))  # type: ignore[arg-type]
    endpoint = f"tcp://127.0.0.1:{port}"
    stop = threading.Event()
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["summary"] = serve(ckpt, endpoint, None, stop, poll_ms=20, **serve_kwargs)
        except Exception as exc:  # noqa: BLE001 - reported by the caller
            box["error"] = f"{type(exc).__name__}: {exc}"

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    return TinyServer(endpoint, folder, stop, thread, box)
