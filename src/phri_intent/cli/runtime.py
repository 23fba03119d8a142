"""Real-time commands: ``export`` (ONNX), ``serve`` (ZeroMQ) and ``ros`` (the ROS 1 node).

For ``ros``, flags given here override the node's private ROS parameters (``_model:=...``
on the command line or ``<param>`` in a launch file), which override the ``[ros]`` table
of the ``--config`` TOML file.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from phri_intent.cli.common import CLIError, add_view, check_out_file, view_of
from phri_intent.predict.baselines import BASELINES


def cmd_export(a: argparse.Namespace) -> None:
    """Export a checkpoint to ONNX and check it against the eager model."""
    from phri_intent.predict.load import load_predictor
    from phri_intent.runtime.onnx_backend import export_onnx

    out = check_out_file("--out", a.out, ".onnx")
    path = export_onnx(load_predictor(a.model), out)
    print(f"wrote {path}")


def cmd_serve(a: argparse.Namespace) -> None:
    """Serve forecasts to a robot controller over ZeroMQ until interrupted."""
    import logging

    from phri_intent.runtime.protocol import check_endpoint
    from phri_intent.runtime.recorder import check_record_dir
    from phri_intent.runtime.server import serve

    if a.threads < 1:
        raise CLIError(f"--threads must be >= 1, got {a.threads}")
    if a.flush_every < 0:
        raise CLIError(f"--flush-every must be >= 0 samples, got {a.flush_every}")
    check_endpoint(a.endpoint)
    if a.record is not None:
        check_record_dir(a.record)
    view = view_of(a, f"serve {a.model}")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    print(f"serving {a.model} on {a.endpoint} (Ctrl-C to stop)", file=sys.stderr, flush=True)
    summary = serve(
        a.model,
        a.endpoint,
        a.record,
        None,
        fallback=a.fallback,
        reference_index=a.reference_index,
        flush_every=a.flush_every,
        backend=a.backend,
        threads=a.threads,
        memory_path=a.memory,
        controller=a.controller,
        view=view,
    )
    if view is not None:
        view.close()
    print(
        f"answered {summary.requests} requests ({summary.errors} errors), recorded "
        f"{summary.episodes_recorded} episodes"
        + (f"; model did not load: {summary.load_error}" if summary.load_error else "")
    )


def cmd_ros(a: argparse.Namespace) -> None:
    """Run the node until Ctrl-C, then print its counters."""
    from phri_intent.runtime.ros import RosUnavailableError, run

    bad = [x for x in a.remap if ":=" not in x]
    if bad:
        raise ValueError(f"unexpected argument(s) {bad}: ROS remappings look like name:=new")
    # rospy reads remappings from sys.argv.
    sys.argv = [sys.argv[0], *a.remap]
    overrides = {"model": a.model, "config": a.config, "backend": a.backend, "alpha": a.alpha}
    view = view_of(a, f"ros {a.name}")
    try:
        core = run(overrides, node_name=a.name, view=view)
    except RosUnavailableError as e:
        raise ValueError(str(e)) from e
    finally:
        if view is not None:
            view.close()
    print(f"phri-intent ros: stopped; {core.stats.as_dict()}")


def add_runtime_parsers(sub: Any) -> None:
    """Register ``export`` and ``serve``."""
    from phri_intent.runtime.protocol import DEFAULT_ENDPOINT

    ex = sub.add_parser("export", help="export a checkpoint to ONNX")
    ex.add_argument("--model", required=True)
    ex.add_argument("--out", required=True, help="FILE.onnx")
    ex.set_defaults(func=cmd_export)

    sv = sub.add_parser("serve", help="serve forecasts to a robot controller (ZeroMQ REQ/REP)")
    sv.add_argument("--model", required=True)
    sv.add_argument("--endpoint", default=DEFAULT_ENDPOINT)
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
    sv.add_argument("--reference-index", type=int, default=19, help="0-based; 19 is the 20th")
    sv.add_argument("--flush-every", type=int, default=0, help="write chunks of N samples")
    sv.add_argument("--threads", type=int, default=1)
    add_view(sv)
    sv.set_defaults(func=cmd_serve)


def add_ros_parser(sub: Any) -> None:
    """Register ``ros``."""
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
    add_view(r)
    r.add_argument("remap", nargs="*", help="ROS remappings name:=new (passed to rospy)")
    r.set_defaults(func=cmd_ros)
