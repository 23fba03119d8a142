"""End-to-end latency of the ROS 1 node through a roscore on loopback, ONNX streaming model.

Usage::

    python bench/ros_latency.py --json OUT [--trial DIR]

A roscore on a free loopback port (or ``$ROS_MASTER_URI`` when one answers), the node
(``phri-intent ros --backend onnx``, one thread) in its own process with the paper-size
streaming model (3 x 250 LSTM, FC (250, 200), k = 125, N = 50; **random weights**:
latency does not depend on them), and a shared real trial (default ``davide/trial_2``)
replayed at 125 Hz with its own stamps. Latency of a step: from publishing its last
input message to receiving its ``/human_target`` here (two hops through loopback, the
node's deserialisation, conditioning, scheduling, inference and serialisation). Steps
before the model speaks (warm-up) are left out. ``max_abs_diff_m``: the largest
difference from the offline forecasts of the same model in PyTorch over the same
samples (``StreamingPredictor.predict_episode``: state carried from the first sample,
as online).

Writes ``{"steps", "p50_ms", "p99_ms", "max_ms", "max_abs_diff_m"}`` plus context.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]


def _master(tmp: Path) -> subprocess.Popen | None:
    import rosgraph

    os.environ.setdefault("ROS_IP", "127.0.0.1")
    if os.environ.get("ROS_MASTER_URI") and rosgraph.is_master_online():
        return None
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    os.environ.update(
        ROS_MASTER_URI=f"http://127.0.0.1:{port}",
        ROS_IP="127.0.0.1",
        ROS_HOME=str(tmp),
        ROS_LOG_DIR=str(tmp / "log"),
    )
    proc = subprocess.Popen(
        ["roscore", "-p", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + 30
    while not rosgraph.is_master_online():
        if time.monotonic() > deadline:
            os.killpg(proc.pid, signal.SIGKILL)
            raise RuntimeError("roscore did not answer in 30 s")
        time.sleep(0.2)
    return proc


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write the JSON report."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", required=True, type=Path, help="output JSON file")
    default_trial = REPO.parent / "shared" / "data" / "real" / "davide" / "trial_2"
    shared = os.environ.get("PHRI_SHARED_DATA")
    if shared:
        default_trial = Path(shared) / "real" / "davide" / "trial_2"
    ap.add_argument("--trial", type=Path, default=default_trial, help="CSV trial folder")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)

    from phri_intent.data.csv_logs import read_trial
    from phri_intent.data.layout import FeatureLayout
    from phri_intent.predict.checkpoint import save_checkpoint
    from phri_intent.predict.model import Normalizer
    from phri_intent.predict.streaming import StreamingConfig, StreamingPredictor
    from phri_intent.runtime.ros import (
        GIL_SWITCH_S,
        import_ros,
        pose_array_positions,
        publish_trial,
    )
    from phri_intent.runtime.ros_core import trial_messages

    ros = import_ros()
    layout = FeatureLayout()
    norm = Normalizer(
        np.array([-0.1, -0.6, 0, 0, 0, 0, -0.1, -0.6]),
        np.array([0.1, 0.1, 0.1, 0.1, 5, 5, 0.1, 0.1]),
        np.zeros(2),
        np.full(2, 0.005),
    )
    model = StreamingPredictor(StreamingConfig(zero_init_head=False), layout, norm)
    ep, _ = read_trial(args.trial)
    offline = model.predict_episode(ep)  # (T, N, dof)
    msgs = trial_messages(args.trial)
    poses = [m for m in msgs if m.channel == "x"]
    index = {m.stamp: i for i, m in enumerate(poses)}

    with tempfile.TemporaryDirectory(prefix="phri-ros-bench-") as tmp_s:
        tmp = Path(tmp_s)
        ckpt = save_checkpoint(tmp / "streaming.pt", model)
        core = _master(tmp)
        env = dict(os.environ)
        env["PYTHONPATH"] = str(REPO / "src") + os.pathsep + env.get("PYTHONPATH", "")
        node = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "phri_intent.cli",
                "ros",
                "--model",
                str(ckpt),
                "--backend",
                "onnx",
                "_threads:=1",
                "_sync_timeout_s:=1.0",
                "_stale_after_s:=2.0",
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        sent: dict[tuple[int, int], float] = {}
        recv: dict[tuple[int, int], tuple[float, np.ndarray]] = {}
        lock = threading.Lock()

        def on_publish(m, t: float) -> None:
            sent[m.stamp] = t  # the last of a step's four messages wins

        def on_target(msg) -> None:
            t = time.perf_counter()
            with lock:
                recv[(msg.header.stamp.secs, msg.header.stamp.nsecs)] = (
                    t,
                    pose_array_positions(msg, 2),
                )

        try:
            sys.setswitchinterval(GIL_SWITCH_S)  # as the node does: the replayer is rospy too
            ros.rospy.init_node("phri_ros_latency_bench", anonymous=True, disable_signals=True)
            sub = ros.rospy.Subscriber(
                "/human_target", ros.geo.PoseArray, on_target, queue_size=5000, tcp_nodelay=True
            )
            deadline = time.monotonic() + 60
            while sub.get_num_connections() == 0:
                if node.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"node did not come up: {node.communicate()[0][-2000:]}")
                time.sleep(0.1)
            topics = {
                "x": "/current_pose",
                "xd": "/current_velocity",
                "u_h": "/human_wrench",
                "x_ref_r": "/robot_ref_pos",
            }
            publish_trial(ros, msgs, topics, on_publish=on_publish)
            deadline = time.monotonic() + 10
            while len(recv) < len(poses) and time.monotonic() < deadline:
                time.sleep(0.1)
        finally:
            node.send_signal(signal.SIGINT)
            try:
                log = node.communicate(timeout=15)[0]
            except subprocess.TimeoutExpired:
                node.kill()
                log = ""
            if core is not None:
                os.killpg(core.pid, signal.SIGINT)
                core.wait(15)
    lat, diff = [], []
    for stamp, (t_recv, pos) in recv.items():
        i = index[stamp]
        if i < layout.window - 1:
            continue  # warm-up: the fallback answers
        lat.append(t_recv - sent[stamp])
        diff.append(float(np.max(np.abs(pos - offline[i]))))
    ms = np.asarray(lat) * 1e3
    report = {
        "steps": int(ms.size),
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
        "max_abs_diff_m": float(max(diff)),
        "trial": f"{args.trial.parent.name}/{args.trial.name}",
        "published_steps": len(poses),
        "forecasts_received": len(recv),
        "model": "streaming LSTM 3x250 FC (250, 200) k=125 N=50 dof=2, random init, "
        "ONNX Runtime 1 thread",
        "cpu_cores": os.cpu_count(),
        "load_avg_1min": os.getloadavg()[0],
        "node_log_tail": log[-600:],
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    print(
        f"{report['steps']} steps: p50 {report['p50_ms']:.3f} ms  p99 {report['p99_ms']:.3f} ms  "
        f"max {report['max_ms']:.3f} ms  max |diff| {report['max_abs_diff_m']:.2e} m; "
        f"wrote {args.json}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
