"""End-to-end latency of the ROS 2 node on loopback DDS, ONNX streaming model (rclpy).

The protocol of ``bench/ros2_latency.py`` (:func:`run_ros2_latency`), the ROS 2 twin of
:mod:`phri_intent.experiment.protocols.ros_latency`: the node (``phri-intent ros2 --backend onnx``,
one thread, a single-threaded executor) in its own process with the paper-size streaming
model (3 x 250 LSTM, FC (250, 200), k = 125, N = 50; **random weights**: latency does not
depend on them), and a recorded CSV trial replayed at 125 Hz with its own stamps from
this process. Latency of a step: from publishing its last input message to receiving its
``/human_target`` here (two hops over DDS on loopback, the node's deserialisation,
alignment, inference and serialisation). Steps before the model speaks (warm-up) are left
out. ``max_abs_diff_m``: the largest difference from the offline forecasts of the same
model in PyTorch over the same samples (``StreamingLSTMPredictor.predict_episode``).

DDS stays on this machine: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (Iron and newer)
and ``ROS_LOCALHOST_ONLY=1`` (Humble) are set here and for the node, and unless
``ROS_DOMAIN_ID`` is set a domain of its own (from the process id) keeps parallel runs
apart. Needs rclpy (the ROS 2 wheels of ``.ci/ros2.sh``, or a sourced ROS 2); imported only
when the protocol runs.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import torch

import phri_intent
from phri_intent.data.csv_logs import read_trial
from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.protocols.ros_latency import (
    MODEL,
    TOPICS,
    bench_model,
    latency_stats,
    scheduling,
    step_latencies,
)
from phri_intent.predict.checkpoint import save_checkpoint
from phri_intent.runtime.ros2_cdr import read_pose_array
from phri_intent.runtime.ros_replay import trial_messages

#: The environment that keeps DDS discovery and traffic on loopback.
LOOPBACK_ENV = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_LOCALHOST_ONLY": "1"}


def loopback_env() -> dict[str, str]:
    """Set (in this process) and return the variables that keep DDS on this machine."""
    os.environ.update(LOOPBACK_ENV)
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
    return {**LOOPBACK_ENV, "ROS_DOMAIN_ID": os.environ["ROS_DOMAIN_ID"]}


def node_command(
    ckpt: Path, backend: str, input_depth: int, executor: str = "wait-set"
) -> list[str]:
    """The node's command line (generous timeouts: other jobs share the cores)."""
    return [
        sys.executable, "-m", "phri_intent.cli", "ros2", "--model", str(ckpt),
        "--backend", backend, "--ros-args", "-p", "threads:=1", "-p", "sync_timeout_s:=1.0",
        "-p", "stale_after_s:=2.0", "-p", f"input_depth:={input_depth}",
        "-p", f"executor:={executor}",
    ]  # fmt: skip


def _never(_msg: Any) -> None:
    """The callback of a subscription taken by a wait loop (never called)."""


def _die_with_parent() -> None:
    """In the node's child process: SIGTERM when this process dies (Linux prctl).

    So that a replay killed by a test's timeout leaves no node spinning behind it.
    """
    import ctypes

    pr_set_pdeathsig = 1
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)


