"""Choose the twins' recipe on pairs of real trials: train on one, score on another.

The ``sim+twin`` row of the sim-to-real bench (docs/results-sim-to-real.md) cannot pick its
epoch on the validation blocks of its training trials, because its twins run those very
paths. Its recipe (number of twins, epochs, learning rate) is chosen here instead: for
every ordered pair (j, i) of one person's trials, each learned row is trained on trial j
alone (the twin row on trial j plus its twins, :func:`simulate_twins`), with the last
epoch kept, and scored on trial i. Inside a fold of the sim-to-real bench, these are the
pairs of its training trials: over all folds, every pair is one fold's inner pair, and no
fold's held-out trial is scored by a model of that fold.

    python bench/twin_pairs.py --base base.pt --json bench/results/twin_pairs.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import torch

from phri_intent.data.io import load_episodes
from phri_intent.experiment.sim_to_real import (
    SimToRealConfig,
    fit_learned_rows,
    load_base,
    simulate_twins,
)
from phri_intent.predict.baselines import make_baseline
from phri_intent.predict.evaluate import evaluate
from shared_data import person_means, real_data_dir

ROWS = ("sim+ft-fc", "sim+ft-all", "sim+twin", "real-only", "sim-only", "constant-velocity")


def main(argv: list[str] | None = None) -> int:
    """Train on each trial, score on each other trial of the person; print; optionally JSON."""
    d = SimToRealConfig()
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--base", required=True, help="sim-pretrained checkpoint (sim-base, bench)")
    p.add_argument("--data", default=None, help="folder of real trials (default: shared data)")
    p.add_argument("--persons", default=None, help="comma-separated (default: everyone)")
    p.add_argument("--twins", type=int, default=d.twins, help="simulated twins per trial")
    p.add_argument("--twin-epochs", type=int, default=d.twin_epochs)
    p.add_argument("--twin-lr", type=float, default=d.twin_lr)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    data = real_data_dir(args.data)
    if not data.is_dir():
        raise SystemExit(f"real recordings not found at {data}: pass --data")
    base = load_base(args.base)
    config = SimToRealConfig(twins=args.twins, twin_epochs=args.twin_epochs, twin_lr=args.twin_lr)
    cv = make_baseline("constant-velocity", base.layout)
    real = load_episodes(data)
    persons = args.persons.split(",") if args.persons else sorted({e.meta.subject for e in real})
    t0 = time.perf_counter()
    pairs: list[dict[str, Any]] = []
    for person in persons:
        trials = [e for e in real if e.meta.subject == person]
        if len(trials) < 2:
            raise SystemExit(f"person {person!r} has {len(trials)} trial(s) in {data}: needs 2")
        for train in trials:
            twins = simulate_twins(train, config)
            learned, _, _ = fit_learned_rows(base, [train], [], config, twins)
            models: dict[str, Any] = {**learned, "sim-only": base, "constant-velocity": cv}
            for test in trials:
                if test is train:
                    continue
                h50 = {r: float(evaluate(models[r], [test]).e_rms(50)[0]) for r in ROWS}
                pairs.append(
                    {
                        "person": person,
                        "train": train.meta.episode_id,
                        "test": test.meta.episode_id,
                        "twins": len(twins),
                        "e_rms_h50_mm": h50,
                    }
                )
                print(
                    f"{train.meta.episode_id} -> {test.meta.episode_id}: "
                    + ", ".join(f"{k} {v:.2f}" for k, v in h50.items()),
                    flush=True,
                )
    summary = person_means(pairs, ROWS, persons)
    if args.json:
        record = {
            "bench": "twin_pairs",
            "command": "python bench/twin_pairs.py " + " ".join(sys.argv[1:]),
            "base": str(args.base),
            "config": {"twins": args.twins, "twin_epochs": args.twin_epochs, "lr": args.twin_lr},
            "wall_s": time.perf_counter() - t0,
            "pairs": pairs,
            "summary": summary,
        }
        Path(args.json).write_text(json.dumps(record, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
