"""The ROS 2 node's ROS-free parts: CDR output, parameters, the missing-rclpy error."""

from __future__ import annotations

from types import SimpleNamespace as NS

import numpy as np
import pytest

from phri_intent.runtime import ros2_cdr as cdr
from phri_intent.runtime.ros2 import config_from_node, nest_parameters


def _typestore():
    pytest.importorskip("rosbags")
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


@pytest.mark.parametrize("frame", ["", "base_link", "abc"])
def test_pose_array_cdr_equals_rosbags_serializer(frame: str) -> None:
    ts = _typestore()
    T = ts.types
    rng = np.random.default_rng(0)
    pos, quat = rng.normal(size=(50, 3)), rng.normal(size=(50, 4))
    stamp = (1_668_680_001, 123_456_789)
    msg = T["geometry_msgs/msg/PoseArray"](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=stamp[0], nanosec=stamp[1]), frame_id=frame
        ),
        poses=[
            T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
            )
            for p, q in zip(pos, quat, strict=True)
        ],
    )
    data = cdr.pose_array(stamp, frame, pos, quat)
    assert data == bytes(ts.serialize_cdr(msg, "geometry_msgs/msg/PoseArray"))
    got_stamp, got_frame, poses = cdr.read_pose_array(data)
    assert got_stamp == stamp and got_frame == frame
    np.testing.assert_array_equal(poses, np.concatenate([pos, quat], axis=1))
    with pytest.raises(ValueError, match="needs"):
        cdr.read_pose_array(data[:-8])


@pytest.mark.parametrize("frame", ["", "tool0x"])
def test_pose_stamped_cdr_equals_rosbags_serializer(frame: str) -> None:
    ts = _typestore()
    pos, quat = np.array([0.1, -0.5, 0.07]), np.array([1.0, 0.0, 0.0, 0.0])
    data = cdr.pose_stamped((5, 7), frame, pos, quat)
    back = ts.deserialize_cdr(data, "geometry_msgs/msg/PoseStamped")
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (5, 7)
    assert back.header.frame_id == frame
    p, q = back.pose.position, back.pose.orientation
    assert [p.x, p.y, p.z, q.x, q.y, q.z, q.w] == [*pos, *quat]
    assert data == bytes(ts.serialize_cdr(back, "geometry_msgs/msg/PoseStamped"))


@pytest.mark.parametrize("frame", ["", "ft", "base_link", "sensor_frame_x"])
@pytest.mark.parametrize("type_name", ["PoseStamped", "TwistStamped", "WrenchStamped"])
def test_read_stamped_reads_what_rosbags_serializes(type_name: str, frame: str) -> None:
    ts = _typestore()
    T = ts.types
    v = np.random.default_rng(len(frame)).normal(size=7)
    header = T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=1_668_680_001, nanosec=999_999_999),
        frame_id=frame,
    )
    vec = T["geometry_msgs/msg/Vector3"]
    if type_name == "PoseStamped":
        body = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=v[0], y=v[1], z=v[2]),
            orientation=T["geometry_msgs/msg/Quaternion"](x=v[3], y=v[4], z=v[5], w=v[6]),
        )
        names = ["pose.position.x", "pose.position.y", "pose.position.z", "pose.orientation.x",
                 "pose.orientation.y", "pose.orientation.z", "pose.orientation.w"]  # fmt: skip
        msg = T["geometry_msgs/msg/PoseStamped"](header=header, pose=body)
    elif type_name == "TwistStamped":
        body = T["geometry_msgs/msg/Twist"](linear=vec(*v[:3]), angular=vec(*v[3:6]))
        names = [f"twist.{p}.{a}" for p in ("linear", "angular") for a in "xyz"]
        msg = T["geometry_msgs/msg/TwistStamped"](header=header, twist=body)
    else:
        body = T["geometry_msgs/msg/Wrench"](force=vec(*v[:3]), torque=vec(*v[3:6]))
        names = [f"wrench.{p}.{a}" for p in ("force", "torque") for a in "xyz"]
        msg = T["geometry_msgs/msg/WrenchStamped"](header=header, wrench=body)
    data = bytes(ts.serialize_cdr(msg, f"geometry_msgs/msg/{type_name}"))
    got = cdr.read_stamped(data, type_name)
    assert (got.header.stamp.sec, got.header.stamp.nanosec) == (1_668_680_001, 999_999_999)
    assert got.header.frame_id == frame
    for name, want in zip(names, v, strict=False):
        obj = got
        for part in name.split("."):
            obj = getattr(obj, part)
        assert obj == want, name
    with pytest.raises(ValueError, match="needs"):
        cdr.read_stamped(data[:-1], type_name)
    with pytest.raises(ValueError, match="little-endian"):
        cdr.read_stamped(b"\x00\x00" + data[2:], type_name)
    with pytest.raises(ValueError, match="expected one of"):
        cdr.read_stamped(data, "PoseArray")


