"""A recorded trial replayed into the ROS 2 node, and a ROS 2 bag of what went over the wire.

The counterpart of the ROS 1 replay helpers in :mod:`phri_intent.runtime.ros`, for rclpy:
:func:`replay_message` builds the message of one recorded CSV row, :func:`publish_trial`
publishes a trial paced by its own header stamps, and :class:`BagRecorder` subscribes to
the input topics and writes every message it receives, serialized as it came (CDR), into
a ROS 2 bag with ``rosbags`` (the optional ``phri-intent[bags]``), which
:func:`phri_intent.data.bags.read_bag` reads back.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from phri_intent.runtime.ros2 import TYPES, Ros2
from phri_intent.runtime.ros_replay import (
    ReplayMessage,
    publish_at_stamps,
    set_field,
    wait_for_subscribers,
)


def replay_message(ros: Ros2, m: ReplayMessage) -> Any:
    """The rclpy message of one recorded CSV row (every field the row has)."""
    msg = getattr(ros.geo, TYPES[m.channel])()
    msg.header.stamp = ros.time.Time(sec=m.stamp[0], nanosec=m.stamp[1])
    msg.header.frame_id = m.frame_id
    for name, value in m.fields.items():
        set_field(msg, name, float(value))
    return msg


def replay_qos(ros: Ros2) -> Any:
    """QoS of the replay's publishers: reliable, deep enough for no loss at the sender."""
    q = ros.qos
    return q.QoSProfile(
        history=q.HistoryPolicy.KEEP_LAST, depth=100, reliability=q.ReliabilityPolicy.RELIABLE
    )


def publish_trial(
    ros: Ros2,
    node: Any,
    messages: Sequence[ReplayMessage],
    topics: Mapping[str, str],
    *,
    rate_scale: float = 1.0,
    min_subscribers: int = 1,
    settle_s: float = 1.0,
    on_publish: Callable[[ReplayMessage, float], None] | None = None,
    idle: Callable[[float], None] | None = None,
) -> int:
    """Publish a recorded trial paced by its own header stamps (125 Hz for the logs).

    Args:
        ros: The ROS 2 modules.
        node: An rclpy node; its executor spins in another thread (the caller's).
        messages: From :func:`~phri_intent.runtime.ros_replay.trial_messages`.
        topics: Topic per channel (``x``, ``xd``, ``u_h``, ``x_ref_r``).
        rate_scale: 1: real time; 2: twice as fast.
        min_subscribers: Subscriptions to wait for on every topic (the node, a recorder).
        settle_s: Wait after they are matched, before the first message (s).
        on_publish: Called with each message and its publish time (``time.perf_counter``).
        idle: Called instead of sleeping between messages (see
            :func:`~phri_intent.runtime.ros_replay.publish_at_stamps`).

    Returns:
        Messages published.

    Raises:
        TimeoutError: Fewer than ``min_subscribers`` matched within 30 s.
    """
    qos = replay_qos(ros)
    pubs = {c: node.create_publisher(getattr(ros.geo, TYPES[c]), topics[c], qos) for c in TYPES}
    wait_for_subscribers(
        pubs, lambda p: p.get_subscription_count(), min_subscribers, "subscription", topics
    )
    time.sleep(settle_s)  # let discovery finish on both sides before the first message
    sent = publish_at_stamps(
        [(m, replay_message(ros, m)) for m in messages],
        lambda channel, msg: pubs[channel].publish(msg),
        rate_scale=rate_scale,
        on_publish=on_publish,
        idle=idle,
    )
    for p in pubs.values():
        node.destroy_publisher(p)
    return sent


class BagRecorder:
    """Records the input topics, as received, into a ROS 2 bag (sqlite3 or mcap).

    Args:
        ros: The ROS 2 modules.
        node: The rclpy node to subscribe with (its executor spins elsewhere).
        path: The bag folder to create (must not exist).
        topics: Topic per channel.
        storage: ``sqlite3`` or ``mcap``.
    """

    def __init__(
        self,
        ros: Ros2,
        node: Any,
        path: str | Path,
        topics: Mapping[str, str],
        *,
        storage: str = "sqlite3",
    ) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage]
        self.path = Path(path)
        self._writer: Any = Writer(self.path, version=9, storage_plugin=plugin)
        self._writer.open()
        store = get_typestore(Stores.ROS2_HUMBLE)
        self._lock = threading.Lock()
        self._received: list[tuple[Any, int, bytes]] = []
        q = ros.qos
        qos = q.QoSProfile(
            history=q.HistoryPolicy.KEEP_LAST, depth=1000, reliability=q.ReliabilityPolicy.RELIABLE
        )
        self._subs = []
        for c, topic in topics.items():
            conn = self._writer.add_connection(
                topic, f"geometry_msgs/msg/{TYPES[c]}", typestore=store
            )
            self._subs.append(
                node.create_subscription(
                    getattr(ros.geo, TYPES[c]),
                    topic,
                    lambda data, conn=conn: self._write(conn, data),
                    qos,
                    raw=True,
                )
            )
        self._node = node

    def _write(self, conn: Any, data: bytes) -> None:
        # Kept in memory and written at close(), in the caller's thread: the executor's
        # thread may not use the sqlite3 connection, and a callback must stay short.
        with self._lock:
            self._received.append((conn, time.time_ns(), bytes(data)))

    @property
    def count(self) -> int:
        """Messages received so far."""
        with self._lock:
            return len(self._received)

    def close(self) -> Path:
        """Stop recording, write the bag and close it; returns its folder."""
        for s in self._subs:
            self._node.destroy_subscription(s)
        self._subs = []
        with self._lock:
            received, self._received = self._received, []
        if self._writer is not None:
            for conn, stamp_ns, data in received:
                self._writer.write(conn, stamp_ns, data)
            self._writer.close()
            self._writer = None
        return self.path


__all__ = ["BagRecorder", "publish_trial", "replay_message", "replay_qos"]
