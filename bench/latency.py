"""Per-step latency of the online predictor, one thread, batch 1, and the server round trip.

Usage::

    python bench/latency.py --json OUT [--steps 5000] [--roundtrip-steps 2000]

Modes, all on the paper-size model (3 x 250 LSTM, FC 250 -> 200 -> N*dof, k = 125,
N = 50, 2 DoF) with **random weights** (latency does not depend on the weights):

* ``window-eager``: :class:`~phri_intent.predict.model.LSTMPredictor` in PyTorch, 125
  LSTM steps per forecast;
* ``window-onnx``: the same model exported to ONNX, run by ONNX Runtime
  (``intra_op_num_threads=1``);
* ``streaming``: :class:`~phri_intent.predict.streaming.StreamingPredictor` in PyTorch,
  one LSTM step per forecast;
* ``streaming-onnx`` (an extra row, beyond the three the report needs): the streaming
  cell exported to ONNX Runtime, which is what ``serve --backend onnx`` runs.
* ``streaming+memory``: ``streaming-onnx`` (``streaming`` with ``--skip-onnx``) with a
  :class:`~phri_intent.predict.memory.TaskMemory` of 8000 states added (one KD-tree query
  of k = 40 neighbours per step).

Each is driven through :class:`~phri_intent.runtime.online.OnlinePredictor` (ring buffer,
checks, fallback logic included) and timed around ``step()`` over ``--steps`` model
forecasts after the warm-up. ``server_roundtrip``: a ``phri-intent`` server in a
separate process (streaming model, ONNX backend unless ``--skip-onnx``, ``ipc://``
endpoint) and the Python client; the time from sending a SAMPLE to decoding the FORECAST.

``controller-cgt``, ``controller-mpc``, ``controller-mpc-qp`` (and ``-6dof``): one controller
step at N = 50, batch 1 (the QP's bounds: :data:`QP_SCENARIO`), with the thread's CPU-time
percentiles beside the wall-time ones; ``--controllers-only`` times just these.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from docs_section import replace_section
from phri_intent.data.layout import FeatureLayout
from phri_intent.predict.checkpoint import save_checkpoint
from phri_intent.predict.memory import TaskMemory, with_memory
from phri_intent.predict.model import LSTMPredictor, ModelConfig, Normalizer
from phri_intent.predict.streaming import StreamingConfig, StreamingPredictor
from phri_intent.runtime.online import OnlinePredictor

PERIOD_MS = 8.0
BEGIN = "<!-- latency:begin -->"
END = "<!-- latency:end -->"
WARM = 50  # model steps run before timing starts


def _stream(n: int, layout: FeatureLayout, seed: int = 0) -> np.ndarray:
    """(n, 4*dof) a smooth synthetic sample stream (positions in m, forces in N)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * layout.dt
    d = layout.dof
    f = rng.uniform(0.2, 0.6, d)
    x = 0.3 * np.sin(2 * np.pi * f * t[:, None])
    xd = 0.3 * 2 * np.pi * f * np.cos(2 * np.pi * f * t[:, None])
    u = 10 * np.sin(2 * np.pi * 2 * f * t[:, None]) + rng.normal(0, 0.5, (n, d))
    return np.concatenate([x, xd, u, x + 0.02], axis=1)


def _normalizer(d: int) -> Normalizer:
    return Normalizer(np.zeros(4 * d), np.full(4 * d, 0.2), np.zeros(d), np.full(d, 0.005))


def time_online(predictor: object, layout: FeatureLayout, steps: int) -> np.ndarray:
    """Latencies (s) of ``steps`` model forecasts of an OnlinePredictor around ``predictor``."""
    online = OnlinePredictor(predictor)  # type: ignore[arg-type]
    d = layout.dof
    data = _stream(layout.window + WARM + steps, layout)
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
    from phri_intent.runtime.client import Client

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
        data = _stream(layout.window + WARM + steps, layout, seed=1)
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


