"""Per-step latency of the online predictor, the server round trip and the controllers.

The protocol of ``bench/latency.py``. Modes, all on the paper-size model (3 x 250 LSTM,
FC 250 -> 200 -> N*dof, k = 125, N = 50, 2 DoF) with **random weights** (latency does not
depend on the weights):

* ``window-eager``: :class:`~phri_intent.predict.model.LSTMPredictor` in PyTorch, 125
  LSTM steps per forecast;
* ``window-onnx``: the same model exported to ONNX, run by ONNX Runtime
  (``intra_op_num_threads=1``);
* ``streaming``: :class:`~phri_intent.predict.streaming.StreamingLSTMPredictor` in PyTorch,
  one LSTM step per forecast;
* ``streaming-onnx`` (an extra row, beyond the three the report needs): the streaming
  cell exported to ONNX Runtime, which is what ``serve --backend onnx`` runs; and
  ``streaming-onnx-impedance``, the same cell over the impedance base;
* ``streaming+memory``: ``streaming-onnx`` (``streaming`` without ONNX) with a
  :class:`~phri_intent.predict.memory.TaskMemory` of 8000 states added (one KD-tree query
  of k = 40 neighbours per step).

Each is driven through :class:`~phri_intent.runtime.online.OnlinePredictor` (ring buffer,
checks, fallback logic included) and timed around ``step()`` over ``steps`` model
forecasts after :data:`WARM` warm-up forecasts.

``serve-handle`` and ``serve-handle+view``: the server's request handler
(:meth:`~phri_intent.runtime.server.ForecastServer.handle`: decoding the SAMPLE frame,
the ``streaming-onnx`` model, encoding the FORECAST) in process, without and with a live
view (:mod:`phri_intent.runtime.view`) recording to a ``.rrd`` file, the two servers
answering the same stream in turns, sample by sample; ``view_cost_p50_ms`` is the
difference of their p50s. ``view-log-step``: the view's ``log_step`` alone on that
stream (every ``FLUSH_EVERY``-th step sends the stored ones to rerun). The three rows
are left out when rerun-sdk is not installed.

``server_roundtrip``: a ``phri-intent`` server in a separate process (streaming model,
ONNX backend unless ``onnx=False``, ``ipc://`` endpoint) and the Python client; the time
from sending a SAMPLE to decoding the FORECAST. The controller rows are timed by
:mod:`phri_intent.experiment.protocols.controller_latency`.

Statistics per row (:func:`latency_row`): p50, p99 and max over the timed steps (ms), and
``speedup_vs_window_eager`` = the ``window-eager`` p50 / the row's p50.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.protocols.controller_latency import WARM, controller_rows, latency_row
from phri_intent.predict.checkpoint import save_checkpoint
from phri_intent.predict.config import ModelConfig, StreamingConfig
from phri_intent.predict.memory import TaskMemory, with_memory
from phri_intent.predict.normalizer import Normalizer
from phri_intent.predict.streaming import StreamingLSTMPredictor
from phri_intent.predict.window import LSTMPredictor
from phri_intent.runtime import protocol as wire
from phri_intent.runtime.client import Client
from phri_intent.runtime.online import OnlinePredictor
from phri_intent.runtime.onnx_backend import OnnxWindowPredictor, export_onnx, to_onnx
from phri_intent.runtime.server import ForecastServer
from phri_intent.runtime.view import open_view

#: The control period the latencies are read against (ms).
PERIOD_MS = 8.0


def sample_stream(n: int, layout: FeatureLayout, seed: int = 0) -> np.ndarray:
    """(n, 4*dof) a smooth synthetic sample stream (positions in m, forces in N)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * layout.dt
    d = layout.dof
    f = rng.uniform(0.2, 0.6, d)
    x = 0.3 * np.sin(2 * np.pi * f * t[:, None])
    xd = 0.3 * 2 * np.pi * f * np.cos(2 * np.pi * f * t[:, None])
    u = 10 * np.sin(2 * np.pi * 2 * f * t[:, None]) + rng.normal(0, 0.5, (n, d))
    return np.concatenate([x, xd, u, x + 0.02], axis=1)


def bench_normalizer(d: int) -> Normalizer:
    """A fixed input / target normalisation for random-weight models of ``d`` DoF."""
    return Normalizer(np.zeros(4 * d), np.full(4 * d, 0.2), np.zeros(d), np.full(d, 0.005))


def time_online(predictor: object, layout: FeatureLayout, steps: int) -> np.ndarray:
    """Latencies (s) of ``steps`` model forecasts of an OnlinePredictor around ``predictor``."""
    online = OnlinePredictor(predictor)  # type: ignore[arg-type]
    d = layout.dof
    data = sample_stream(layout.window + WARM + steps, layout)
    lat = []
    for i, s in enumerate(data):
        t0 = time.perf_counter()
        fc = online.step(i * layout.dt, s[:d], s[d : 2 * d], s[2 * d : 3 * d], s[3 * d :])
        dt = time.perf_counter() - t0
        if fc.source == "model":
            lat.append(dt)
    if len(lat) < WARM + steps:
        raise RuntimeError(f"only {len(lat)} model forecasts, expected {WARM + steps}")
    return np.asarray(lat[WARM : WARM + steps])


