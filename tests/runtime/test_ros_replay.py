"""The ROS 1 node against a real roscore: a shared real trial replayed at 125 Hz.

Needs Debian's ROS 1 (``.ci/ros.sh`` installs it and makes the venv see it) and the
shared recordings; skips with the reason otherwise. Uses the master at
``$ROS_MASTER_URI`` when one answers, else starts a roscore on a free loopback port.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from phri_intent.runtime.ros_messages import stamp_seconds
from phri_intent.runtime.ros_replay import trial_messages

TRIAL = ("davide", "trial_2")  # 1983 samples (15.9 s), the shortest real trial
REPO = Path(__file__).resolve().parents[2]


def _shared_trial() -> Path:
    root = Path(os.environ.get("PHRI_SHARED_DATA", REPO.parent / "shared" / "data"))
    trial = root / "real" / TRIAL[0] / TRIAL[1]
    if not trial.is_dir():
        pytest.skip(f"shared recording {trial} not found (set PHRI_SHARED_DATA)")
    return trial


def _ros():
    from phri_intent.runtime.ros import RosUnavailableError, import_ros

    try:
        ros = import_ros()
    except RosUnavailableError as e:
        pytest.skip(f"ROS 1 not available: {e}")
    import shutil

    for tool in ("roscore", "rosbag"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} not on PATH: run .ci/ros.sh (installs Debian's ros-core)")
    return ros


def _online() -> bool:
    import rosgraph

    return bool(rosgraph.is_master_online())


@pytest.fixture(scope="module")
def ros_master(tmp_path_factory):
    """A running master on loopback; rospy initialised in this process."""
    ros = _ros()
    os.environ.setdefault("ROS_IP", "127.0.0.1")
    proc = None
    if not (os.environ.get("ROS_MASTER_URI") and _online()):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        home = tmp_path_factory.mktemp("roshome")
        os.environ.update(
            ROS_MASTER_URI=f"http://127.0.0.1:{port}",
            ROS_IP="127.0.0.1",
            ROS_HOME=str(home),
            ROS_LOG_DIR=str(home / "log"),
        )
        log = open(home / "roscore.log", "w")  # noqa: SIM115 - closed at teardown
        proc = subprocess.Popen(
            ["roscore", "-p", str(port)],
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        deadline = time.monotonic() + 30
        while not _online():
            if time.monotonic() > deadline or proc.poll() is not None:
                proc.kill()
                pytest.fail(f"roscore did not answer in 30 s: {(home / 'roscore.log').read_text()}")
            time.sleep(0.2)
    ros.rospy.init_node("phri_replay_test", anonymous=True, disable_signals=True)
    yield ros
    if proc is not None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    import torch

    from phri_intent.data.layout import FeatureLayout
    from phri_intent.predict.checkpoint import save_checkpoint
    from phri_intent.predict.config import ModelConfig
    from phri_intent.predict.normalizer import Normalizer
    from phri_intent.predict.window import LSTMPredictor

    torch.manual_seed(0)
    layout = FeatureLayout(dof=2, window=25, horizon=25, dt=0.008)
    norm = Normalizer(
        np.array([-0.1, -0.6, 0, 0, 0, 0, -0.1, -0.6]),
        np.array([0.1, 0.1, 0.1, 0.1, 5, 5, 0.1, 0.1]),
        np.zeros(2),
        np.full(2, 0.005),
    )
    cfg = ModelConfig(hidden=16, layers=1, fc=(16,), zero_init_head=False)
    path = tmp_path_factory.mktemp("model") / "tiny.pt"
    return save_checkpoint(path, LSTMPredictor(cfg, layout, norm))


def _env() -> dict[str, str]:
    env = dict(os.environ)
    src = str(REPO / "src")
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _node(ckpt: Path, *params: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "phri_intent.cli", "ros", "--model", str(ckpt), *params]
    return subprocess.Popen(
        cmd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


def _stop(proc: subprocess.Popen, timeout: float = 15) -> str:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out or ""


@pytest.mark.slow
def test_replay_equals_offline_forecasts_and_bag_round_trips(
    ros_master, checkpoint, tmp_path
) -> None:
    ros = ros_master
    rospy, geo = ros.rospy, ros.geo
    trial = _shared_trial()
    t_start = time.monotonic()

    from phri_intent.cli import main as cli_main
    from phri_intent.data.bags import read_bag
    from phri_intent.data.csv_logs import read_trial
    from phri_intent.runtime.ros import pose_array_positions, publish_trial

    # Offline: exactly what `phri-intent predict` writes for the same samples.
    npz = tmp_path / "offline.npz"
    assert (
        cli_main(["predict", "--model", str(checkpoint), "--data", str(trial), "--out", str(npz)])
        == 0
    )
    offline = np.load(npz)
    steps, pred = offline["ep0_step"], offline["ep0_pred"]

    got: dict[tuple[int, int], np.ndarray] = {}
    lock = threading.Lock()

    def on_target(msg) -> None:
        with lock:
            got[(msg.header.stamp.secs, msg.header.stamp.nsecs)] = pose_array_positions(msg, 2)

    sub = rospy.Subscriber("/human_target", geo.PoseArray, on_target, queue_size=5000)
    bag = tmp_path / "replay.bag"
    topics = ["/current_pose", "/current_velocity", "/human_wrench", "/robot_ref_pos"]
    rec = subprocess.Popen(
        ["rosbag", "record", "--tcpnodelay", "-O", str(bag), *topics],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=tmp_path,
        start_new_session=True,  # its own group: the SIGINT reaches the recorder it spawns
    )
    # A generous sync timeout: under CPU load the four topics' callbacks may lag.
    node = _node(checkpoint, "_sync_timeout_s:=1.0", "_stale_after_s:=2.0")
    try:
        deadline = time.monotonic() + 40
        while sub.get_num_connections() == 0:
            assert node.poll() is None, _stop(node)
            assert time.monotonic() < deadline, "the node never published /human_target"
            time.sleep(0.1)
        msgs = trial_messages(trial)
        poses = [m for m in msgs if m.channel == "x"]
        n = publish_trial(
            ros,
            msgs,
            dict(zip(("x", "xd", "u_h", "x_ref_r"), topics, strict=True)),
            min_subscribers=2,
        )
        assert n == len(msgs) == 4 * len(poses)
        deadline = time.monotonic() + 10
        stamps = {m.stamp for m in poses}
        while len(stamps & set(got)) < len(poses) and time.monotonic() < deadline:
            time.sleep(0.1)
    finally:
        log = _stop(node)
        os.killpg(rec.pid, signal.SIGINT)
        rec.wait(15)
        sub.unregister()
    # `rosbag record` hands the work to a child that closes the bag (replay.bag.active ->
    # replay.bag) after the wrapper has returned: wait for the rename.
    deadline = time.monotonic() + 20
    while not bag.exists() and time.monotonic() < deadline:
        time.sleep(0.1)

    # One forecast per control period, each equal to the offline one to 1e-6 m. Others
    # can only be the watchdog's hold forecasts, once the replay has ended and the stop
    # took longer than stale_after_s on a loaded machine.
    at_poses = {m.stamp for m in poses} & set(got)
    assert len(at_poses) == len(poses), log[-2000:]
    assert all(s > poses[-1].stamp for s in set(got) - at_poses), log[-2000:]
    diffs = []
    for step, p in zip(steps, pred, strict=True):
        stamp = poses[int(step)].stamp
        assert stamp in got, f"no forecast at step {step}"
        diffs.append(np.max(np.abs(got[stamp] - p)))
    assert len(diffs) == len(steps) > 1500
    bad = [(int(s), float(x)) for s, x in zip(steps, diffs, strict=True) if x > 1e-6]
    assert max(diffs) <= 1e-6, (
        f"max |node - offline| = {max(diffs):.3g} m at {bad[:20]}; {log[-1500:]}"
    )

    # The bag of the replay reads back as the same episode.
    ep_csv, _ = read_trial(trial)
    ep_bag, _ = read_bag(bag)
    for name in ("t", "x", "xd", "u_h", "x_ref_r"):
        np.testing.assert_array_equal(getattr(ep_bag, name), getattr(ep_csv, name), err_msg=name)
    assert stamp_seconds(*poses[0].stamp) > 0
    # ... and the recorded run trains: `phri-intent train` on the bag itself.
    model = tmp_path / "from_bag.pt"
    train = ["train", "--data", str(bag), "--out", str(model), "--epochs", "1"]
    assert cli_main([*train, "--stride", "40", "--val-fraction", "0", "--threads", "1"]) == 0
    assert model.is_file()
    assert time.monotonic() - t_start < 90, "replay test took over 90 s"


def test_bad_parameter_stops_the_node_with_its_name(ros_master, checkpoint) -> None:
    node = _node(checkpoint, "_gap_factor:=0.5", "__name:=phri_bad_param")
    out = _stop_after(node, 30)
    assert node.returncode == 2 and "gap_factor" in out, out[-2000:]
    missing = _node(Path("/nonexistent/model.pt"), "__name:=phri_bad_model")
    out = _stop_after(missing, 30)
    assert missing.returncode == 2 and "parameter 'model'" in out, out[-2000:]


def _stop_after(proc: subprocess.Popen, timeout: float) -> str:
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        return _stop(proc)
    return out or ""