def replay_through_node(
    trial: Path,
    ckpt: Path,
    *,
    backend: str = "onnx",
    input_depth: int = 1,
    bag: Path | None = None,
    src: Path | None = None,
    executor: str = "wait-set",
) -> dict[str, Any]:
    """Start the node on ``ckpt``, replay ``trial`` into it, collect every forecast.

    Args:
        trial: CSV trial folder.
        ckpt: Checkpoint the node loads.
        backend: The node's backend.
        input_depth: The node's input QoS depth.
        bag: Also record the input topics into this ROS 2 bag folder (``rosbags``).
        src: Prepended to the node's ``PYTHONPATH`` (default: this package's folder).
        executor: The node's ``executor`` parameter.

    Returns:
        ``sent`` (stamp -> publish time of its last input, s), ``recv`` (stamp ->
        (receive time, (N, dof) forecast)), ``poses`` (the trial's pose messages),
        ``node_log`` (its output), ``bag_messages``.
    """
    from phri_intent.runtime.ros2 import import_ros2
    from phri_intent.runtime.ros2_replay import BagRecorder, publish_trial

    src = src if src is not None else Path(phri_intent.__file__).resolve().parents[1]
    env_vars = loopback_env()
    ros = import_ros2()
    rclpy = ros.rclpy
    msgs = trial_messages(trial)
    poses = [m for m in msgs if m.channel == "x"]
    env = {**os.environ, **env_vars}
    env["PYTHONPATH"] = str(src) + os.pathsep + env.get("PYTHONPATH", "")
    node_proc = subprocess.Popen(
        node_command(ckpt, backend, input_depth, executor),
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
    )
    sent: dict[tuple[int, int], float] = {}
    recv: dict[tuple[int, int], tuple[float, np.ndarray]] = {}

    def on_publish(m: Any, t: float) -> None:
        sent[m.stamp] = t  # the last of a step's four messages wins

    rclpy.init()
    node = rclpy.create_node("phri_ros2_replay")
    from rclpy.executors import SingleThreadedExecutor

    from phri_intent.runtime.ros2_loop import RawInputs, not_in_executor

    local = SingleThreadedExecutor()
    local.add_node(node)
    spinner = threading.Thread(target=local.spin, daemon=True)  # the bag recorder's
    recorder = None
    n_bag = 0
    log = ""
    try:
        q = ros.qos
        qos = q.QoSProfile(
            history=q.HistoryPolicy.KEEP_LAST, depth=5000, reliability=q.ReliabilityPolicy.RELIABLE
        )
        # The forecasts are taken raw (the time a C++ controller would have them, not
        # rclpy's building of 50 Python Pose objects, ~1 ms) by this thread between its
        # messages (publish_trial's idle), as the node takes its inputs.
        target = RawInputs(
            node,
            [
                node.create_subscription(
                    ros.geo.PoseArray, "/human_target", _never, qos, raw=True,
                    callback_group=not_in_executor(),
                )
            ],
        )  # fmt: skip

        def poll(timeout_s: float) -> None:
            for _, data in target.wait(timeout_s):
                t = time.perf_counter()
                stamp, _, forecast = read_pose_array(data)
                recv[stamp] = (t, forecast[:, :2].copy())

        if bag is not None:
            recorder = BagRecorder(ros, node, bag, TOPICS)
            spinner.start()
        deadline = time.monotonic() + 60
        while node.count_publishers("/human_target") == 0:
            if node_proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"node did not come up: {node_proc.communicate()[0][-2000:]}")
            time.sleep(0.1)
        sys.setswitchinterval(2e-4)  # as the node does
        publish_trial(
            ros,
            node,
            msgs,
            TOPICS,
            on_publish=on_publish,
            min_subscribers=2 if bag else 1,
            idle=lambda wait: poll(wait - 3e-4 if wait > 5e-4 else 0.0),
        )
        deadline = time.monotonic() + 10
        while len(recv) < len(poses) and time.monotonic() < deadline:
            poll(0.1)
    finally:
        node_proc.send_signal(signal.SIGINT)
        try:
            log = node_proc.communicate(timeout=15)[0]
        except subprocess.TimeoutExpired:
            node_proc.kill()
            log = node_proc.communicate()[0] or ""
        if recorder is not None:
            time.sleep(0.2)
            n_bag = recorder.count
            recorder.close()
        local.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return {"sent": sent, "recv": recv, "poses": poses, "node_log": log, "bag_messages": n_bag}


def replay_to_npz(
    trial: Path,
    ckpt: Path,
    out: Path,
    *,
    backend: str = "torch",
    input_depth: int = 1,
    bag: Path | None = None,
) -> Path:
    """Replay ``trial`` into the node on ``ckpt``; save what came back (the replay test).

    The test runs this in the ROS 2 Python (``.ci/ros2.sh``'s venv) and compares in its
    own. ``out`` (npz): ``pose_stamps`` (T, 2) of the trial, ``stamps`` (M, 2) and
    ``forecasts`` (M, N, 2) received, ``node_log``, ``bag_messages``.
    """
    run = replay_through_node(trial, ckpt, backend=backend, input_depth=input_depth, bag=bag)
    stamps = sorted(run["recv"])
    np.savez(
        out,
        pose_stamps=np.array([m.stamp for m in run["poses"]], dtype=np.int64),
        stamps=np.array(stamps, dtype=np.int64).reshape(-1, 2),
        forecasts=np.array([run["recv"][s][1] for s in stamps]),
        node_log=np.array(run["node_log"]),
        bag_messages=np.array(run["bag_messages"]),
    )
    return out