def time_roundtrip(ckpt: Path, layout: FeatureLayout, steps: int, backend: str) -> np.ndarray:
    """Round-trip latencies (s) through a server in a child process."""
    sock = Path(tempfile.gettempdir()) / f"phri-bench-{os.getpid()}.ipc"
    endpoint = f"ipc://{sock}"
    code = (
        "import logging, sys; logging.basicConfig(level=logging.WARNING);"
        "from phri_intent.runtime.server import serve;"
        f"serve({str(ckpt)!r}, {endpoint!r}, backend={backend!r})"
    )
    proc = subprocess.Popen([sys.executable, "-c", code])
    try:
        d = layout.dof
        data = sample_stream(layout.window + WARM + steps, layout, seed=1)
        lat = []
        with Client(endpoint, timeout_s=30.0) as client:
            client.info()  # waits until the server is up
            for i, s in enumerate(data):
                t0 = time.perf_counter()
                client.step(i * layout.dt, s[:d], s[d : 2 * d], s[2 * d : 3 * d], s[3 * d :])
                lat.append(time.perf_counter() - t0)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        sock.unlink(missing_ok=True)
    return np.asarray(lat[layout.window + WARM : layout.window + WARM + steps])


def memory_of(layout: FeatureLayout) -> TaskMemory:
    """The task memory of ``streaming+memory``: 8000 synthetic states, k = 40.

    About two of adriano's 33 s trials at stride 2; the stored errors are N(0, 2 mm).
    """
    mem_data = sample_stream(8000, layout, seed=2)
    d = layout.dof
    rng = np.random.default_rng(3)
    return TaskMemory(
        layout,
        np.concatenate([mem_data[:, :d], mem_data[:, d : 2 * d]], axis=1),
        rng.normal(0.0, 0.002, (len(mem_data), layout.horizon, d)),
        k=40,
    )


def predictor_rows(
    steps: int, *, onnx: bool = True, layout: FeatureLayout | None = None
) -> tuple[list[dict[str, Any]], StreamingLSTMPredictor]:
    """The predictor rows (``window-eager`` .. ``streaming+memory``), in report order.

    Builds the random-weight models from the current torch random state (window model
    first, then the streaming one, then, with ``onnx``, the impedance-base one).

    Returns:
        The rows and the streaming model (the server round trip serves it).
    """
    layout = layout or FeatureLayout()  # k = 125, N = 50, dof = 2, dt = 8 ms
    mcfg = ModelConfig(zero_init_head=False)  # paper size: 3 x 250, FC (250, 200)
    window = LSTMPredictor(mcfg, layout, bench_normalizer(layout.dof))
    scfg = StreamingConfig(zero_init_head=False)
    streaming = StreamingLSTMPredictor(scfg, layout, bench_normalizer(layout.dof))
    desc = (
        f"LSTM {mcfg.layers}x{mcfg.hidden} FC {list(mcfg.fc)} k={layout.window} "
        f"N={layout.horizon} dof={layout.dof}, random init"
    )
    rows = [latency_row("window-eager", f"{desc}, PyTorch", time_online(window, layout, steps))]
    if onnx:
        with tempfile.TemporaryDirectory() as tmp:
            path = export_onnx(window, Path(tmp) / "window.onnx")
            onnx_pred = OnnxWindowPredictor(path, threads=1)
            lat = time_online(onnx_pred, layout, steps)
        rows.append(latency_row("window-onnx", f"{desc}, ONNX Runtime 1 thread", lat))
    rows.append(
        latency_row(
            "streaming",
            f"{desc}, streaming (1 LSTM step), PyTorch",
            time_online(streaming, layout, steps),
        )
    )
    if onnx:
        lat = time_online(to_onnx(streaming, threads=1), layout, steps)
        rows.append(
            latency_row("streaming-onnx", f"{desc}, streaming cell, ONNX Runtime 1 thread", lat)
        )
        # The same cell over the impedance base (the residual over the robot's own model):
        # the state also carries the last acc_samples velocities.
        imp = StreamingLSTMPredictor(
            replace(scfg, base="impedance"), layout, bench_normalizer(layout.dof)
        )
        lat = time_online(to_onnx(imp, threads=1), layout, steps)
        rows.append(
            latency_row(
                "streaming-onnx-impedance",
                f"{desc}, streaming cell over the impedance base, ONNX Runtime 1 thread",
                lat,
            )
        )
    # A task memory on the streaming model, one KD-tree query per step.
    memory = memory_of(layout)
    fast: object = to_onnx(streaming, threads=1) if onnx else streaming
    rows.append(
        latency_row(
            "streaming+memory",
            f"{desc}, streaming {'cell, ONNX Runtime 1 thread' if onnx else ''}"
            f" + task memory of {len(memory)} states, k {memory.k}",
            time_online(with_memory(fast, memory), layout, steps),  # type: ignore[arg-type]
        )
    )
    return rows, streaming


