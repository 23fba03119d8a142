"""Repeated wrench samples: the shared logs against the simulator's sensor at its own rate.

Usage::

    python bench/sensor_rate.py --json OUT [--rate-hz 100] [--data DIR]

The protocol is :mod:`phri_intent.experiment.protocols.sensor_rate`. Writes the repeated-sample
fractions (all samples and in contact) and periods of the logs and of the simulation,
with its provenance (:func:`phri_intent.records.write_record`).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from phri_intent.experiment.protocols.sensor_rate import sensor_rate_comparison
from phri_intent.records import write_record


def main(argv: list[str] | None = None) -> int:
    """Run the comparison and write the JSON record."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", required=True, type=Path, help="output JSON file")
    ap.add_argument(
        "--data",
        type=Path,
        default=Path(os.environ.get("PHRI_SHARED_DATA", "/work/shared/data")) / "real",
        help="folder of <subject>/trial_* recordings",
    )
    ap.add_argument("--rate-hz", type=float, default=100.0, help="simulated sensor rate (Hz)")
    ap.add_argument("--episodes", type=int, default=3, help="simulated episodes per trajectory")
    args = ap.parse_args(argv)
    if not args.rate_hz > 0:
        ap.error(f"--rate-hz must be > 0 Hz, got {args.rate_hz}")
    if args.episodes < 1:
        ap.error(f"--episodes must be >= 1, got {args.episodes}")
    try:
        out = sensor_rate_comparison(args.data, rate_hz=args.rate_hz, episodes=args.episodes)
    except FileNotFoundError as e:
        print(f"sensor_rate: {e}", file=sys.stderr)
        return 2
    write_record(args.json, out)
    for name, row in out["rows"].items():
        pct, pct_c = 100 * row["fraction"], 100 * row["fraction_in_contact"]
        print(
            f"{name}: {pct:.2f} % repeated ({pct_c:.2f} % in contact), "
            f"period {row['period_samples']} samples"
        )
    print(f"gap in contact: {out['gap_points_in_contact']:+.2f} points; wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
