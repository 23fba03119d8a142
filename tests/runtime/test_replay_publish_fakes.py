"""Both nodes' ``publish_trial`` and their shared ROS-free helpers, over fake client APIs.

The real replays need rospy / rclpy (``test_ros_replay.py``, ``test_ros2.py``); these fakes
stand in for the few calls the replay makes, so that the wait, the message building and the
pacing run without ROS.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest

from phri_intent.runtime import ros, ros2_replay
from phri_intent.runtime.ros_replay import ReplayMessage, set_field, wait_for_subscribers

CHANNELS = ("x", "xd", "u_h", "x_ref_r")
TOPICS = {c: f"/{c}" for c in CHANNELS}


class _Msg:
    """A message whose sub-messages appear when first read."""

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        child = _Msg()
        setattr(self, name, child)
        return child


class _Pub:
    def __init__(self, topic: str, subscribers: int) -> None:
        self.topic, self.subscribers = topic, subscribers
        self.sent: list[Any] = []

    def publish(self, msg: Any) -> None:
        self.sent.append(msg)


def _geo() -> SimpleNamespace:
    return SimpleNamespace(PoseStamped=_Msg, TwistStamped=_Msg, WrenchStamped=_Msg)


def _messages() -> list[ReplayMessage]:
    return [
        ReplayMessage(c, (10, 8_000_000 * i), 10 + 0.008 * i, "world", {"a.b.c": float(i)})
        for i in range(3)
        for c in CHANNELS
    ]


def test_set_field_sets_a_nested_field() -> None:
    msg = _Msg()
    set_field(msg, "pose.position.x", 1.5)
    assert msg.pose.position.x == 1.5


def test_wait_for_subscribers_names_what_it_counts(monkeypatch: pytest.MonkeyPatch) -> None:
    clock = iter(range(0, 1000, 20))
    monkeypatch.setattr("phri_intent.runtime.ros_replay.time.monotonic", lambda: next(clock))
    monkeypatch.setattr("phri_intent.runtime.ros_replay.time.sleep", lambda s: None)
    pubs = {"x": _Pub("/x", 0)}
    with pytest.raises(TimeoutError, match=r"fewer than 1 subscription\(s\) on \['/x'\]"):
        wait_for_subscribers(pubs, lambda p: p.subscribers, 1, "subscription", {"x": "/x"})
    wait_for_subscribers({"x": _Pub("/x", 2)}, lambda p: p.subscribers, 2, "x", {"x": "/x"})


def test_ros1_publish_trial_sends_every_message_built() -> None:
    pubs: dict[str, _Pub] = {}

    def publisher(topic: str, _type: Any, **_kw: Any) -> _Pub:
        p = pubs[topic] = _Pub(topic, 1)
        p.get_num_connections = lambda: p.subscribers  # type: ignore[attr-defined]
        return p

    rospy = SimpleNamespace(Publisher=publisher, Time=lambda s, ns: (s, ns))
    fake = SimpleNamespace(rospy=rospy, geo=_geo())
    msgs = _messages()
    n = ros.publish_trial(fake, msgs, TOPICS, rate_scale=50.0, settle_s=0.0)  # type: ignore[arg-type]
    assert n == len(msgs) == sum(len(p.sent) for p in pubs.values())
    sent = pubs["/u_h"].sent
    assert [m.header.stamp for m in sent] == [(10, 0), (10, 8_000_000), (10, 16_000_000)]
    assert [m.a.b.c for m in sent] == [0.0, 1.0, 2.0]
    assert sent[0].header.frame_id == "world"


def test_ros2_publish_trial_sends_every_message_and_destroys_its_publishers() -> None:
    pubs: dict[str, _Pub] = {}
    destroyed: list[_Pub] = []

    def create_publisher(_type: Any, topic: str, _qos: Any) -> _Pub:
        p = pubs[topic] = _Pub(topic, 1)
        p.get_subscription_count = lambda: p.subscribers  # type: ignore[attr-defined]
        return p

    node = SimpleNamespace(create_publisher=create_publisher, destroy_publisher=destroyed.append)
    qos = SimpleNamespace(
        QoSProfile=lambda **kw: kw,
        HistoryPolicy=SimpleNamespace(KEEP_LAST=1),
        ReliabilityPolicy=SimpleNamespace(RELIABLE=1),
    )
    time_mod = SimpleNamespace(Time=lambda sec, nanosec: (sec, nanosec))
    fake = SimpleNamespace(geo=_geo(), qos=qos, time=time_mod)
    msgs = _messages()
    n = ros2_replay.publish_trial(fake, node, msgs, TOPICS, rate_scale=50.0, settle_s=0.0)  # type: ignore[arg-type]
    assert n == len(msgs) == sum(len(p.sent) for p in pubs.values())
    assert sorted(p.topic for p in destroyed) == sorted(TOPICS.values())
    assert [m.header.stamp for m in pubs["/x"].sent] == [(10, 0), (10, 8_000_000), (10, 16_000_000)]
    assert [m.a.b.c for m in pubs["/x"].sent] == [0.0, 1.0, 2.0]
