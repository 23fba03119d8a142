"""End-to-end latency of the ROS 2 node on loopback DDS, ONNX streaming model (rclpy).

Usage (with a Python that has rclpy: a sourced ROS 2, or ``.ci/ros2.sh``'s venv)::

    python bench/ros2_latency.py --json OUT [--trial DIR] [--input-depth N]
                                 [--executor wait-set|single-threaded]
    chrt -f 10 python bench/ros2_latency.py --json OUT   # real-time priority, as a
                                                        # controller runs (the node inherits it)

The protocol is :mod:`phri_intent.experiment.protocols.ros2_latency`: the node with the paper-size
streaming model (random weights) in its own process, a shared real trial (default
``davide/trial_2``) replayed at 125 Hz, the time from publishing a step's last input to
receiving its ``/human_target``.

Writes ``{"steps", "p50_ms", "p99_ms", "max_ms", "max_abs_diff_m"}`` plus context, with
its provenance (:func:`phri_intent.records.write_record`).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import torch

from phri_intent.experiment.protocols.ros2_latency import run_ros2_latency
from phri_intent.records import write_record

REPO = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write the JSON record."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", required=True, type=Path, help="output JSON file")
    default_trial = REPO.parent / "shared" / "data" / "real" / "davide" / "trial_2"
    shared = os.environ.get("PHRI_SHARED_DATA")
    if shared:
        default_trial = Path(shared) / "real" / "davide" / "trial_2"
    ap.add_argument("--trial", type=Path, default=default_trial, help="CSV trial folder")
    ap.add_argument(
        "--input-depth", type=int, default=1, help="the node's input QoS depth (messages)"
    )
    ap.add_argument(
        "--executor",
        choices=("wait-set", "single-threaded"),
        default="wait-set",
        help="the node's executor parameter",
    )
    args = ap.parse_args(argv)
    if args.input_depth < 1:
        ap.error(f"--input-depth must be >= 1, got {args.input_depth}")
    torch.set_num_threads(1)
    report = run_ros2_latency(
        args.trial, seed=0, src=REPO / "src", input_depth=args.input_depth, executor=args.executor
    )
    write_record(args.json, report)
    print(
        f"{report['steps']} steps: p50 {report['p50_ms']:.3f} ms  p99 {report['p99_ms']:.3f} ms  "
        f"max {report['max_ms']:.3f} ms  max |diff| {report['max_abs_diff_m']:.2e} m; "
        f"wrote {args.json}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
