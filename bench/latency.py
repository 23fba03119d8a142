"""Per-step latency of the online predictor, one thread, batch 1, and the server round trip.

Usage::

    python bench/latency.py --json OUT [--steps 5000] [--roundtrip-steps 2000]

The protocol (modes, models, statistics) is :mod:`phri_intent.experiment.protocols.latency` and, for
the ``controller-*`` rows, :mod:`phri_intent.experiment.protocols.controller_latency`;
``--controllers-only`` times just those. ``--docs FILE`` regenerates the latency section
of FILE (:func:`phri_intent.report.bench_pages.latency_section`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from phri_intent.experiment.protocols.controller_latency import QP_SCENARIO, controller_rows
from phri_intent.experiment.protocols.latency import PERIOD_MS, run_latency
from phri_intent.records import write_record
from phri_intent.report.bench_pages import LATENCY_BEGIN, LATENCY_END, latency_section
from phri_intent.report.sections import replace_section


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write the JSON report."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", required=True, type=Path, help="output JSON file")
    ap.add_argument("--steps", type=int, default=5000, help="timed forecasts per mode (>= 1)")
    ap.add_argument("--roundtrip-steps", type=int, default=2000, help="timed server requests")
    ap.add_argument("--docs", type=Path, help="markdown file whose latency section to regenerate")
    ap.add_argument(
        "--skip-onnx", action="store_true", help="leave out window-onnx (no onnxruntime)"
    )
    ap.add_argument(
        "--controllers-only",
        action="store_true",
        help="time only the controller steps (rows controller-*), no predictor or server",
    )
    args = ap.parse_args(argv)
    if args.steps < 1 or args.roundtrip_steps < 1:
        ap.error("--steps and --roundtrip-steps must be >= 1")
    torch.set_num_threads(1)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    if args.controllers_only:
        rows = controller_rows(args.steps)
        out = {"period_ms": PERIOD_MS, "threads": 1, "qp_scenario": QP_SCENARIO, "results": rows}
        write_record(args.json, out)
        for r in rows:
            print(
                f"{r['mode']:24s} p50 {r['p50_ms']:7.3f} ms  p99 {r['p99_ms']:7.3f} ms  "
                f"max {r['max_ms']:7.3f} ms  cpu p99 {r['cpu_p99_ms']:7.3f} ms"
            )
        return 0
    report = run_latency(args.steps, args.roundtrip_steps, onnx=not args.skip_onnx)
    write_record(args.json, report)
    for r in report["results"]:
        print(
            f"{r['mode']:15s} p50 {r['p50_ms']:7.3f} ms  p99 {r['p99_ms']:7.3f} ms  "
            f"max {r['max_ms']:7.3f} ms  x{r['speedup_vs_window_eager']:.1f}"
        )
    if "view_cost_p50_ms" in report:
        print(f"--view adds {report['view_cost_p50_ms']:.3f} ms per served step at p50")
    if args.docs:
        command = "python bench/latency.py " + " ".join(argv if argv is not None else sys.argv[1:])
        replace_section(args.docs, LATENCY_BEGIN, LATENCY_END, latency_section(report, command))
    print(f"wrote {args.json}")
    rt = report["server_roundtrip"]
    print(f"server round trip p50 {rt['p50_ms']:.3f} ms  p99 {rt['p99_ms']:.3f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
