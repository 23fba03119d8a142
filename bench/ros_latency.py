"""End-to-end latency of the ROS 1 node through a roscore on loopback, ONNX streaming model.

Usage::

    python bench/ros_latency.py --json OUT [--trial DIR]
    chrt -f 10 python bench/ros_latency.py --json OUT   # real-time priority (node inherits it)

The protocol is :mod:`phri_intent.experiment.protocols.ros_latency`: the node with the paper-size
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

from phri_intent.experiment.protocols.ros_latency import run_ros_latency
from phri_intent.records import write_record

REPO = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write the JSON report."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", required=True, type=Path, help="output JSON file")
    default_trial = REPO.parent / "shared" / "data" / "real" / "davide" / "trial_2"
    shared = os.environ.get("PHRI_SHARED_DATA")
    if shared:
        default_trial = Path(shared) / "real" / "davide" / "trial_2"
    ap.add_argument("--trial", type=Path, default=default_trial, help="CSV trial folder")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    report = run_ros_latency(args.trial, seed=0, src=REPO / "src")
    write_record(args.json, report)
    print(
        f"{report['steps']} steps: p50 {report['p50_ms']:.3f} ms  p99 {report['p99_ms']:.3f} ms  "
        f"max {report['max_ms']:.3f} ms  max |diff| {report['max_abs_diff_m']:.2e} m; "
        f"wrote {args.json}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
