"""Simulator throughput: simulated seconds per wall-clock second.

Runs a batch of episodes (CGT on the linear trajectory, no predictor, the ``base`` subject)
a few times and reports the median (:func:`phri_intent.experiment.protocols.sim_speed.measure`).

    python bench/sim_speed.py --json bench/results/sim_speed.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from phri_intent.experiment.protocols.sim_speed import measure
from phri_intent.records import write_record


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", type=Path, default=None, help="write the record here")
    p.add_argument("--episodes", type=int, default=60)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--trajectory", default="linear")
    p.add_argument("--controller", default="cgt")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    rec = measure(a.episodes, a.repeats, a.trajectory, a.controller, a.seed)
    if a.json is not None:
        write_record(a.json, rec)
    print(json.dumps(rec, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