def time_serve_view(
    predictor: StreamingLSTMPredictor, layout: FeatureLayout, steps: int, rrd: Path
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Handler latencies (s) without and with a view, and the view's own ``log_step`` (s).

    Two :class:`~phri_intent.runtime.server.ForecastServer` on two copies of ``predictor``
    (ONNX sessions are not shared) answer each pre-encoded SAMPLE in turns, so load on the
    machine hits both alike; the view records to ``rrd``.
    """
    d = layout.dof
    data = sample_stream(layout.window + WARM + steps, layout, seed=4)
    frames = [
        wire.encode_sample(i, i * layout.dt, s[:d], s[d : 2 * d], s[2 * d : 3 * d], s[3 * d :])
        for i, s in enumerate(data)
    ]
    plain = ForecastServer(OnlinePredictor(to_onnx(predictor, threads=1)))
    view = open_view(str(rrd), name="bench/latency.py")
    viewed = ForecastServer(OnlinePredictor(to_onnx(predictor, threads=1)), view=view)
    lat = np.empty((2, len(frames)))
    for i, frame in enumerate(frames):
        for k, server in enumerate((plain, viewed)):
            t0 = time.perf_counter()
            server.handle(frame)
            lat[k, i] = time.perf_counter() - t0
    view.close()
    # The view's step alone, on the same stream with a 50-point forecast.
    alone = open_view(str(rrd.with_name("alone.rrd")), name="bench/latency.py")
    n = layout.horizon
    own = np.empty(len(data))
    for i, s in enumerate(data):
        fc = np.repeat(s[None, :d], n, axis=0)
        t0 = time.perf_counter()
        alone.log_step(i * layout.dt, s[:d], fc, s[3 * d :], s[2 * d : 3 * d])
        own[i] = time.perf_counter() - t0
    alone.close()
    keep = slice(layout.window + WARM, None)  # model forecasts only, after the warm-up
    return lat[0, keep], lat[1, keep], own[keep]


def view_rows(
    predictor: StreamingLSTMPredictor, layout: FeatureLayout, steps: int
) -> list[dict[str, Any]]:
    """Rows ``serve-handle``, ``serve-handle+view`` and ``view-log-step``; [] without rerun."""
    try:
        import rerun  # noqa: F401
    except ImportError:
        return []
    with tempfile.TemporaryDirectory() as tmp:
        plain, viewed, own = time_serve_view(predictor, layout, steps, Path(tmp) / "view.rrd")
    what = "ForecastServer.handle, streaming cell, ONNX Runtime 1 thread"
    return [
        latency_row("serve-handle", what, plain),
        latency_row("serve-handle+view", f"{what}, --view to a .rrd file", viewed),
        latency_row("view-log-step", "ForecastView.log_step alone (N=50, dof=2)", own),
    ]


def add_speedups(rows: list[dict[str, Any]]) -> None:
    """Set each row's ``speedup_vs_window_eager`` (the first row's p50 / its p50), in place."""
    base = rows[0]["p50_ms"]
    for r in rows:
        r["speedup_vs_window_eager"] = float(base) / float(r["p50_ms"])


def roundtrip_record(rt_ms: np.ndarray) -> dict[str, float]:
    """p50 / p99 (ms) of server round trips given in ms."""
    return {"p50_ms": float(np.percentile(rt_ms, 50)), "p99_ms": float(np.percentile(rt_ms, 99))}


def run_latency(
    steps: int, roundtrip_steps: int, *, onnx: bool = True, seed: int = 0
) -> dict[str, Any]:
    """The whole latency protocol: predictor rows, controller rows, server round trip.

    Args:
        steps: Timed forecasts (and controller steps) per mode (>= 1).
        roundtrip_steps: Timed server requests (>= 1).
        onnx: Include the ONNX Runtime rows and serve with the ONNX backend.
        seed: Torch seed of the random weights.

    Returns:
        The record ``{"period_ms", "threads", "results", "server_roundtrip"}``; ``threads``
        is the torch thread count the caller set (the bench sets 1).
    """
    torch.manual_seed(seed)
    layout = FeatureLayout()
    results, streaming = predictor_rows(steps, onnx=onnx, layout=layout)
    results += controller_rows(steps)
    if onnx:
        results += view_rows(streaming, layout, steps)
    add_speedups(results)
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = save_checkpoint(Path(tmp) / "streaming.pt", streaming)
        backend = "onnx" if onnx else "torch"
        rt = time_roundtrip(ckpt, layout, roundtrip_steps, backend) * 1e3
    record: dict[str, Any] = {
        "period_ms": PERIOD_MS,
        "threads": torch.get_num_threads(),
        "results": results,
        "server_roundtrip": roundtrip_record(rt),
    }
    by_mode = {r["mode"]: r for r in results}
    if "serve-handle+view" in by_mode:  # what --view adds to a served step, p50 (ms)
        record["view_cost_p50_ms"] = (
            by_mode["serve-handle+view"]["p50_ms"] - by_mode["serve-handle"]["p50_ms"]
        )
    return record
