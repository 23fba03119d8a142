"""Streaming vs window mode: accuracy on held-out trials and training wall time.

Usage::

    python bench/streaming_vs_window.py --json OUT [--docs docs/runtime.md] [--epochs 8]
    python bench/streaming_vs_window.py --render bench/results/streaming_vs_window.json \
        --docs docs/runtime.md      # the docs section from the committed record alone

The protocol (data sets, splits, training, scores, the recommendation rule) is
:mod:`phri_intent.experiment.protocols.streaming_vs_window`; the real data set is the UR5 recordings
in ``$PHRI_SHARED_DATA`` (default ``../shared/data``) ``/real``.

With ``--docs`` the section between the markers ``<!-- streaming-vs-window:begin -->``
and ``<!-- streaming-vs-window:end -->`` of that file is regenerated from the results
(:func:`phri_intent.report.bench_pages.streaming_vs_window_section`).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import sys
from pathlib import Path

import torch

from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.protocols.streaming_vs_window import (
    real_split,
    recommend,
    run_dataset,
    sim_split,
)
from phri_intent.records import write_record
from phri_intent.report.bench_pages import (
    STREAMING_BEGIN,
    STREAMING_END,
    STREAMING_MODES,
    streaming_vs_window_section,
)
from phri_intent.report.sections import replace_section
from shared_data import real_data_dir


def main(argv: list[str] | None = None) -> int:
    """Run the comparison and write the JSON (and the docs section)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", type=Path, help="output JSON file")
    ap.add_argument("--docs", type=Path, help="markdown file whose section to regenerate")
    ap.add_argument("--epochs", type=int, default=8, help="epochs for both modes (>= 1)")
    ap.add_argument("--skip-sim", action="store_true", help="real data only")
    ap.add_argument(
        "--render", type=Path, metavar="JSON", help="only re-render --docs from this record"
    )
    args = ap.parse_args(argv)
    if args.render is not None:
        if args.docs is None:
            ap.error("--render needs --docs")
        return render(args.render, args.docs)
    if args.json is None:
        ap.error("--json is required (unless --render)")
    if args.epochs < 1:
        ap.error("--epochs must be >= 1")
    torch.set_num_threads(1)
    layout = FeatureLayout()
    results = []
    real = real_split(real_data_dir())
    if real is None:
        print("shared real data not found: real data set skipped", file=sys.stderr)
    else:
        results.append(run_dataset("real", real, args.epochs, layout))
    if not args.skip_sim:
        results.append(run_dataset("sim", sim_split(), args.epochs, layout))
    if not results:
        print("no data set to run", file=sys.stderr)
        return 1
    choice, why = recommend(results)
    report = {"results": results, "recommended_default": choice, "why": why, "threads": 1}
    if hasattr(os, "getloadavg"):
        report["load_1min_end"] = os.getloadavg()[0]
    args.json.parent.mkdir(parents=True, exist_ok=True)
    write_record(args.json, report)
    command = "python bench/streaming_vs_window.py " + " ".join(argv or sys.argv[1:])
    if args.docs:
        section = streaming_vs_window_section(
            results, choice, why, command.strip(), threads=torch.get_num_threads()
        )
        replace_section(args.docs, STREAMING_BEGIN, STREAMING_END, section)
    for r in results:
        for mode in STREAMING_MODES:
            m = r[mode]
            wall = f"{m.get('train_wall_s', 0.0):6.1f} s" if "train_wall_s" in m else "       -"
            print(
                f"{r['dataset']:5s} {mode:21s} train {wall}  e_RMS H=20 "
                f"{m['e_rms_mm']['20']:.3f} mm  H=50 {m['e_rms_mm']['50']:.3f} mm"
            )
    print(f"recommended default: {choice} ({why})")
    return 0


def render(record_path: Path, docs: Path) -> int:
    """Re-render the docs section from a committed record: its runs, date and command."""
    try:
        record = json.loads(record_path.read_text(encoding="utf-8"))
        prov = record["provenance"]
        when = dt.datetime.fromisoformat(prov["date"]).timestamp()
        results, choice, why = record["results"], record["recommended_default"], record["why"]
    except (OSError, ValueError, KeyError) as err:
        print(f"--render {record_path}: not a streaming-vs-window record ({err})", file=sys.stderr)
        return 2
    command = (
        prov["command"] if prov["command"].startswith("python") else "python " + prov["command"]
    )
    section = streaming_vs_window_section(
        results, choice, why, command, threads=int(record.get("threads", 1)), when=when
    )
    replace_section(docs, STREAMING_BEGIN, STREAMING_END, section)
    print(f"re-rendered {docs} from {record_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