#: The constrained scenario of ``controller-mpc-qp``: a person leads the tip along a
#: 0.1 m sine on each axis (0.3 to 0.5 Hz) with a forecast 1 cm ahead of the nominal path;
#: the robot's effort is limited to 8 N per axis, its speed to 0.17 m/s, its tip to a
#: +-0.1 m box. Unconstrained, |u_r| peaks at 7.4 / 9.6 N, |xd| at 0.15 / 0.19 m/s and the
#: forecast leaves the box near the sine's peaks: each bound is active on some steps,
#: none on all (the row records the share). OSQP at eps 1e-3, no polishing, state bounds
#: at plan steps 1, 5, 10, .., 50 (``state_every=5``), human inputs eliminated exactly.
QP_SCENARIO = {
    "force_limit": 8.0,
    "speed_limit": 0.17,
    "workspace": 0.1,
    "qp_eps": 1e-3,
    "qp_polish": False,
    "state_every": 5,
}


def time_controller(
    name: str, dof: int, steps: int, *, constrained: bool = False
) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """Latencies of ``steps`` controller steps at batch 1, N = 50, on a moving reference.

    ``cgt`` takes the forecast's 20th point (``effort``), ``mpc`` the whole forecast
    (``effort_trajectory``, closed form), ``constrained`` adds the bounds of
    :data:`QP_SCENARIO` (OSQP, warm-started from the last plan shifted).

    Returns:
        Wall times (s), the thread's CPU times (s) of the same steps (they leave out the
        time the thread waits for a core on a shared machine), and the QP's counters
        (share of steps with an active bound, fallbacks, mean OSQP iterations; empty for
        the unconstrained ones).
    """
    from phri_intent.control import MPCConfig, make_controller

    n = 50
    cfg = None
    sc = QP_SCENARIO
    if constrained:
        cfg = MPCConfig(
            force_limit=sc["force_limit"],
            speed_limit=sc["speed_limit"],
            workspace_lo=[-sc["workspace"]] * dof,
            workspace_hi=[sc["workspace"]] * dof,
            human_force="measured",
            qp_eps=sc["qp_eps"],
            qp_polish=bool(sc["qp_polish"]),
            state_every=int(sc["state_every"]),
            qp_time_budget_s=0.05,
        )
    ctrl = make_controller(name, dof=dof, config=cfg)
    dt = ctrl.robot.dt
    k = np.arange(WARM + steps + n + 1)[:, None] * dt
    f = np.linspace(0.3, 0.5, dof)[None, :]
    path = 0.1 * np.sin(2 * np.pi * f * k)  # (T, d) m
    vel = np.gradient(path, dt, axis=0)
    z = np.zeros((1, 2 * dof))
    lat, cpu = [], []
    active, iters = 0, 0
    stats = getattr(ctrl, "stats", {})
    groups = ("active_force", "active_speed", "active_workspace")
    for i in range(WARM + steps):
        xr, vr = path[None, i + 1 : i + n + 1], vel[None, i + 1 : i + n + 1]
        xh, vh = xr + 0.01, vr
        u_h = 200.0 * (xh[:, 19] - z[:, :dof]) - 20.0 * z[:, dof:]  # a person's pull (N)
        before = sum(stats.get(g, 0) for g in groups)
        c0 = time.thread_time()
        t0 = time.perf_counter()
        if name == "cgt":
            u = ctrl.effort(z, path[None, i], vel[None, i], xh[:, 19], vh[:, 19])
        else:
            u = ctrl.effort_trajectory(z, xr, vr, xh, vh, u_h=u_h)
        lat.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        if constrained and i >= WARM:
            active += int(sum(stats.get(g, 0) for g in groups) > before)
            iters += int(ctrl._qp.info.iter)  # type: ignore[attr-defined]
        z = ctrl.robot.step(z, u_h, u)
    extra: dict[str, float] = {}
    if constrained:
        extra = {
            "active_share": active / steps,
            "mean_osqp_iter": iters / steps,
            "fallbacks": float(stats["fallback_qp_shift"] + stats["fallback_qp_cgt"]),
        }
    return np.asarray(lat[WARM:]), np.asarray(cpu[WARM:]), extra


