"""Choose the twins' recipe on pairs of real trials: train on one, score on another.

The ``sim+twin`` row of the sim-to-real bench (docs/results-sim-to-real.md) cannot pick its
epoch on the validation blocks of its training trials, because its twins run those very
paths. Its recipe (number of twins, epochs, learning rate) is chosen here instead, by
:func:`phri_intent.experiment.protocols.sim_to_real.run_twin_pairs`: for every ordered pair
(j, i) of one person's trials, each learned row is trained on trial j alone (the twin row on trial j
plus its twins), with the last epoch kept, and scored on trial i.

    python bench/twin_pairs.py --base base.pt --json bench/results/twin_pairs.json
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import torch

from phri_intent.data.io import load_episodes
from phri_intent.experiment.protocols.sim_to_real import (
    SimToRealConfig,
    TwinConfig,
    load_base,
    run_twin_pairs,
)
from phri_intent.records import write_record
from shared_data import real_data_dir


def _log(pair: dict[str, Any]) -> None:
    print(
        f"{pair['train']} -> {pair['test']}: "
        + ", ".join(f"{k} {v:.2f}" for k, v in pair["e_rms_h50_mm"].items()),
        flush=True,
    )


def main(argv: list[str] | None = None) -> int:
    """Train on each trial, score on each other trial of the person; print; optionally JSON."""
    d = SimToRealConfig().twins
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--base", required=True, help="sim-pretrained checkpoint (sim-base, bench)")
    p.add_argument("--data", default=None, help="folder of real trials (default: shared data)")
    p.add_argument("--persons", default=None, help="comma-separated (default: everyone)")
    p.add_argument("--twins", type=int, default=d.count, help="simulated twins per trial")
    p.add_argument("--twin-epochs", type=int, default=d.epochs)
    p.add_argument("--twin-lr", type=float, default=d.lr)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    data = real_data_dir(args.data)
    if not data.is_dir():
        raise SystemExit(f"real recordings not found at {data}: pass --data")
    base = load_base(args.base)
    config = SimToRealConfig(
        twins=TwinConfig(count=args.twins, epochs=args.twin_epochs, lr=args.twin_lr)
    )
    real = load_episodes(data)
    t0 = time.perf_counter()
    try:
        out = run_twin_pairs(
            base,
            real,
            config,
            persons=args.persons.split(",") if args.persons else None,
            on_pair=_log,
        )
    except ValueError as e:
        raise SystemExit(f"{e} in {data}") from None
    for person, means in out["summary"].items():
        print(f"{person}: " + ", ".join(f"{k} {v:.2f}" for k, v in means.items()))
    if args.json:
        record = {
            "bench": "twin_pairs",
            "command": "python bench/twin_pairs.py " + " ".join(sys.argv[1:]),
            "base": str(args.base),
            "config": {"twins": args.twins, "twin_epochs": args.twin_epochs, "lr": args.twin_lr},
            "wall_s": time.perf_counter() - t0,
            "pairs": out["pairs"],
            "summary": out["summary"],
        }
        write_record(args.json, record)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
