"""The ROS 2 node through rclpy: a shared real trial replayed at 125 Hz over loopback DDS.

Needs ``$PHRI_ROS2_PYTHON``, a Python with rclpy (``.ci/ros2.sh`` installs the pinned
wheels into a venv of their own and exports it with the loopback variables), and the
shared recordings; skips with the reason otherwise. The ROS 2 side runs as subprocesses
of that Python; the comparison runs here.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from phri_intent.runtime.ros_messages import stamp_seconds

TRIAL = ("davide", "trial_2")  # 1983 samples (15.9 s), the shortest real trial
REPO = Path(__file__).resolve().parents[2]


def _shared_trial() -> Path:
    root = Path(os.environ.get("PHRI_SHARED_DATA", REPO.parent / "shared" / "data"))
    trial = root / "real" / TRIAL[0] / TRIAL[1]
    if not trial.is_dir():
        pytest.skip(f"shared recording {trial} not found (set PHRI_SHARED_DATA)")
    return trial


@pytest.fixture(scope="module")
def ros2_python() -> str:
    py = os.environ.get("PHRI_ROS2_PYTHON")
    if not py or not os.access(py, os.X_OK):
        pytest.skip("no PHRI_ROS2_PYTHON (a Python with rclpy): source .ci/ros2.sh")
    # DDS discovery and traffic must stay on this machine.
    assert os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST"
    assert os.environ.get("ROS_LOCALHOST_ONLY") == "1"
    return py


def _env() -> dict[str, str]:
    env = dict(os.environ)
    src = str(REPO / "src")
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))  # apart from parallel runs
    return env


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


@pytest.mark.slow
def test_ros2_replay_equals_offline_forecasts_and_bag_round_trips(
    ros2_python, checkpoint, tmp_path
) -> None:
    from phri_intent.cli import main as cli_main
    from phri_intent.data.bags import read_bag
    from phri_intent.data.csv_logs import read_trial

    trial = _shared_trial()
    npz = tmp_path / "offline.npz"
    assert (
        cli_main(["predict", "--model", str(checkpoint), "--data", str(trial), "--out", str(npz)])
        == 0
    )
    offline = np.load(npz)
    steps, pred = offline["ep0_step"], offline["ep0_pred"]

    got_npz, bag = tmp_path / "ros2.npz", tmp_path / "replay_bag"
    code = (
        "import sys; from pathlib import Path; "
        "from phri_intent.experiment.protocols.ros2_latency import replay_to_npz; "
        "replay_to_npz(Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3]), "
        "backend='torch', input_depth=1000, bag=Path(sys.argv[4]))"
    )
    # input_depth=1000 (the node's default is 1, the last sample only): the test demands
    # every step, and other jobs on the cores may stall the node's process for a while
    # (a 650 ms stall was seen here with six jobs on two cores).
    proc = subprocess.run(
        [ros2_python, "-c", code, str(trial), str(checkpoint), str(got_npz), str(bag)],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    got = np.load(got_npz)
    log = str(got["node_log"])
    received = {tuple(s): f for s, f in zip(got["stamps"].tolist(), got["forecasts"], strict=True)}
    poses = [tuple(s) for s in got["pose_stamps"].tolist()]
    assert len(poses) == 1983

    # One forecast per control period, each equal to the offline one to 1e-6 m.
    missing = [p for p in poses if p not in received]
    assert not missing, f"{len(missing)} steps without a forecast; {log[-1500:]}"
    diffs = np.array(
        [np.max(np.abs(received[poses[int(s)]] - p)) for s, p in zip(steps, pred, strict=True)]
    )
    assert len(diffs) == len(steps) > 1500
    assert diffs.max() <= 1e-6, f"max |node - offline| = {diffs.max():.3g} m; {log[-1500:]}"
    assert "phri-intent ros2: stopped" in log and "'bad_stamp': 0" in log

    # The ROS 2 bag of the replay (recorded from the wire) reads back as the same episode.
    assert int(got["bag_messages"]) == 4 * len(poses)
    ep_csv, _ = read_trial(trial)
    ep_bag, _ = read_bag(bag)
    for name in ("t", "x", "xd", "u_h", "x_ref_r"):
        np.testing.assert_array_equal(getattr(ep_bag, name), getattr(ep_csv, name), err_msg=name)
    assert stamp_seconds(*poses[0]) > 0


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (["-p", "gap_factor:=0.5"], "gap_factor"),
        (["-p", "stale_after:=1.0"], "stale_after"),
        (["-p", "wrench.cutoff_hz:=99.0"], "cutoff_hz"),
    ],
)
def test_a_bad_ros2_parameter_stops_the_node_with_its_name(
    ros2_python, checkpoint, args: list[str], name: str
) -> None:
    cmd = [ros2_python, "-m", "phri_intent.cli", "ros2", "--model", str(checkpoint)]
    proc = subprocess.run(
        [*cmd, "--ros-args", *args], env=_env(), capture_output=True, text=True, timeout=60
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2 and name in out, out[-2000:]
    assert "Traceback" not in out


def test_a_missing_model_stops_the_node(ros2_python) -> None:
    cmd = [ros2_python, "-m", "phri_intent.cli", "ros2", "--model", "/nonexistent/model.pt"]
    proc = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=60)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2 and "parameter 'model'" in out, out[-2000:]


def test_this_python_is_not_the_ros2_one() -> None:
    # The ROS 2 wheels live in a venv of their own (their geometry_msgs would shadow ROS 1's).
    assert sys.executable != os.environ.get("PHRI_ROS2_PYTHON")


_TARE_AND_DIAGNOSTICS = r"""
import json, signal, subprocess, sys, threading, time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Empty
from std_srvs.srv import Trigger