def controller_rows(steps: int) -> list[dict[str, object]]:
    """Rows ``controller-cgt``, ``controller-mpc``, ``controller-mpc-qp`` (+ ``-6dof``)."""
    rows = []
    for dof in (2, 6):
        suffix = "" if dof == 2 else "-6dof"
        for mode, name, qp in (
            ("cgt", "cgt", False),
            ("mpc", "mpc", False),
            ("mpc-qp", "mpc", True),
        ):
            desc = f"{name.upper()} dof={dof} N=50 batch 1" + (
                ", OSQP constraints (QP_SCENARIO)" if qp else ""
            )
            lat, cpu, extra = time_controller(name, dof, steps, constrained=qp)
            row = _row(f"controller-{mode}{suffix}", desc, lat)
            row["cpu_p50_ms"] = float(np.percentile(cpu, 50) * 1e3)
            row["cpu_p99_ms"] = float(np.percentile(cpu, 99) * 1e3)
            row.update(extra)
            rows.append(row)
    return rows


def _row(mode: str, model: str, lat: np.ndarray) -> dict[str, object]:
    ms = lat * 1e3
    return {
        "mode": mode,
        "model": model,
        "steps": int(ms.size),
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
    }


def markdown(report: dict, argv: list[str] | None) -> str:
    """The docs section for one run."""
    cmd = "python bench/latency.py " + " ".join(argv if argv is not None else sys.argv[1:])
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = [
        BEGIN,
        "",
        f"`{cmd.strip()}` ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
        f"{os.cpu_count()} CPU cores, 1-min load average {load:.1f} at the end):",
        "",
        "| mode | steps | p50 (ms) | p99 (ms) | max (ms) | speed-up (p50) vs window-eager |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in report["results"]:
        lines.append(
            f"| {r['mode']} | {r['steps']} | {r['p50_ms']:.3f} | {r['p99_ms']:.3f} | "
            f"{r['max_ms']:.3f} | {r['speedup_vs_window_eager']:.1f} |"
        )
    rt = report["server_roundtrip"]
    lines += [
        "",
        f"Server round trip (separate process, ipc://): p50 {rt['p50_ms']:.3f} ms, "
        f"p99 {rt['p99_ms']:.3f} ms.",
        "",
        END,
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write the JSON report."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", required=True, type=Path, help="output JSON file")
    ap.add_argument("--steps", type=int, default=5000, help="timed forecasts per mode (>= 1)")
    ap.add_argument("--roundtrip-steps", type=int, default=2000, help="timed server requests")
    ap.add_argument("--docs", type=Path, help="markdown file whose latency section to regenerate")
    ap.add_argument(
        "--skip-onnx", action="store_true", help="leave out window-onnx (no onnxruntime)"
    )
    ap.add_argument(
        "--controllers-only",
        action="store_true",
        help="time only the controller steps (rows controller-*), no predictor or server",
    )
    args = ap.parse_args(argv)
    if args.steps < 1 or args.roundtrip_steps < 1:
        ap.error("--steps and --roundtrip-steps must be >= 1")
    torch.set_num_threads(1)
    torch.manual_seed(0)
    if args.controllers_only:
        rows = controller_rows(args.steps)
        args.json.parent.mkdir(parents=True, exist_ok=True)
        out = {"period_ms": PERIOD_MS, "threads": 1, "qp_scenario": QP_SCENARIO, "results": rows}
        args.json.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
        for r in rows:
            print(
                f"{r['mode']:24s} p50 {r['p50_ms']:7.3f} ms  p99 {r['p99_ms']:7.3f} ms  "
                f"max {r['max_ms']:7.3f} ms  cpu p99 {r['cpu_p99_ms']:7.3f} ms"
            )
        return 0
    layout = FeatureLayout()  # k = 125, N = 50, dof = 2, dt = 8 ms
    mcfg = ModelConfig(zero_init_head=False)  # paper size: 3 x 250, FC (250, 200)
    window = LSTMPredictor(mcfg, layout, _normalizer(layout.dof))
    scfg = StreamingConfig(zero_init_head=False)
    streaming = StreamingPredictor(scfg, layout, _normalizer(layout.dof))
    desc = (
        f"LSTM {mcfg.layers}x{mcfg.hidden} FC {list(mcfg.fc)} k={layout.window} "
        f"N={layout.horizon} dof={layout.dof}, random init"
    )
    results = [_row("window-eager", f"{desc}, PyTorch", time_online(window, layout, args.steps))]
    if not args.skip_onnx:
        from phri_intent.runtime.onnx_backend import OnnxWindowPredictor, export_onnx

        with tempfile.TemporaryDirectory() as tmp:
            path = export_onnx(window, Path(tmp) / "window.onnx")
            onnx_pred = OnnxWindowPredictor(path, threads=1)
            lat = time_online(onnx_pred, layout, args.steps)
        results.append(_row("window-onnx", f"{desc}, ONNX Runtime 1 thread", lat))
    results.append(
        _row(
            "streaming",
            f"{desc}, streaming (1 LSTM step), PyTorch",
            time_online(streaming, layout, args.steps),
        )
    )
    if not args.skip_onnx:
        from phri_intent.runtime.onnx_backend import to_onnx

        lat = time_online(to_onnx(streaming, threads=1), layout, args.steps)
        results.append(
            _row("streaming-onnx", f"{desc}, streaming cell, ONNX Runtime 1 thread", lat)
        )
        # The same cell over the impedance base (the residual over the robot's own model):
        # the state also carries the last acc_samples velocities.
        imp = StreamingPredictor(replace(scfg, base="impedance"), layout, _normalizer(layout.dof))
        lat = time_online(to_onnx(imp, threads=1), layout, args.steps)
        results.append(
            _row(
                "streaming-onnx-impedance",
                f"{desc}, streaming cell over the impedance base, ONNX Runtime 1 thread",
                lat,
            )
        )
    # A task memory on the streaming model: 8000 stored states (about two of adriano's
    # 33 s trials at stride 2), k = 40 neighbours, one KD-tree query per step.
    mem_data = _stream(8000, layout, seed=2)
    d = layout.dof
    rng = np.random.default_rng(3)
    memory = TaskMemory(
        layout,
        np.concatenate([mem_data[:, :d], mem_data[:, d : 2 * d]], axis=1),
        rng.normal(0.0, 0.002, (len(mem_data), layout.horizon, d)),
        k=40,
    )
    fast: object = streaming
    if not args.skip_onnx:
        from phri_intent.runtime.onnx_backend import to_onnx

        fast = to_onnx(streaming, threads=1)
    results.append(
        _row(
            "streaming+memory",
            f"{desc}, streaming {'cell, ONNX Runtime 1 thread' if not args.skip_onnx else ''}"
            f" + task memory of {len(memory)} states, k {memory.k}",
            time_online(with_memory(fast, memory), layout, args.steps),  # type: ignore[arg-type]
        )
    )
    results += controller_rows(args.steps)
    base = results[0]["p50_ms"]
    for r in results:
        r["speedup_vs_window_eager"] = float(base) / float(r["p50_ms"])  # type: ignore[arg-type]
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = save_checkpoint(Path(tmp) / "streaming.pt", streaming)
        backend = "torch" if args.skip_onnx else "onnx"
        rt = time_roundtrip(ckpt, layout, args.roundtrip_steps, backend) * 1e3
    report = {
        "period_ms": PERIOD_MS,
        "threads": 1,
        "results": results,
        "server_roundtrip": {
            "p50_ms": float(np.percentile(rt, 50)),
            "p99_ms": float(np.percentile(rt, 99)),
        },
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    for r in results:
        print(
            f"{r['mode']:15s} p50 {r['p50_ms']:7.3f} ms  p99 {r['p99_ms']:7.3f} ms  "
            f"max {r['max_ms']:7.3f} ms  x{r['speedup_vs_window_eager']:.1f}"
        )
    if args.docs:
        replace_section(args.docs, BEGIN, END, markdown(report, argv))
    print(f"wrote {args.json}")
    print(
        f"server round trip p50 {report['server_roundtrip']['p50_ms']:.3f} ms  "
        f"p99 {report['server_roundtrip']['p99_ms']:.3f} ms"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
