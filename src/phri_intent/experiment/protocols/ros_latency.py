"""End-to-end latency of the ROS 1 node through a roscore on loopback, ONNX streaming model.

The protocol of ``bench/ros_latency.py`` (:func:`run_ros_latency`). A roscore on a free
loopback port (or ``$ROS_MASTER_URI`` when one answers), the node
(``phri-intent ros --backend onnx``, one thread) in its own process with the paper-size
streaming model (3 x 250 LSTM, FC (250, 200), k = 125, N = 50; **random weights**:
latency does not depend on them), and a recorded CSV trial replayed at 125 Hz with its
own stamps. Latency of a step: from publishing its last input message to receiving its
``/human_target`` here (two hops through loopback, the node's deserialisation,
conditioning, scheduling, inference and serialisation). Steps before the model speaks
(warm-up) are left out. ``max_abs_diff_m``: the largest difference from the offline
forecasts of the same model in PyTorch over the same samples
(``StreamingLSTMPredictor.predict_episode``: state carried from the first sample, as online).

Needs ROS 1 (``rospy``, ``rosgraph``, ``roscore``); the ROS modules are imported only when
the protocol runs, so that this module imports without them.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

import phri_intent
from phri_intent.data.csv_logs import read_trial
from phri_intent.data.layout import FeatureLayout
from phri_intent.predict.checkpoint import save_checkpoint
from phri_intent.predict.config import StreamingConfig
from phri_intent.predict.normalizer import Normalizer
from phri_intent.predict.streaming import StreamingLSTMPredictor
from phri_intent.runtime.ros import GIL_SWITCH_S, import_ros, pose_array_positions, publish_trial
from phri_intent.runtime.ros_replay import trial_messages

#: The node's input topics, by sample channel.
TOPICS = {
    "x": "/current_pose",
    "xd": "/current_velocity",
    "u_h": "/human_wrench",
    "x_ref_r": "/robot_ref_pos",
}
MODEL = "streaming LSTM 3x250 FC (250, 200) k=125 N=50 dof=2, random init, ONNX Runtime 1 thread"


def start_master(tmp: Path) -> subprocess.Popen[bytes] | None:
    """A roscore on a free loopback port (logs under ``tmp``), or None when one answers.

    Sets ``ROS_MASTER_URI``, ``ROS_IP`` (and ``ROS_HOME``, ``ROS_LOG_DIR``) in this
    process's environment.
    """
    import rosgraph  # ROS 1 is optional: imported only when the protocol runs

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


def scheduling() -> str:
    """This process's scheduling policy (the node inherits it), e.g. ``SCHED_FIFO 10``."""
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
    policy = os.sched_getscheduler(0)
    prio = os.sched_getparam(0).sched_priority
    return names.get(policy, str(policy)) + (f" {prio}" if prio else "")


def bench_model(layout: FeatureLayout) -> StreamingLSTMPredictor:
    """The paper-size streaming model with random weights (from the torch random state)."""
    norm = Normalizer(
        np.array([-0.1, -0.6, 0, 0, 0, 0, -0.1, -0.6]),
        np.array([0.1, 0.1, 0.1, 0.1, 5, 5, 0.1, 0.1]),
        np.zeros(2),
        np.full(2, 0.005),
    )
    return StreamingLSTMPredictor(StreamingConfig(zero_init_head=False), layout, norm)


def step_latencies(
    sent: Mapping[tuple[int, int], float],
    recv: Mapping[tuple[int, int], tuple[float, np.ndarray]],
    index: Mapping[tuple[int, int], int],
    offline: np.ndarray,
    window: int,
) -> tuple[np.ndarray, list[float]]:
    """Latencies (ms) and forecast differences (m) of the steps after the warm-up.

    Args:
        sent: Stamp -> time (s) the step's last input message was published.
        recv: Stamp -> (time received (s), forecast positions (N, dof)).
        index: Stamp -> sample index in the trial.
        offline: (T, N, dof) the offline forecasts of the same model.
        window: k; steps before sample k - 1 (the fallback answers) are left out, and so
            are forecasts at no sample's stamp (the watchdog's, after the replay).
    """
    lat, diff = [], []
    for stamp, (t_recv, pos) in recv.items():
        i = index.get(stamp)
        if i is None:
            continue  # the watchdog's hold forecast once the replay has ended
        if i < window - 1:
            continue  # warm-up: the fallback answers
        lat.append(t_recv - sent[stamp])
        diff.append(float(np.max(np.abs(pos - offline[i]))))
    return np.asarray(lat) * 1e3, diff


def latency_stats(ms: np.ndarray, diff: list[float]) -> dict[str, Any]:
    """The head of both latency benches' records, from :func:`step_latencies`' output.

    Returns:
        ``{"steps", "p50_ms", "p99_ms", "max_ms", "max_abs_diff_m"}``.
    """
    return {
        "steps": int(ms.size),
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
        "max_abs_diff_m": float(max(diff)),
    }


def _node_cmd(ckpt: Path) -> list[str]:
    return [
        sys.executable, "-m", "phri_intent.cli", "ros", "--model", str(ckpt),
        "--backend", "onnx", "_threads:=1", "_sync_timeout_s:=1.0", "_stale_after_s:=2.0",
    ]  # fmt: skip


def run_ros_latency(trial: Path, *, seed: int = 0, src: Path | None = None) -> dict[str, Any]:
    """Replay ``trial`` into the node and time every step (see the module docstring).

    Args:
        trial: CSV trial folder.
        seed: Torch seed of the model's random weights.
        src: Prepended to the node's ``PYTHONPATH`` (default the folder holding this
            ``phri_intent`` package).

    Returns:
        ``{"steps", "p50_ms", "p99_ms", "max_ms", "max_abs_diff_m"}`` plus context.
    """
    torch.manual_seed(seed)
    src = src if src is not None else Path(phri_intent.__file__).resolve().parents[1]
    ros = import_ros()
    layout = FeatureLayout()
    model = bench_model(layout)
    ep, _ = read_trial(trial)
    offline = model.predict_episode(ep)  # (T, N, dof)
    msgs = trial_messages(trial)
    poses = [m for m in msgs if m.channel == "x"]
    index = {m.stamp: i for i, m in enumerate(poses)}

    with tempfile.TemporaryDirectory(prefix="phri-ros-bench-") as tmp_s:
        tmp = Path(tmp_s)
        ckpt = save_checkpoint(tmp / "streaming.pt", model)
        core = start_master(tmp)
        env = dict(os.environ)
        env["PYTHONPATH"] = str(src) + os.pathsep + env.get("PYTHONPATH", "")
        node = subprocess.Popen(
            _node_cmd(ckpt), env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        sent: dict[tuple[int, int], float] = {}
        recv: dict[tuple[int, int], tuple[float, np.ndarray]] = {}
        lock = threading.Lock()

        def on_publish(m: Any, t: float) -> None:
            sent[m.stamp] = t  # the last of a step's four messages wins

        def on_target(msg: Any) -> None:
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
            publish_trial(ros, msgs, TOPICS, on_publish=on_publish)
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
    ms, diff = step_latencies(sent, recv, index, offline, layout.window)
    return {
        **latency_stats(ms, diff),
        "trial": f"{trial.parent.name}/{trial.name}",
        "published_steps": len(poses),
        "forecasts_received": len(recv),
        "model": MODEL,
        "cpu_cores": os.cpu_count(),
        "load_avg_1min": os.getloadavg()[0],
        "scheduling": scheduling(),
        "node_log_tail": log[-600:],
    }
