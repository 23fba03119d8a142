"""How much of each real person's motion a linear model of their own history predicts.

A reference point for the sim-to-real bench (docs/results-sim-to-real.md), the protocol of
:func:`phri_intent.experiment.protocols.headroom.ridge_headroom`: the library's linear
residual (``predict.ridge``) over constant velocity, fitted leave-one-trial-out inside each
person, for each ``--history`` length.

    python bench/ridge_headroom.py --json bench/results/ridge_headroom.json
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from phri_intent.data.io import load_episodes
from phri_intent.experiment.protocols.headroom import ridge_config, ridge_headroom, ridge_summary
from phri_intent.records import write_record
from shared_data import real_data_dir


def main(argv: list[str] | None = None) -> int:
    """Fit and score every history length; print per person; optionally write JSON."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default=None, help="folder of real trials (default: shared data)")
    p.add_argument(
        "--history",
        type=int,
        nargs="+",
        default=[1, 25, 60, 125],
        help="history lengths (samples) to try",
    )
    p.add_argument("--ridge", type=float, default=1e-3, help="ridge weight per sample")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    data = real_data_dir(args.data)
    if not data.is_dir():
        raise SystemExit(f"real recordings not found at {data}: pass --data")
    real = load_episodes(data)
    record: dict[str, Any] = {"bench": "ridge_headroom", "command": " ".join(sys.argv), "runs": []}
    for h in args.history:
        trials = ridge_headroom(real, h, args.ridge)
        summary = ridge_summary(trials)
        for person, s in summary.items():
            mine = [t for t in trials if t["person"] == person]
            print(
                f"history {h:3d}: {person}: constant velocity {s['constant_velocity_mm']:.2f} mm, "
                f"ridge {s['ridge_mm']:.2f} mm ({s['gain']:+.1%}); per trial "
                + " / ".join(f"{t['ridge_mm']:.2f}" for t in mine)
            )
        config = ridge_config(h, args.ridge).to_dict()
        record["runs"].append({"history": h, "ridge": config, "trials": trials, "summary": summary})
    if args.json:
        write_record(args.json, record)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
