"""Real-time commands: ``export`` (ONNX), ``serve`` (ZeroMQ), ``ros`` and ``ros2`` (the nodes).

For ``ros``, flags given here override the node's private ROS parameters (``_model:=...``
on the command line or ``<param>`` in a launch file), which override the ``[ros]`` table
of the ``--config`` TOML file.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from phri_intent.cli.common import CLIError, add_view, check_out_file, view_of
from phri_intent.predict.base import REFERENCE_INDEX
from phri_intent.predict.baselines import BASELINES


def cmd_export(a: argparse.Namespace) -> None:
    """Export a checkpoint to ONNX and check it against the eager model."""
    from phri_intent.predict.load import load_predictor
    from phri_intent.runtime.onnx_backend import export_onnx

    out = check_out_file("--out", a.out, ".onnx")
    path = export_onnx(load_predictor(a.model), out, source=f"--model {a.model}")
    print(f"wrote {path}")


def _flag(option: str | None) -> str:
    """The ``serve`` flag of a :class:`~phri_intent.runtime.protocol.ServeError` option."""
    return "--" + (option or "").replace("_", "-")


def cmd_serve(a: argparse.Namespace) -> None:
    """Serve forecasts to a robot controller over ZeroMQ until interrupted.

    Every flag is checked (the model, memory and backend loaded) before anything is served:
    a bad one exits with status 2 and a message naming it.
    """
    import logging

    from phri_intent.control.guard import EffortGuardConfig
    from phri_intent.runtime.exposure import Exposure
    from phri_intent.runtime.protocol import ServeError, check_endpoint
    from phri_intent.runtime.recorder import check_record_dir
    from phri_intent.runtime.server import build_server, serve

    if a.threads < 1:
        raise CLIError(f"--threads must be >= 1, got {a.threads}")
    if a.flush_every < 0:
        raise CLIError(f"--flush-every must be >= 0 samples, got {a.flush_every}")
    try:
        guard = EffortGuardConfig(max_force_n=a.max_force, max_force_step_n=a.max_force_step)
    except ValueError as exc:
        flag = "--max-force-step" if "step" in str(exc) else "--max-force"
        raise CLIError(f"{flag}: {exc}") from exc
    exposure = Exposure(a.allow_remote, a.secret_file, a.curve_dir)
    try:
        check_endpoint(a.endpoint)
        exposure.check(a.endpoint)
        if a.record is not None:
            check_record_dir(a.record)
        server = build_server(
            a.model,
            record_dir=a.record,
            fallback=a.fallback,
            reference_index=a.reference_index,
            flush_every=a.flush_every,
            backend=a.backend,
            memory_path=a.memory,
            controller=a.controller,
            guard=guard,
        )
    except ServeError as exc:
        raise CLIError(f"{_flag(exc.option)}: {exc}" if exc.option else str(exc)) from exc
    try:
        server.view = view_of(a, f"serve {a.model}")  # opened once every flag passed
    except CLIError:
        server.close()
        raise
    view = server.view
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    print(f"serving {a.model} on {a.endpoint} (Ctrl-C to stop)", file=sys.stderr, flush=True)
    try:
        summary = serve(
            a.model,
            a.endpoint,
            a.record,
            None,
            threads=a.threads,
            exposure=exposure,
            server=server,
        )
    except ServeError as exc:  # the endpoint is busy
        server.close()
        raise CLIError(f"{_flag(exc.option)}: {exc}" if exc.option else str(exc)) from exc
    finally:
        if view is not None:
            view.close()
    print(
        f"answered {summary.requests} requests ({summary.errors} errors), recorded "
        f"{summary.episodes_recorded} episodes; efforts {summary.efforts} "
        f"({summary.efforts_limited} limited, {summary.efforts_safe} safe)"
    )


def cmd_ros(a: argparse.Namespace) -> None:
    """Run the node until Ctrl-C, then print its counters."""
    from phri_intent.runtime.ros import RosUnavailableError, run
    from phri_intent.runtime.ros_config import forget_after_run, preflight

    bad = [x for x in a.remap if ":=" not in x]
    if bad:
        raise ValueError(f"unexpected argument(s) {bad}: ROS remappings look like name:=new")
    # rospy reads remappings from sys.argv.
    sys.argv = [sys.argv[0], *a.remap]
    overrides = {"model": a.model, "config": a.config, "backend": a.backend, "alpha": a.alpha}
    preflight(overrides, a.remap)  # before the master: a bad _name:=value is never set on it
    view = view_of(a, f"ros {a.name}")
    try:
        core = run(overrides, node_name=a.name, view=view)
    except RosUnavailableError as e:
        raise ValueError(str(e)) from e
    finally:
        forget_after_run(a.remap)  # the _name:=value parameters rospy put on the master
        if view is not None:
            view.close()
    print(f"phri-intent ros: stopped; {core.stats.as_dict()}")


def cmd_ros2(a: argparse.Namespace) -> None:
    """Run the ROS 2 node until Ctrl-C, then print its counters."""
    from phri_intent.runtime.ros2 import Ros2UnavailableError, import_ros2, run

    overrides = {"model": a.model, "config": a.config, "backend": a.backend, "alpha": a.alpha}
    ros_args = ["--ros-args", *a.ros_args] if a.ros_args else []
    try:
        import_ros2()  # before the view opens: a missing rclpy leaves no recording behind
    except Ros2UnavailableError as e:
        raise ValueError(str(e)) from e
    view = view_of(a, f"ros2 {a.name}")
    try:
        core = run(overrides, ros_args, node_name=a.name, view=view)
    except Ros2UnavailableError as e:
        raise ValueError(str(e)) from e
    finally:
        if view is not None:
            view.close()
    print(f"phri-intent ros2: stopped; {core.stats.as_dict()}")


def add_runtime_parsers(sub: Any) -> None:
    """Register ``export`` and ``serve``."""
    from phri_intent.runtime.protocol import DEFAULT_ENDPOINT

    ex = sub.add_parser("export", help="export a checkpoint to ONNX")
    ex.add_argument(
        "--model", required=True, help="checkpoint to export (.pt, window or streaming LSTM)"
    )
    ex.add_argument("--out", required=True, help="FILE.onnx")
    ex.set_defaults(func=cmd_export)

    sv = sub.add_parser("serve", help="serve forecasts to a robot controller (ZeroMQ REQ/REP)")
    sv.add_argument("--model", required=True, help="checkpoint to serve (.pt, window or streaming)")
    sv.add_argument(
        "--endpoint",
        default=DEFAULT_ENDPOINT,
        help=f"ZeroMQ endpoint; loopback unless --allow-remote (default: {DEFAULT_ENDPOINT})",
    )
    sv.add_argument("--record", default=None, metavar="DIR", help="record samples as a dataset")
    sv.add_argument("--backend", choices=("torch", "onnx"), default="torch")
    sv.add_argument("--memory", default=None, help="task memory (.npz) fitted on this model")
    sv.add_argument(
        "--fallback",
        default="constant-velocity",
        choices=BASELINES,
        help="baseline before k samples and when the model cannot forecast",
    )
    sv.add_argument(
        "--controller",
        choices=("cgt", "imp", "mg", "mpc"),
        default=None,
        help="also return this controller's effort u_r (N) to samples that ask for it "
        "(wire-format flag bit 1; docs/runtime.md)",
    )
    sv.add_argument(
        "--reference-index",
        type=int,
        default=REFERENCE_INDEX,
        help=f"forecast point sent back, 0-based in [0, N); {REFERENCE_INDEX} is the paper's 20th",
    )
    sv.add_argument(
        "--max-force",
        type=float,
        default=100.0,
        help="effort guard: largest effort on any axis, N (default: 100; docs/runtime.md)",
    )
    sv.add_argument(
        "--max-force-step",
        type=float,
        default=5.0,
        help="effort guard: largest change of the effort per 8 ms step, N (default: 5)",
    )
    sv.add_argument(
        "--allow-remote",
        action="store_true",
        help="allow an endpoint other machines can reach (not loopback); it then needs "
        "--curve-dir or --secret-file",
    )
    sv.add_argument(
        "--curve-dir",
        default=None,
        metavar="DIR",
        help="CURVE keys (ZeroMQ, encrypted): server.key_secret and the allowed clients' *.key",
    )
    sv.add_argument(
        "--secret-file",
        default=None,
        metavar="FILE",
        help="shared secret (ZeroMQ PLAIN, >= 16 characters; authenticates, does not encrypt)",
    )
    sv.add_argument("--flush-every", type=int, default=0, help="write chunks of N samples")
    sv.add_argument("--threads", type=int, default=1)
    add_view(sv)
    sv.set_defaults(func=cmd_serve)


def _add_node_args(sp: argparse.ArgumentParser, name_help: str) -> None:
    """The flags ``ros`` and ``ros2`` share (``--name``'s help is ``name_help``)."""
    sp.add_argument("--model", default=None, help="checkpoint (.pt), window or streaming")
    sp.add_argument("--config", default=None, help="TOML file with a [ros] table")
    sp.add_argument(
        "--backend",
        choices=("torch", "onnx"),
        default=None,
        help="inference backend (default: the [ros] table's, else torch)",
    )
    sp.add_argument("--alpha", type=float, default=None, help="assistance level to publish")
    sp.add_argument("--name", default="phri_intent", help=name_help)
    add_view(sp)


def add_ros_parser(sub: Any) -> None:
    """Register ``ros`` (ROS 1) and ``ros2``."""
    r = sub.add_parser(
        "ros",
        help="run the ROS 1 node: /current_pose, ... in, /human_target out",
        description=(
            "Run the ROS 1 node (rospy). Unset flags fall back to the node's private ROS "
            "parameters, then to the [ros] table of --config. ROS remapping arguments "
            "(name:=new) are passed through."
        ),
    )
    _add_node_args(r, "ROS node name")
    r.add_argument("remap", nargs="*", help="ROS remappings name:=new (passed to rospy)")
    r.set_defaults(func=cmd_ros)

    r2 = sub.add_parser(
        "ros2",
        help="run the ROS 2 node (rclpy): the same topics as ros",
        description=(
            "Run the ROS 2 node (rclpy, Humble or newer). Unset flags fall back to the "
            "node's ROS 2 parameters (--ros-args -p name:=value), then to the [ros] table "
            "of --config. Everything after --ros-args goes to rclpy (-p, -r, --params-file)."
        ),
    )
    _add_node_args(r2, "ROS 2 node name")
    r2.add_argument(
        "--ros-args",
        dest="ros_args",
        nargs=argparse.REMAINDER,
        default=[],
        help="ROS 2 arguments, passed to rclpy (-p name:=value, -r from:=to)",
    )
    r2.set_defaults(func=cmd_ros2)
