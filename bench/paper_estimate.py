"""Time a measured fraction of `reproduce --preset paper` and extrapolate it per stage.

Measures on this machine, on one thread in CPU time, (a) training batches of the paper's
model (3 x 250 LSTM, FC 250, 200, batch 64) and (b) the in-loop forecast of one
closed-loop step for the paper's batch of episodes, and counts what the preset does
(windows per epoch, epochs, steps per collection) to extrapolate each stage. The record
says it is an extrapolation.

    python bench/paper_estimate.py --json bench/results/paper_estimate.json
"""

from __future__ import annotations

import argparse

from phri_intent.experiment.protocols.paper_estimate import estimate_paper
from phri_intent.records import write_record


def main() -> None:
    """Parse, measure, write the record."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--json", required=True, help="record to write")
    p.add_argument("--batches", type=int, default=6, help="training batches to time")
    p.add_argument("--steps", type=int, default=20, help="closed-loop forecasts to time")
    a = p.parse_args()
    rec = estimate_paper(batches=a.batches, steps=a.steps)
    write_record(a.json, rec)
    for k, v in rec["stages_h"].items():
        print(f"{k}: {v:.1f} h")
    print(f"total {rec['total_h']:.1f} h (extrapolated from measured fractions)")


if __name__ == "__main__":
    main()
