"""The ROS 2 node ``phri-intent ros2``: the authors' topics in, the forecast out (rclpy).

The same ROS-free core as the ROS 1 node (:mod:`phri_intent.runtime.ros_core`: conversion,
alignment of topics at their own rates, the watchdog, tare, counters), so the two cannot
drift apart; this module only subscribes, publishes and reads parameters. ``rclpy`` and
the message packages are imported only here, inside functions, and any rclpy of a ROS 2
installation (Humble or newer) serves: ``source /opt/ros/<distro>/setup.bash`` before
starting the node.

Topics, message types (the ROS 1 node's; each remappable with ``--ros-args -r
from:=to`` or the ``mapping`` / ``*_topic`` parameters):

* in: ``/current_pose`` (geometry_msgs/PoseStamped), ``/current_velocity``
  (TwistStamped), ``/human_wrench`` (WrenchStamped), ``/robot_ref_pos`` (PoseStamped);
  ``~/tare`` (std_msgs/Empty) and the service ``~/tare`` (std_srvs/Trigger) re-tare the
  wrench;
* out: ``/human_target`` (PoseArray, the horizon, stamped with the pose's stamp),
  ``/human_target_point`` (PoseStamped, the CGT point), ``/alpha`` (std_msgs/Float32,
  when ``alpha`` is set), ``/diagnostics`` (diagnostic_msgs/DiagnosticArray: mode,
  counters, events; once a second and on every event).

QoS (:func:`qos_profiles`), chosen for a control loop:

* inputs: ``KEEP_LAST`` with depth ``input_depth`` (default 1: the last sample only;
  an old sample is worth nothing to an 8 ms loop), ``BEST_EFFORT``, ``VOLATILE``. Best
  effort is the one reliability that matches every publisher: a reliable subscription
  does not connect to a best-effort sensor driver (``SensorDataQoS``), and a late
  retransmission is useless to the loop anyway;
* outputs: ``RELIABLE``, ``KEEP_LAST`` depth 5 (shallow: a controller that falls behind
  gets the newest forecasts, not a backlog), ``VOLATILE``; diagnostics ``RELIABLE``
  depth 10.

Parameters: every field of :class:`~phri_intent.runtime.ros_config.NodeConfig` is a
ROS 2 parameter (``--ros-args -p stale_after_s:=0.1`` or a ``--params-file``), the
nested tables dotted (``wrench.cutoff_hz``, ``mapping.preset``), plus ``config``: a TOML
file whose ``[ros]`` table gives defaults. A bad or unknown one stops the node at start
with an error naming it; they cannot be changed while it runs (restart it).

One thread, so the core needs no lock. By default (``executor:=wait-set``) the node's own
loop (:mod:`phri_intent.runtime.ros2_loop`) waits on the four input subscriptions,
takes every ready message as raw CDR (:func:`~phri_intent.runtime.ros2_cdr.read_stamped`)
and runs the tick, the tare topic and service and the parameter services once a period
through rclpy's executor; ``executor:=single-threaded`` runs everything in rclpy's
``SingleThreadedExecutor``, the inputs as rclpy messages and the tick on a timer.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from phri_intent.runtime import ros2_cdr as cdr
from phri_intent.runtime import ros2_loop
from phri_intent.runtime.ros_config import NodeConfig, config_from_parameters
from phri_intent.runtime.ros_core import NodeCore, build_core, freeze_heap
from phri_intent.runtime.ros_output import NodeOutput, output_poses
from phri_intent.runtime.view import ForecastView

#: The pip wheels the CI tests with (``.ci/ros2.sh``); on a robot, ROS 2 itself provides them.
WHEELS = "ros-rclpy ros-std-msgs ros-geometry-msgs ros-diagnostic-msgs ros-rmw-fastrtps-cpp"
#: Message type of each input channel (geometry_msgs), as in ROS 1.
TYPES = {
    "x": "PoseStamped",
    "xd": "TwistStamped",
    "u_h": "WrenchStamped",
    "x_ref_r": "PoseStamped",
}
#: Parameters rclpy itself declares on every node (not the node's settings).
_ROS_OWN = ("use_sim_time", "start_type_description_service")
#: History depth of the output publishers.
OUTPUT_DEPTH = 5


class Ros2UnavailableError(ImportError):
    """rclpy or the message packages cannot be imported."""


@dataclass(frozen=True)
class Ros2:
    """The imported ROS 2 modules."""

    rclpy: Any
    qos: Any  # rclpy.qos
    geo: Any  # geometry_msgs.msg
    std: Any  # std_msgs.msg
    time: Any  # builtin_interfaces.msg
    diag: Any  # diagnostic_msgs.msg
    srv: Any | None  # std_srvs.srv


def _missing(e: ImportError) -> str:
    return (
        f"ROS 2 is not importable ({e}): the node needs rclpy and the packages "
        "geometry_msgs, std_msgs, diagnostic_msgs of a ROS 2 installation (Humble or "
        "newer): source /opt/ros/<distro>/setup.bash, or install ros-<distro>-rclpy "
        f"etc.; for a test without ROS 2, pip install {WHEELS} (see .ci/ros2.sh)"
    )


def import_ros2() -> Ros2:
    """Import rclpy and the message modules (lazily: only the node needs them).

    Raises:
        Ros2UnavailableError: With how to install them.
    """
    try:
        import rclpy
        import rclpy.qos as qos
    except ImportError as e:
        raise Ros2UnavailableError(_missing(e)) from e
    try:
        import builtin_interfaces.msg as btime
        import diagnostic_msgs.msg as diag
        import geometry_msgs.msg as geo
        import std_msgs.msg as std
    except ImportError as e:
        raise Ros2UnavailableError(_missing(e)) from e
    try:
        import std_srvs.srv as srv
    except ImportError:
        srv = None
    return Ros2(rclpy, qos, geo, std, btime, diag, srv)


def qos_profiles(ros: Ros2, input_depth: int) -> tuple[Any, Any, Any]:
    """(inputs, outputs, diagnostics) QoS profiles (see the module docstring)."""
    q = ros.qos
    inputs = q.QoSProfile(
        history=q.HistoryPolicy.KEEP_LAST,
        depth=input_depth,
        reliability=q.ReliabilityPolicy.BEST_EFFORT,
        durability=q.DurabilityPolicy.VOLATILE,
    )
    outputs = q.QoSProfile(
        history=q.HistoryPolicy.KEEP_LAST,
        depth=OUTPUT_DEPTH,
        reliability=q.ReliabilityPolicy.RELIABLE,
        durability=q.DurabilityPolicy.VOLATILE,
    )
    diagnostics = q.QoSProfile(
        history=q.HistoryPolicy.KEEP_LAST,
        depth=10,
        reliability=q.ReliabilityPolicy.RELIABLE,
        durability=q.DurabilityPolicy.VOLATILE,
    )
    return inputs, outputs, diagnostics


def nest_parameters(flat: dict[str, Any]) -> dict[str, Any]:
    """``{"wrench.cutoff_hz": 5}`` -> ``{"wrench": {"cutoff_hz": 5}}`` (ROS 2's dotted names)."""
    out: dict[str, Any] = {}
    for name, value in flat.items():
        *path, last = name.split(".")
        node = out
        for part in path:
            sub = node.setdefault(part, {})
            if not isinstance(sub, dict):
                raise ValueError(
                    f"ros parameters: {name!r} nests under the plain parameter {part!r}"
                )
            node = sub
        node[last] = value
    return out


def config_from_node(node: Any, overrides: dict[str, Any] | None = None) -> NodeConfig:
    """The node's config: TOML ``config`` < the node's ROS 2 parameters < ``overrides``.

    Raises:
        ValueError: A bad or unknown parameter, named in the message.
    """
    flat = {
        name: p.value
        for name, p in node.get_parameters_by_prefix("").items()
        if name not in _ROS_OWN and not name.startswith("qos_overrides.")
    }
    return config_from_parameters(nest_parameters(flat), overrides)


class Ros2Node:
    """Subscribes, runs the :class:`NodeCore` in the executor's one thread, publishes.

    Args:
        core: The ROS-free core.
        ros: The imported modules (:func:`import_ros2`).
        node: The rclpy node (its parameters were read into ``core.config``).
    """

    def __init__(self, core: NodeCore, ros: Ros2, node: Any) -> None:
        self.core, self.ros, self.node = core, ros, node
        cfg = self.config = core.config
        geo, std = ros.geo, ros.std
        qin, qout, qdiag = qos_profiles(ros, cfg.input_depth)
        self.pub_target = node.create_publisher(geo.PoseArray, cfg.target_topic, qout)
        self.pub_point = node.create_publisher(geo.PoseStamped, cfg.point_topic, qout)
        self.pub_alpha = (
            node.create_publisher(std.Float32, cfg.alpha_topic, qout)
            if cfg.alpha is not None
            else None
        )
        self.pub_diag = node.create_publisher(
            ros.diag.DiagnosticArray, cfg.diagnostics_topic, qdiag
        )
        self.channels = list(TYPES)
        #: The node's own wait loop on the inputs (``executor: wait-set``), or None.
        self.inputs: ros2_loop.RawInputs | None = None
        if cfg.executor == "wait-set":
            group = ros2_loop.not_in_executor()
            subs = [
                node.create_subscription(
                    getattr(geo, TYPES[c]), core.topic(c), _never, qin, raw=True,
                    callback_group=group,
                )
                for c in self.channels
            ]  # fmt: skip
            try:
                self.inputs = ros2_loop.RawInputs(node, subs)
            except ros2_loop.RawInputsUnavailableError as e:
                node.get_logger().warning(f"phri-intent: {e}; using rclpy's executor")
                for sub in subs:
                    node.destroy_subscription(sub)
        self.subs = (
            list(self.inputs.subs)
            if self.inputs is not None
            else [
                node.create_subscription(
                    getattr(geo, TYPES[channel]),
                    core.topic(channel),
                    lambda msg, channel=channel: self._callback(channel, msg),
                    qin,
                )
                for channel in self.channels
            ]
        )
        self.subs.append(node.create_subscription(std.Empty, "~/tare", self._tare_topic, 10))
        self.tare_srv = (
            node.create_service(ros.srv.Trigger, "~/tare", self._tare_service)
            if ros.srv is not None
            else None
        )
        self._last_diag = 0.0
        #: The period's tick on an rclpy timer, where rclpy's executor takes the inputs.
        self.timer = node.create_timer(core.dt, self._tick) if self.inputs is None else None
        node.add_on_set_parameters_callback(self._refuse_changes)

    # ------------------------------------------------------------------ callbacks
    def _callback(self, channel: str, msg: Any) -> None:
        self._publish(self.core.on_message(channel, msg, time.monotonic()))

    def on_raw(self, messages: list[tuple[int, bytes]]) -> bool:
        """The messages of one wake-up of the wait loop, in stamp order; True: a forecast."""
        now = time.monotonic()
        read: list[tuple[int, int, int, Any]] = []
        for i, data in messages:
            channel = self.channels[i]
            try:
                msg = cdr.read_stamped(data, TYPES[channel])
            except ValueError as e:
                self.core.reject(channel, str(e))
                continue
            stamp = msg.header.stamp
            read.append((stamp.sec, stamp.nanosec, i, msg))
        if len(read) > 1:
            read.sort(key=lambda r: r[:3])  # as the topics were stamped (pose first on ties)
        outs = []
        for *_, i, msg in read:
            outs += self.core.on_message(self.channels[i], msg, now)
        self._publish(outs)
        return bool(outs)

    def _tick(self) -> None:
        self._publish(self.core.tick(time.monotonic()))
        events = self.core.drain_events()
        if events or time.monotonic() - self._last_diag >= 1.0:
            self._diagnostics(events)

    def _tare_topic(self, _msg: Any) -> None:
        self.core.request_tare()

    def _tare_service(self, _request: Any, response: Any) -> Any:
        self.core.request_tare()
        n = max(self.config.wrench.tare_samples, 1)
        response.success = True
        response.message = f"taring over the next {n} wrench samples"
        return response

    def _refuse_changes(self, params: Sequence[Any]) -> Any:
        from rcl_interfaces.msg import SetParametersResult

        names = [p.name for p in params]
        return SetParametersResult(
            successful=False,
            reason=f"phri-intent parameters {names} are read at start: restart the node",
        )

    # ------------------------------------------------------------------ output
    def _publish(self, outs: Sequence[NodeOutput]) -> None:
        # The poses go out as CDR bytes written with numpy (ros2_cdr): rclpy's own
        # building and serializing of 50 Pose objects costs ~1.6 ms a step.
        dof = self.config.mapping.dof
        i = self.core.online.reference_index
        for out in outs:
            pos, quat = output_poses(out, dof)
            self.pub_target.publish(cdr.pose_array(out.stamp, out.frame_id, pos, quat))
            self.pub_point.publish(cdr.pose_stamped(out.stamp, out.frame_id, pos[i], quat[i]))
            if self.pub_alpha is not None:
                self.pub_alpha.publish(self.ros.std.Float32(data=float(self.config.alpha or 0.0)))
            if out.events:
                self._diagnostics(list(out.events))

    def _diagnostics(self, events: list[str]) -> None:
        log = self.node.get_logger()
        for e in events:
            log.warning(f"phri-intent: {e}")
        status = self.core.status()
        self._last_diag = time.monotonic()
        d = self.ros.diag
        level = d.DiagnosticStatus.OK if status["mode"] == "model" else d.DiagnosticStatus.WARN
        st = d.DiagnosticStatus(
            level=level,
            name="phri_intent: intent predictor",
            message=("; ".join(events) if events else f"mode {status['mode']}")[:1000],
            hardware_id="",
            values=[d.KeyValue(key=k, value=v) for k, v in status.items()],
        )
        arr = d.DiagnosticArray(status=[st])
        arr.header.stamp = self.node.get_clock().now().to_msg()
        self.pub_diag.publish(arr)


def _never(_msg: Any) -> None:
    """The callback of a subscription the wait loop takes itself (never called)."""


#: GIL switch interval of the node's process (s), as the ROS 1 node's.
GIL_SWITCH_S = 2e-4


def run(
    overrides: dict[str, Any] | None = None,
    ros_args: Sequence[str] = (),
    *,
    node_name: str = "phri_intent",
    view: ForecastView | None = None,
) -> NodeCore:
    """Start the node and spin until shutdown (Ctrl-C); the ``phri-intent ros2`` command.

    Args:
        overrides: Parameters from the command line, over the ROS 2 parameters.
        ros_args: ROS 2 arguments (``--ros-args -p name:=value -r from:=to ...``).
        node_name: ROS 2 node name.
        view: A live view the core gives every forecast (``--view``), or None; the caller
            closes it.

    Returns:
        The core, for its final statistics.

    Raises:
        Ros2UnavailableError: rclpy is missing.
        ValueError: A bad parameter (named), or a model that does not load.
    """
    ros = import_ros2()
    rclpy = ros.rclpy
    sys.setswitchinterval(GIL_SWITCH_S)
    rclpy.init(args=["phri-intent", *ros_args])
    node = None
    try:
        node = rclpy.create_node(
            node_name,
            allow_undeclared_parameters=True,
            automatically_declare_parameters_from_overrides=True,
        )
        config = config_from_node(node, overrides)
        core = build_core(config, view)
        adapter = Ros2Node(core, ros, node)
        node.get_logger().info(
            f"phri-intent: {config.model} ({config.backend}) on "
            f"{[core.topic(c) for c in TYPES]} -> {config.target_topic}, one forecast per "
            f"{1e3 * core.dt:.1f} ms"
        )
        from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

        executor = SingleThreadedExecutor()
        executor.add_node(node)
        freeze_heap()
        try:
            if adapter.inputs is not None:
                ros2_loop.spin(adapter.inputs, executor, adapter.on_raw, adapter._tick, core.dt)
            else:
                executor.spin()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        if adapter.timer is not None:
            adapter.timer.cancel()
        return core
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


__all__ = [
    "OUTPUT_DEPTH",
    "TYPES",
    "WHEELS",
    "Ros2",
    "Ros2Node",
    "Ros2UnavailableError",
    "config_from_node",
    "import_ros2",
    "nest_parameters",
    "qos_profiles",
    "run",
]