def _node(**params) -> NS:
    values = {"use_sim_time": False, "qos_overrides./x.depth": 3, **params}
    return NS(get_parameters_by_prefix=lambda _p: {k: NS(value=v) for k, v in values.items()})


def test_ros2_parameters_build_the_node_config(tmp_path) -> None:
    assert nest_parameters({"a": 1, "wrench.cutoff_hz": 5.0, "wrench.frame_id": "t"}) == {
        "a": 1,
        "wrench": {"cutoff_hz": 5.0, "frame_id": "t"},
    }
    cfg = config_from_node(
        _node(model="m.pt", stale_after_s=1, alpha="", input_depth=3, **{"wrench.cutoff_hz": 10.0})
    )
    assert cfg.stale_after_s == 1 and cfg.alpha is None and cfg.input_depth == 3
    assert cfg.wrench.cutoff_hz == 10.0
    toml = tmp_path / "node.toml"
    toml.write_text('[ros]\nmodel = "a.pt"\nalpha = 0.5\n[ros.wrench]\ndeadband_n = 0.2\n')
    cfg = config_from_node(_node(config=str(toml), **{"wrench.cutoff_hz": 10.0}), {"alpha": 0.7})
    assert cfg.model == "a.pt" and cfg.alpha == 0.7
    assert cfg.wrench.deadband_n == 0.2 and cfg.wrench.cutoff_hz == 10.0


@pytest.mark.parametrize(
    ("params", "name"),
    [
        ({"model": "m.pt", "gap_factor": 0.5}, "gap_factor"),
        ({"model": "m.pt", "stale_after": 1.0}, "stale_after"),
        ({"model": "m.pt", "input_depth": 0}, "input_depth"),
        ({"model": "m.pt", "executor": "events"}, "executor"),
        ({"model": "m.pt", "wrench.cutoff_hz": 99.0}, "cutoff_hz"),
        ({"model": "m.pt", "alpha": 1, "alpha.x": 2}, "alpha"),
        ({"backend": "onnx"}, "model"),
    ],
)
def test_a_bad_ros2_parameter_is_named(params: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        config_from_node(_node(**params))


def test_without_rclpy_the_command_names_the_package(capsys) -> None:
    import importlib.util

    if importlib.util.find_spec("rclpy") is not None:
        pytest.skip("rclpy is importable here")
    from phri_intent.cli import main

    assert main(["ros2", "--model", "m.pt", "--ros-args", "-p", "alpha:=0.5"]) == 2
    err = capsys.readouterr().err
    assert "rclpy" in err and "pip install ros-rclpy" in err and "/opt/ros" in err
    assert main(["--help"]) == 0  # the rest of the CLI is untouched
    assert "ros2" in capsys.readouterr().out


def test_the_shipped_ros2_parameters_file_is_a_valid_node_config() -> None:
    from pathlib import Path

    import yaml

    import phri_intent

    ros = Path(phri_intent.__file__).parent / "ros"
    doc = yaml.safe_load((ros / "phri_intent_ros2.yaml").read_text())
    params = doc["phri_intent"]["ros__parameters"]

    def flat(d: dict, prefix: str = "") -> dict:  # as rclpy declares a YAML's nested maps
        out: dict = {}
        for k, v in d.items():
            out.update(flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v})
        return out

    cfg = config_from_node(_node(**flat(params)), {"model": "m.pt"})
    assert cfg.backend == "onnx" and cfg.alpha is None and cfg.wrench.cutoff_hz is None
    assert cfg.input_depth == 1 and cfg.stale_after_s == 0.05 and cfg.executor == "wait-set"
    compile((ros / "phri_intent_ros2.launch.py").read_text(), "launch.py", "exec")


