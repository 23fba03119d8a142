"""The ``phri-intent ros`` command: run the ROS 1 node (thin: parse, call, print).

Flags given here override the node's private ROS parameters (``_model:=...`` on the
command line or ``<param>`` in a launch file), which override the ``[ros]`` table of
the ``--config`` TOML file.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any


def add_ros_parser(sub: Any) -> None:
    """Register the ``ros`` subcommand."""
    r = sub.add_parser(
        "ros",
        help="run the ROS 1 node: /current_pose, ... in, /human_target out",
        description=(
            "Run the ROS 1 node (rospy). Unset flags fall back to the node's private ROS "
            "parameters, then to the [ros] table of --config. ROS remapping arguments "
            "(name:=new) are passed through."
        ),
    )
    r.add_argument("--model", default=None, help="checkpoint (.pt), window or streaming")
    r.add_argument("--config", default=None, help="TOML file with a [ros] table")
    r.add_argument("--backend", choices=("torch", "onnx"), default=None)
    r.add_argument("--alpha", type=float, default=None, help="assistance level to publish")
    r.add_argument("--name", default="phri_intent", help="ROS node name")
    r.add_argument("remap", nargs="*", help="ROS remappings name:=new (passed to rospy)")
    r.set_defaults(func=cmd_ros)


def cmd_ros(a: argparse.Namespace) -> None:
    """Run the node until Ctrl-C, then print its counters."""
    from phri_intent.runtime.ros import RosUnavailableError, run

    bad = [x for x in a.remap if ":=" not in x]
    if bad:
        raise ValueError(f"unexpected argument(s) {bad}: ROS remappings look like name:=new")
    # rospy reads remappings from sys.argv.
    sys.argv = [sys.argv[0], *a.remap]
    overrides = {"model": a.model, "config": a.config, "backend": a.backend, "alpha": a.alpha}
    try:
        core = run(overrides, node_name=a.name)
    except RosUnavailableError as e:
        raise ValueError(str(e)) from e
    print(f"phri-intent ros: stopped; {core.stats.as_dict()}")