node = subprocess.Popen(
    [sys.executable, "-m", "phri_intent.cli", "ros2", "--model", sys.argv[1],
     "--ros-args", "-p", "wrench.tare_samples:=3", "-p", "executor:=" + sys.argv[2]],
    stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
)
rclpy.init()
me = rclpy.create_node("phri_tare_check")
diags = []
me.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
client = me.create_client(Trigger, "/phri_intent/tare")
executor = SingleThreadedExecutor()
executor.add_node(me)
threading.Thread(target=executor.spin, daemon=True).start()
out = {"service": client.wait_for_service(timeout_sec=40)}
if out["service"]:
    future = client.call_async(Trigger.Request())
    deadline = time.time() + 10
    while not future.done() and time.time() < deadline:
        time.sleep(0.05)
    res = future.result()
    out["success"], out["message"] = bool(res.success), res.message
    pub = me.create_publisher(Empty, "/phri_intent/tare", 10)
    time.sleep(1.0)
    pub.publish(Empty())
    time.sleep(2.5)
if diags:
    st = diags[-1].status[0]
    out["diag"] = {"name": st.name, "values": {kv.key: kv.value for kv in st.values}}
node.send_signal(signal.SIGINT)
out["log"] = node.communicate(timeout=20)[0]
print("RESULT" + json.dumps(out))
sys.stdout.flush()
executor.shutdown()
me.destroy_node()
rclpy.try_shutdown()
"""


@pytest.mark.parametrize("executor", ["wait-set", "single-threaded"])
def test_ros2_tare_service_topic_and_diagnostics(ros2_python, checkpoint, executor) -> None:
    # wait-set: the service, the tare topic and the tick run through the loop's once-a-
    # period spin_once; single-threaded: all in rclpy's executor.
    import json

    proc = subprocess.run(
        [ros2_python, "-c", _TARE_AND_DIAGNOSTICS, str(checkpoint), executor],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    line = [x for x in proc.stdout.splitlines() if x.startswith("RESULT")]
    assert line, (proc.stdout + proc.stderr)[-3000:]
    out = json.loads(line[-1][len("RESULT") :])
    assert out["service"] and out["success"], out
    assert out["message"] == "taring over the next 3 wrench samples"
    # the service and the topic each asked for a tare
    assert out["log"].count("tare requested: bias measured over the next 3") == 2, out["log"]
    diag = out["diag"]
    assert diag["name"] == "phri_intent: intent predictor"
    for key in ("mode", "forecasts", "bad_stamp", "non_finite", "wrong_frame", "taring"):
        assert key in diag["values"], diag
    assert diag["values"]["taring"] == "True"
    assert "stopped" in out["log"], out["log"][-2000:]  # Ctrl-C ends either loop


_BAD_INPUT = r"""
import json, math, signal, subprocess, sys, threading, time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped

