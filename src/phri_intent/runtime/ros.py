"""The ROS 1 node ``phri-intent ros``: the authors' topics in, the forecast out (rospy).

A thin adapter over :mod:`phri_intent.runtime.ros_core`, which does the conversion,
the scheduling (one forecast per control period) and the watchdog. ``rospy`` and the
message packages are imported only here, inside functions, so the package works
without ROS. On Debian they come from ``apt-get install python3-rospy
python3-geometry-msgs python3-std-msgs python3-rosbag`` for the system Python;
``.ci/ros.sh`` makes a virtual environment see them (a ``.pth`` file naming
``/usr/lib/python3/dist-packages``, appended after the venv's own packages).

Topics (each remappable with ROS' ``name:=new`` or the ``mapping`` / ``*_topic``
parameters):

* in: ``/current_pose`` (PoseStamped), ``/current_velocity`` (TwistStamped),
  ``/human_wrench`` (WrenchStamped), ``/robot_ref_pos`` (PoseStamped);
  ``~tare`` (std_msgs/Empty) and the service ``~tare`` (std_srvs/Trigger) re-tare the
  wrench;
* out: ``/human_target`` (PoseArray, the horizon, stamped with the pose's stamp),
  ``/human_target_point`` (PoseStamped, the CGT point), ``/alpha`` (Float32, when the
  ``alpha`` parameter is set), ``/diagnostics`` (DiagnosticArray: mode, counters,
  events; once a second and on every event).

Parameters (private, ``~name``): every field of
:class:`~phri_intent.runtime.ros_core.NodeConfig`, plus ``~config``: a TOML file
whose ``[ros]`` table gives defaults (ROS parameters override it). A bad parameter
stops the node at start with an error naming it.

Exposure: the node binds its XML-RPC and TCPROS servers to loopback unless told otherwise.
With neither ``ROS_IP`` nor ``ROS_HOSTNAME`` set, :func:`run` sets ``ROS_IP=127.0.0.1``
before ``rospy.init_node`` (:func:`loopback_by_default`), so rospy binds 127.0.0.1 instead
of every interface. To reach the node from other machines, set ``ROS_IP`` (or
``ROS_HOSTNAME``) to this machine's address on the robot's network, e.g.
``ROS_IP=192.168.1.10 phri-intent ros ...``; ROS 1 has no authentication, so do it on a
trusted network only.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable, MutableMapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from phri_intent.runtime.ros_config import NodeConfig, config_from_parameters
from phri_intent.runtime.ros_core import NodeCore, build_core
from phri_intent.runtime.ros_output import NodeOutput, output_poses
from phri_intent.runtime.ros_replay import (
    ReplayMessage,
    publish_at_stamps,
    set_field,
    wait_for_subscribers,
)
from phri_intent.runtime.view import ForecastView


class RosUnavailableError(ImportError):
    """rospy or the message packages cannot be imported."""


@dataclass(frozen=True)
class _Ros:
    rospy: Any
    geo: Any  # geometry_msgs.msg
    std: Any  # std_msgs.msg
    diag: Any | None  # diagnostic_msgs.msg
    srv: Any | None  # std_srvs.srv


def import_ros() -> _Ros:
    """Import rospy and the message modules (lazily: only the node needs them).

    Raises:
        RosUnavailableError: With how to install them.
    """
    try:
        import geometry_msgs.msg as geo
        import rospy
        import std_msgs.msg as std
    except ImportError as e:
        raise RosUnavailableError(
            f"ROS 1 is not importable ({e}): install Debian's python3-rospy "
            "python3-geometry-msgs python3-std-msgs and make this Python see "
            "/usr/lib/python3/dist-packages (run .ci/ros.sh, or set "
            "PYTHONPATH=/usr/lib/python3/dist-packages)"
        ) from e
    try:
        import diagnostic_msgs.msg as diag
    except ImportError:
        diag = None
    try:
        import std_srvs.srv as srv
    except ImportError:
        srv = None
    return _Ros(rospy, geo, std, diag, srv)


_TYPES = {
    "x": "PoseStamped",
    "xd": "TwistStamped",
    "u_h": "WrenchStamped",
    "x_ref_r": "PoseStamped",
}


def config_from_params(ros: _Ros, overrides: dict[str, Any] | None = None) -> NodeConfig:
    """The node's config: TOML ``~config`` < private ROS parameters < ``overrides``.

    Raises:
        ValueError: A bad or unknown parameter, named in the message.
    """
    return config_from_parameters(dict(ros.rospy.get_param("~", {}) or {}), overrides)


class RosNode:
    """Subscribes, runs the :class:`NodeCore` under one lock, publishes.

    Args:
        core: The ROS-free core.
        ros: The imported ROS modules (:func:`import_ros`); ``rospy.init_node`` done.
    """

    def __init__(self, core: NodeCore, ros: _Ros) -> None:
        self.core = core
        self.ros = ros
        self.config = core.config
        self._lock = threading.Lock()
        rospy, geo, std = ros.rospy, ros.geo, ros.std
        self.pub_target = rospy.Publisher(
            self.config.target_topic, geo.PoseArray, queue_size=10, tcp_nodelay=True
        )
        self.pub_point = rospy.Publisher(
            self.config.point_topic, geo.PoseStamped, queue_size=10, tcp_nodelay=True
        )
        self.pub_alpha = (
            rospy.Publisher(self.config.alpha_topic, std.Float32, queue_size=10)
            if self.config.alpha is not None
            else None
        )
        self.pub_diag = (
            rospy.Publisher(self.config.diagnostics_topic, ros.diag.DiagnosticArray, queue_size=10)
            if ros.diag is not None
            else rospy.Publisher(self.config.diagnostics_topic + "_text", std.String, queue_size=10)
        )
        self.subs = [
            rospy.Subscriber(
                core.topic(channel),
                getattr(geo, _TYPES[channel]),
                self._callback,
                callback_args=channel,
                queue_size=200,
                tcp_nodelay=True,
            )
            for channel in _TYPES
        ]
        self.subs.append(rospy.Subscriber("~tare", std.Empty, lambda _m: self._tare()))
        if ros.srv is not None:
            self.tare_srv = rospy.Service("~tare", ros.srv.Trigger, self._tare_service)
        self._last_diag = 0.0
        self.timer = rospy.Timer(rospy.Duration(core.dt), self._tick)

    # ------------------------------------------------------------------ callbacks
    def _callback(self, msg: Any, channel: str) -> None:
        with self._lock:
            outs = self.core.on_message(channel, msg, time.monotonic())
        self._publish(outs)

    def _tick(self, _event: Any) -> None:
        with self._lock:
            outs = self.core.tick(time.monotonic())
            events = self.core.drain_events()
        self._publish(outs)
        now = time.monotonic()
        if events or now - self._last_diag >= 1.0:
            self._diagnostics(events)

    def _tare(self) -> None:
        with self._lock:
            self.core.request_tare()

    def _tare_service(self, _req: Any) -> Any:
        self._tare()
        n = max(self.config.wrench.tare_samples, 1)
        assert self.ros.srv is not None  # the service exists only then
        return self.ros.srv.TriggerResponse(True, f"taring over the next {n} wrench samples")

    # ------------------------------------------------------------------ output
    def _publish(self, outs: Sequence[NodeOutput]) -> None:
        rospy, geo = self.ros.rospy, self.ros.geo
        dof = self.config.mapping.dof
        for out in outs:
            header = self.ros.std.Header(stamp=rospy.Time(*out.stamp), frame_id=out.frame_id)
            pos, quat = output_poses(out, dof)
            arr = geo.PoseArray(header=header)
            arr.poses = [
                geo.Pose(geo.Point(*p), geo.Quaternion(*q))
                for p, q in zip(pos.tolist(), quat.tolist(), strict=True)
            ]
            self.pub_target.publish(arr)
            i = self.core.online.reference_index
            self.pub_point.publish(geo.PoseStamped(header=header, pose=arr.poses[i]))
            if self.pub_alpha is not None:
                self.pub_alpha.publish(self.ros.std.Float32(float(self.config.alpha or 0.0)))
            if out.events:
                self._diagnostics(list(out.events))

    def _diagnostics(self, events: list[str]) -> None:
        rospy = self.ros.rospy
        for e in events:
            rospy.logwarn("phri-intent: %s", e)
        with self._lock:
            status = self.core.status()
        self._last_diag = time.monotonic()
        msg_text = "; ".join(events) if events else f"mode {status['mode']}"
        if self.ros.diag is None:
            self.pub_diag.publish(self.ros.std.String(f"{msg_text} | {status}"))
            return
        d = self.ros.diag
        level = {"model": d.DiagnosticStatus.OK, "waiting": d.DiagnosticStatus.WARN}.get(
            status["mode"], d.DiagnosticStatus.WARN
        )
        st = d.DiagnosticStatus(
            level=level,
            name="phri_intent: intent predictor",
            message=msg_text[:1000],
            hardware_id="",
            values=[d.KeyValue(k, v) for k, v in status.items()],
        )
        arr = d.DiagnosticArray(status=[st])
        arr.header.stamp = rospy.Time.now()
        self.pub_diag.publish(arr)


#: GIL switch interval of the node's process (s); CPython's default is 5 ms.
GIL_SWITCH_S = 2e-4


#: The address the node binds to when neither ROS_IP nor ROS_HOSTNAME is set.
LOOPBACK_ROS_IP = "127.0.0.1"


def loopback_by_default(environ: MutableMapping[str, str] | None = None) -> str | None:
    """Set ``ROS_IP`` to loopback when neither ``ROS_IP`` nor ``ROS_HOSTNAME`` is set.

    rospy binds its servers to every interface unless ``ROS_IP`` / ``ROS_HOSTNAME`` names
    a loopback address; this makes loopback the default and leaves any explicit choice
    alone.

    Args:
        environ: The environment to edit (default ``os.environ``).

    Returns:
        The value set, or None when the environment already chose.
    """
    env = os.environ if environ is None else environ
    if env.get("ROS_IP") or env.get("ROS_HOSTNAME"):
        return None
    env["ROS_IP"] = LOOPBACK_ROS_IP
    return LOOPBACK_ROS_IP


def run(
    overrides: dict[str, Any] | None = None,
    *,
    node_name: str = "phri_intent",
    view: ForecastView | None = None,
) -> NodeCore:
    """Start the node and spin until shutdown (Ctrl-C); the ``phri-intent ros`` command.

    Args:
        overrides: Parameters from the command line, over the ROS parameters.
        node_name: ROS node name.
        view: A live view given each step's forecast (``--view``), or None; the caller
            closes it.

    Returns:
        The core, for its final statistics.

    Raises:
        RosUnavailableError: rospy is missing.
        ValueError: A bad parameter (named), or a model that does not load.
    """
    ros = import_ros()
    # rospy runs one thread per subscription plus the timer; with CPython's default 5 ms
    # GIL switch interval a callback can wait most of a control period for the GIL. A
    # 0.2 ms interval bounds that wait well inside the 8 ms period (bench/ros_latency.py).
    sys.setswitchinterval(GIL_SWITCH_S)
    bound = loopback_by_default()
    ros.rospy.init_node(node_name, disable_signals=False)
    if bound is not None:
        ros.rospy.loginfo(
            "phri-intent: ROS_IP unset, bound to %s (set ROS_IP to open the node)", bound
        )
    config = config_from_params(ros, overrides)
    core = build_core(config, view)
    node = RosNode(core, ros)
    ros.rospy.loginfo(
        "phri-intent: %s (%s) on %s -> %s, one forecast per %.1f ms",
        config.model,
        config.backend,
        [core.topic(c) for c in _TYPES],
        config.target_topic,
        1e3 * core.dt,
    )
    ros.rospy.spin()
    node.timer.shutdown()
    return core


# ------------------------------------------------------------------------ replay
def replay_message(ros: _Ros, m: ReplayMessage) -> Any:
    """The ROS message of one recorded CSV row (every field the row has)."""
    msg = getattr(ros.geo, _TYPES[m.channel])()
    msg.header.stamp = ros.rospy.Time(*m.stamp)
    msg.header.frame_id = m.frame_id
    for name, value in m.fields.items():
        set_field(msg, name, value)
    return msg


def publish_trial(
    ros: _Ros,
    messages: Sequence[ReplayMessage],
    topics: dict[str, str],
    *,
    rate_scale: float = 1.0,
    min_subscribers: int = 1,
    settle_s: float = 1.0,
    on_publish: Callable[[ReplayMessage, float], None] | None = None,
) -> int:
    """Publish a recorded trial paced by its own header stamps (125 Hz for the logs).

    The caller has run ``rospy.init_node``. Publishers are created here and the
    function waits (up to 30 s) until each has ``min_subscribers`` subscribers.

    Args:
        ros: The ROS modules.
        messages: From :func:`~phri_intent.runtime.ros_core.trial_messages`.
        topics: Topic per channel (``x``, ``xd``, ``u_h``, ``x_ref_r``).
        rate_scale: 1: real time; 2: twice as fast.
        min_subscribers: Subscribers to wait for on every topic (the node, a recorder).
        settle_s: Wait after they are counted, before the first message (s).
        on_publish: Called with each message and its publish time (``time.perf_counter``).

    Returns:
        Messages published.
    """
    rospy = ros.rospy
    pubs = {
        c: rospy.Publisher(
            topics[c], getattr(ros.geo, _TYPES[c]), queue_size=1000, tcp_nodelay=True
        )
        for c in _TYPES
    }
    wait_for_subscribers(
        pubs, lambda p: p.get_num_connections(), min_subscribers, "subscriber", topics
    )
    # A subscriber is counted when its TCP connection is accepted, a little before its
    # handshake completes; messages sent in between are lost. Let them settle.
    time.sleep(settle_s)
    return publish_at_stamps(
        [(m, replay_message(ros, m)) for m in messages],
        lambda channel, msg: pubs[channel].publish(msg),
        rate_scale=rate_scale,
        on_publish=on_publish,
    )


def pose_array_positions(msg: Any, dof: int) -> np.ndarray:
    """(N, dof) positions of a PoseArray's poses (the forecast back as an array)."""
    return np.array([[p.position.x, p.position.y, p.position.z][:dof] for p in msg.poses])


__all__ = [
    "RosNode",
    "RosUnavailableError",
    "config_from_params",
    "import_ros",
    "pose_array_positions",
    "publish_trial",
    "replay_message",
    "run",
]
