"""ROS 1 and ROS 2 bags: written here with rosbags' writers, read back as episodes."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from synth_logs import MakeTrial

from phri_intent.data.bags import BagSupportError, is_bag, read_bag
from phri_intent.data.csv_logs import read_trial
from phri_intent.data.io import load_episodes
from phri_intent.data.logs import LogFormatError
from phri_intent.data.mapping import TopicMapping

torch.set_num_threads(1)
rosbags = pytest.importorskip("rosbags", reason="the optional 'rosbags' package is not installed")

from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin  # noqa: E402
from rosbags.rosbag2 import Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

TOPICS = {
    "/current_pose": "geometry_msgs/msg/PoseStamped",
    "/current_velocity": "geometry_msgs/msg/TwistStamped",
    "/human_wrench": "geometry_msgs/msg/WrenchStamped",
    "/robot_ref_pos": "geometry_msgs/msg/PoseStamped",
}
N = 40
DT = 0.008
T0 = 1_700_000_000.0


def value(topic: str, t):
    """A known linear signal per topic (so interpolation is exact)."""
    a = {
        "/current_pose": 0.1,
        "/current_velocity": 0.02,
        "/human_wrench": 5.0,
        "/robot_ref_pos": 0.3,
    }
    return a[topic] + 2.0 * t, -a[topic] - 0.5 * t


def make_message(ts, msgtype: str, t_abs: float, seq: int, vx: float, vy: float, ros1: bool):
    T = ts.types
    sec = int(t_abs)
    stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t_abs - sec) * 1e9)))
    header_cls = T["std_msgs/msg/Header"]
    header = (
        header_cls(seq=seq, stamp=stamp, frame_id="base")
        if ros1
        else header_cls(stamp=stamp, frame_id="base")
    )
    vec = T["geometry_msgs/msg/Vector3"]
    if msgtype.endswith("PoseStamped"):
        pose = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=vx, y=vy, z=0.05),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        )
        return T[msgtype](header=header, pose=pose)
    if msgtype.endswith("TwistStamped"):
        tw = T["geometry_msgs/msg/Twist"](
            linear=vec(x=vx, y=vy, z=0.0), angular=vec(x=0.0, y=0.0, z=0.0)
        )
        return T[msgtype](header=header, twist=tw)
    wr = T["geometry_msgs/msg/Wrench"](
        force=vec(x=vx, y=vy, z=0.0), torque=vec(x=0.0, y=0.0, z=0.0)
    )
    return T[msgtype](header=header, wrench=wr)


def write_bag(
    path: Path, kind: str, *, topics: dict[str, str] = TOPICS, lag: float = 0.003
) -> Path:
    """Write a bag: the wrench loses message 10 and its header stamps are 2 ms later;
    every message is received ``lag`` s after its stamp."""
    ros1 = kind == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    path.parent.mkdir(parents=True, exist_ok=True)
    if ros1:
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    serialize = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    with writer:
        conns = {tp: writer.add_connection(tp, mt, typestore=ts) for tp, mt in topics.items()}
        for i in range(N):
            for topic, conn in conns.items():
                if topic == "/human_wrench" and i == 10:
                    continue
                t_rel = i * DT + (0.002 if topic == "/human_wrench" else 0.0)
                msg = make_message(ts, conn.msgtype, T0 + t_rel, i, *value(topic, t_rel), ros1)
                stamp_ns = int(round((T0 + t_rel + lag) * 1e9))
                writer.write(conn, stamp_ns, serialize(msg, conn.msgtype))
    return path


@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap"])
def test_bag_round_trip(tmp_path: Path, kind: str) -> None:
    name = "trial_7.bag" if kind == "ros1" else "trial_7"
    path = write_bag(tmp_path / "carol" / name, kind)
    assert is_bag(path)
    ep, rep = read_bag(path)
    assert len(ep) == N and ep.dof == 2
    np.testing.assert_allclose(ep.t, np.arange(N) * DT, atol=1e-6)
    t = np.arange(N) * DT
    for field, topic in (
        ("x", "/current_pose"),
        ("xd", "/current_velocity"),
        ("x_ref_r", "/robot_ref_pos"),
    ):
        want = np.stack(value(topic, t), axis=1)
        np.testing.assert_allclose(getattr(ep, field), want, atol=1e-6, err_msg=field)
    # The wrench is stamped 2 ms late and lost message 10: interpolated onto the pose times,
    # and held at its first value before it starts.
    tw = np.clip(t, 0.002, None)
    np.testing.assert_allclose(ep.u_h, np.stack(value("/human_wrench", tw), axis=1), atol=1e-6)
    by_field = {a.field: a for a in rep.topics}
    assert by_field["u_h"].n_samples == N - 1 and by_field["u_h"].n_outside == 1
    # pose t = 80 ms is 6 ms from the nearest wrench stamps (74 and 90 ms; 82 ms was lost)
    assert by_field["u_h"].max_offset_s == pytest.approx(0.006, abs=1e-6)
    assert rep.t0_abs_s == pytest.approx(T0, abs=1e-6)
    assert np.all(np.isnan(ep.u_r)) and np.all(np.isnan(ep.x_ref_h))
    assert ep.meta.episode_id == "carol/trial_7"
    assert ep.meta.subject == "carol" and ep.meta.source == "bag"
    # Receive times are all shifted by the same lag: same episode.
    ep_r, _ = read_bag(path, TopicMapping(time_source="receive"))
    np.testing.assert_allclose(ep_r.u_h, ep.u_h, atol=1e-6)
    assert load_episodes(tmp_path)[0].meta.episode_id == "carol/trial_7"


def test_bag_and_csv_give_the_same_episode(tmp_path: Path, make_trial: MakeTrial) -> None:
    """The same signals through both readers (header stamps) align to the same arrays."""
    path = write_bag(tmp_path / "bag" / "s.bag", "ros1")
    ep_bag, _ = read_bag(path)
    folder = tmp_path / "csv" / "s"
    import pandas as pd
    from rosbags.highlevel import AnyReader

    fields = {
        "/current_pose": ("current_pose.csv", "pose.position"),
        "/current_velocity": ("current_velocity.csv", "twist.linear"),
        "/human_wrench": ("human_wrench.csv", "wrench.force"),
        "/robot_ref_pos": ("robot_ref_pos.csv", "pose.position"),
    }
    rows: dict[str, list[dict]] = {t: [] for t in fields}
    with AnyReader([path]) as reader:
        for conn, ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            obj = msg
            for part in fields[conn.topic][1].split("."):
                obj = getattr(obj, part)
            rows[conn.topic].append(
                {
                    "Time": ns * 1e-9,
                    "header.seq": msg.header.seq,
                    "header.stamp.secs": msg.header.stamp.sec,
                    "header.stamp.nsecs": msg.header.stamp.nanosec,
                    f"{fields[conn.topic][1]}.x": obj.x,
                    f"{fields[conn.topic][1]}.y": obj.y,
                }
            )
    folder.mkdir(parents=True)
    for topic, (file, _) in fields.items():
        pd.DataFrame(rows[topic]).to_csv(folder / file, index=False, float_format="%.17g")
    ep_csv, _ = read_trial(folder)
    for f in ("t", "x", "xd", "u_h", "x_ref_r"):
        np.testing.assert_allclose(getattr(ep_csv, f), getattr(ep_bag, f), rtol=0, atol=1e-12)


def test_missing_topic_names_bag_topic_and_lists_topics(tmp_path: Path) -> None:
    topics = {k: v for k, v in TOPICS.items() if k != "/robot_ref_pos"}
    path = write_bag(tmp_path / "s" / "t.bag", "ros1", topics=topics)
    with pytest.raises(LogFormatError) as e:
        read_bag(path)
    msg = str(e.value)
    assert str(path) in msg and "'/robot_ref_pos'" in msg
    assert "/human_wrench (geometry_msgs/msg/WrenchStamped)" in msg


def test_missing_field_is_named(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "s" / "t.bag", "ros1")
    from phri_intent.data.mapping import ChannelSpec

    mapping = TopicMapping(
        u_h=ChannelSpec("/human_wrench", "w.csv", ("wrench.force.x", "wrench.forc.y"))
    )
    with pytest.raises(LogFormatError, match=r"'/human_wrench'.*no field 'wrench\.forc\.y'"):
        read_bag(path, mapping)


def test_clear_error_without_rosbags(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = write_bag(tmp_path / "s" / "t.bag", "ros1")
    monkeypatch.setitem(sys.modules, "rosbags", None)
    with pytest.raises(BagSupportError, match=r"pip install 'phri-intent\[bags\]'"):
        read_bag(path)