def _plain_message(m: Any) -> SimpleNamespace:
    """A ReplayMessage as an attribute tree (what the core reads of an rclpy message)."""
    root = SimpleNamespace(
        header=SimpleNamespace(
            stamp=SimpleNamespace(sec=m.stamp[0], nanosec=m.stamp[1]), frame_id=m.frame_id
        )
    )
    for dotted, value in m.fields.items():
        *path, last = dotted.split(".")
        obj = root
        for part in path:
            if not hasattr(obj, part):
                setattr(obj, part, SimpleNamespace())
            obj = getattr(obj, part)
        setattr(obj, last, value)
    return root


def core_step_times(trial: Path, ckpt: Path, *, backend: str = "onnx") -> np.ndarray:
    """(steps,) time (ms) the node's own work takes per step, without DDS or scheduling.

    The trial's messages go straight into the node's core (built as the node builds it,
    one thread); a step's time runs from handing in its last message to the CDR bytes of
    its ``/human_target`` and ``/human_target_point``, what the node then publishes.
    Warm-up steps are left out.
    """
    from phri_intent.runtime import ros2_cdr as cdr
    from phri_intent.runtime.ros_config import NodeConfig
    from phri_intent.runtime.ros_core import build_core
    from phri_intent.runtime.ros_output import output_poses

    core = build_core(NodeConfig(model=str(ckpt), backend=backend, threads=1, sync_timeout_s=1.0))
    i_ref = core.online.reference_index
    plain = [(m.channel, _plain_message(m)) for m in trial_messages(trial)]
    times = []
    for n, (channel, msg) in enumerate(plain):
        t0 = time.perf_counter()
        outs = core.on_message(channel, msg, now=n * 0.002)
        for out in outs:
            pos, quat = output_poses(out, 2)
            cdr.pose_array(out.stamp, out.frame_id, pos, quat)
            cdr.pose_stamped(out.stamp, out.frame_id, pos[i_ref], quat[i_ref])
        if outs and outs[-1].source == "model":
            times.append(time.perf_counter() - t0)
    return np.asarray(times) * 1e3


def run_ros2_latency(
    trial: Path,
    *,
    seed: int = 0,
    src: Path | None = None,
    input_depth: int = 1,
    executor: str = "wait-set",
) -> dict[str, Any]:
    """Replay ``trial`` into the node and time every step (see the module docstring).

    ``executor``: the node's ``executor`` parameter (``wait-set``, ``single-threaded``).

    Returns:
        ``{"steps", "p50_ms", "p99_ms", "max_ms", "max_abs_diff_m"}`` plus context.
    """
    torch.manual_seed(seed)
    layout = FeatureLayout()
    model = bench_model(layout)
    ep, _ = read_trial(trial)
    offline = model.predict_episode(ep)  # (T, N, dof)
    with tempfile.TemporaryDirectory(prefix="phri-ros2-bench-") as tmp:
        ckpt = save_checkpoint(Path(tmp) / "streaming.pt", model)
        run = replay_through_node(trial, ckpt, input_depth=input_depth, src=src, executor=executor)
        core_ms = core_step_times(trial, ckpt)
    index = {m.stamp: i for i, m in enumerate(run["poses"])}
    ms, diff = step_latencies(run["sent"], run["recv"], index, offline, layout.window)
    return {
        **latency_stats(ms, diff),
        "node_work_p50_ms": float(np.percentile(core_ms, 50)),
        "node_work_p99_ms": float(np.percentile(core_ms, 99)),
        "node_work_note": "the node's own work per step (core + ONNX + CDR), no DDS: "
        "core_step_times()",
        "trial": f"{trial.parent.name}/{trial.name}",
        "published_steps": len(run["poses"]),
        "forecasts_received": len(run["recv"]),
        "model": MODEL,
        "transport": "ROS 2 rclpy, rmw "
        + os.environ.get("RMW_IMPLEMENTATION", "default (rmw_fastrtps_cpp)")
        + ", loopback",
        "input_qos": f"KEEP_LAST {input_depth}, BEST_EFFORT",
        "executor": executor,
        "scheduling": scheduling(),
        "rclpy": _rclpy_version(),
        "cpu_cores": os.cpu_count(),
        "load_avg_1min": os.getloadavg()[0],
        "node_log_tail": run["node_log"][-600:],
    }


def _rclpy_version() -> str:
    from importlib import metadata

    for dist in ("ros-rclpy", "rclpy"):
        try:
            return f"{dist} {metadata.version(dist)}"
        except metadata.PackageNotFoundError:
            continue
    return "unknown (a sourced ROS 2)"


__all__ = [
    "LOOPBACK_ENV",
    "loopback_env",
    "node_command",
    "replay_through_node",
    "replay_to_npz",
    "core_step_times",
    "run_ros2_latency",
]