def test_core_step_times_cover_every_model_step(tmp_path, small_lstm) -> None:
    import os
    from pathlib import Path

    from phri_intent.experiment.protocols.ros2_latency import core_step_times
    from phri_intent.predict.checkpoint import save_checkpoint

    trial = Path(os.environ.get("PHRI_SHARED_DATA", "/work/shared/data")) / "real/davide/trial_2"
    if not trial.is_dir():
        pytest.skip(f"shared recording {trial} not found")
    ckpt = save_checkpoint(tmp_path / "m.pt", small_lstm)
    ms = core_step_times(trial, ckpt, backend="torch")
    k = small_lstm.layout.window
    assert ms.shape == (1983 - (k - 1),) and np.all(ms > 0) and np.all(np.isfinite(ms))


def test_ros2_view_without_rclpy_records_nothing(tmp_path, capsys) -> None:
    import importlib.util

    if importlib.util.find_spec("rclpy") is not None:
        pytest.skip("rclpy is importable here")
    from phri_intent.cli import main

    rrd = tmp_path / "run.rrd"
    assert main(["ros2", "--model", "m.pt", "--view", str(rrd)]) == 2
    assert "rclpy" in capsys.readouterr().err
    assert not rrd.exists() and list(tmp_path.iterdir()) == []


def test_the_wait_loop_reads_raw_inputs_in_stamp_order_and_counts_unreadable_ones() -> None:
    # Ros2Node.on_raw without rclpy: decoded messages go to the core by stamp (pose first
    # on a tie), whatever order the wait set gave them; bytes that do not decode are
    # counted as bad messages, never raised.
    from phri_intent.runtime.ros2 import Ros2Node

    seen: list[tuple[str, tuple[int, int]]] = []
    rejected: list[tuple[str, str]] = []
    core = NS(
        on_message=lambda c, m, now: (
            seen.append((c, (m.header.stamp.sec, m.header.stamp.nanosec))) or []
        ),
        reject=lambda c, why: rejected.append((c, why)),
    )
    published: list[list] = []
    fake = NS(channels=["x", "xd", "u_h", "x_ref_r"], core=core, _publish=published.append)
    q = np.array([0.0, 0.0, 0.0, 1.0])
    pose = cdr.pose_stamped((3, 8_000_000), "world", np.zeros(3), q)
    earlier = cdr.pose_stamped((3, 0), "world", np.zeros(3), q)
    twist = pose[:-8]  # a PoseStamped's bytes less 8 are a TwistStamped's size
    msgs = [(3, pose), (0, pose), (3, earlier), (1, twist), (2, b"\x00")]
    assert Ros2Node.on_raw(fake, msgs) is False  # the core made no forecast
    assert seen == [("x_ref_r", (3, 0)), ("x", (3, 8_000_000)), ("xd", (3, 8_000_000)),
                    ("x_ref_r", (3, 8_000_000))]  # fmt: skip
    assert [c for c, _ in rejected] == ["u_h"] and "CDR" in rejected[0][1]
    assert published == [[]]
