"""Repeated wrench samples: the shared logs against the simulator's sensor at its own rate.

Usage::

    python bench/sensor_rate.py --json OUT [--rate-hz 100] [--data DIR]
    python bench/sensor_rate.py --calibration --json OUT [--base-every N]

The protocol is :mod:`phri_intent.experiment.protocols.sensor_rate`. Writes the repeated-sample
fractions (all samples and in contact) and periods of the logs and of the simulation,
with its provenance (:func:`phri_intent.records.write_record`). ``--calibration``
instead compares sim-base's pre-training data with and without the held sensor against
the real logs (``sensor_hold_calibration``: the rollout ratios of ``bench/calibration.py``
and the repeated samples).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from phri_intent.experiment.protocols.sensor_rate import (
    sensor_hold_calibration,
    sensor_rate_comparison,
)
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
    ap.add_argument(
        "--calibration",
        action="store_true",
        help="sim-base with and without the held sensor against the logs (a few minutes)",
    )
    ap.add_argument(
        "--base-every", type=int, default=1, help="--calibration: every N-th robot of sim-base"
    )
    args = ap.parse_args(argv)
    if not args.rate_hz > 0:
        ap.error(f"--rate-hz must be > 0 Hz, got {args.rate_hz}")
    if args.episodes < 1:
        ap.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.base_every < 1:
        ap.error(f"--base-every must be >= 1, got {args.base_every}")
    if args.calibration:
        import torch

        torch.set_num_threads(1)
        try:
            cal = sensor_hold_calibration(
                args.data.parent, rate_hz=args.rate_hz, base_every=args.base_every
            )
        except FileNotFoundError as e:
            print(f"sensor_rate: {e}", file=sys.stderr)
            return 2
        write_record(args.json, cal)
        for name, d in cal["distance"].items():
            rep = 100 * cal["rows"][name]["repeated_in_contact"]
            print(
                f"{name}: mean |sim/real ratio - 1| {d:.4f} (impedance "
                f"{cal['distance_impedance'][name]:.4f}), {rep:.2f} % repeated in contact"
            )
        print(f"wrote {args.json}")
        return 0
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