node = subprocess.Popen(
    [sys.executable, "-m", "phri_intent.cli", "ros2", "--model", sys.argv[1],
     "--ros-args", "-p", "input_frame:=world", "-p", "executor:=" + sys.argv[2]],
    stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
)
rclpy.init()
me = rclpy.create_node("phri_bad_input_check")
diags = []
me.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 100)
executor = SingleThreadedExecutor()
executor.add_node(me)
threading.Thread(target=executor.spin, daemon=True).start()
pubs = {
    "x": me.create_publisher(PoseStamped, "/current_pose", 10),
    "xd": me.create_publisher(TwistStamped, "/current_velocity", 10),
    "u_h": me.create_publisher(WrenchStamped, "/human_wrench", 10),
    "x_ref_r": me.create_publisher(PoseStamped, "/robot_ref_pos", 10),
}
deadline = time.time() + 40
while any(p.get_subscription_count() == 0 for p in pubs.values()) and time.time() < deadline:
    time.sleep(0.1)
time.sleep(1.0)
T = {"x": PoseStamped, "xd": TwistStamped, "u_h": WrenchStamped, "x_ref_r": PoseStamped}

def send(ch, t, frame="world", value=0.1):
    m = T[ch]()
    m.header.stamp = Time(sec=100 + int(math.floor(t)), nanosec=int(round((t % 1) * 1e9)))
    m.header.frame_id = frame
    if ch == "u_h":
        m.wrench.force.x = value
    elif ch == "xd":
        m.twist.linear.x = value
    else:
        m.pose.position.x = value
        m.pose.orientation.w = 1.0
    pubs[ch].publish(m)
    time.sleep(0.004)

for i in range(40):
    t = 0.008 * i
    if i == 20:
        send("x", -5.0)  # a stamp far back: held, then dropped when the stream goes on
    if i == 25:
        send("x", t, frame="tool0")  # the wrong frame: dropped
    send("x", t) if i != 25 else None
    send("xd", t)
    send("u_h", t, value=float("nan") if i == 30 else 0.1)  # NaN: dropped
    send("x_ref_r", t)
time.sleep(2.5)
out = {"diags": [{kv.key: kv.value for kv in d.status[0].values} for d in diags if d.status]}
node.send_signal(signal.SIGINT)
out["log"] = node.communicate(timeout=20)[0]
print("RESULT" + json.dumps(out))
sys.stdout.flush()
executor.shutdown()
me.destroy_node()
rclpy.try_shutdown()
"""


@pytest.mark.parametrize("executor", ["wait-set", "single-threaded"])
def test_ros2_nan_backwards_and_wrong_frame_are_dropped_and_counted_on_diagnostics(
    ros2_python, checkpoint, executor
) -> None:
    import json

    proc = subprocess.run(
        [ros2_python, "-c", _BAD_INPUT, str(checkpoint), executor],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    line = [x for x in proc.stdout.splitlines() if x.startswith("RESULT")]
    assert line, (proc.stdout + proc.stderr)[-3000:]
    out = json.loads(line[-1][len("RESULT") :])
    assert out["diags"], out["log"][-2000:]
    last = out["diags"][-1]
    assert int(last["wrong_frame"]) == 1, last
    assert int(last["non_finite"]) == 1, last
    assert int(last["bad_stamp"]) == 1, last
    assert int(last["forecasts"]) >= 35, last  # the stream went on around the faults
    log = out["log"]
    assert "expected input_frame 'world': dropped" in log
    assert "non-finite value" in log and "out of sequence" in log
