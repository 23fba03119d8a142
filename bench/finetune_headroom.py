"""How far fine-tuning a sim-pretrained model can go on a real trial: fitted on the trial itself.

A reference point for the sim-to-real bench (docs/results-sim-to-real.md). For each real
trial, the bench's fine-tuning recipes (FC head only, and all layers) and its real-only
model are trained **on that very trial** (in-sample, last epoch kept) and scored on it.
No held-out score can honestly beat these, so they bound what more or better fine-tuning
data could buy with a given pre-trained model. They are not results: the held-out rows of
the sim-to-real bench are.

    python bench/sim_to_real.py --save-base base.pt --json run.json   # or phri-intent sim-base
    python bench/finetune_headroom.py --base base.pt --json bench/results/finetune_headroom.json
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
from phri_intent.experiment.sim_to_real import SimToRealConfig, fit_learned_rows, load_base
from phri_intent.predict.baselines import make_baseline
from phri_intent.predict.evaluate import evaluate
from shared_data import person_means, real_data_dir

#: The sim-to-real bench's learned rows, and their names here.
IN_SAMPLE = {"sim+ft-fc": "ft-fc", "sim+ft-all": "ft-all", "real-only": "real-only"}
ROWS = ("in-sample ft-fc", "in-sample ft-all", "in-sample real-only", "sim-only", "cv")


def main(argv: list[str] | None = None) -> int:
    """Fit and score each trial on itself; print per trial and person; optionally JSON."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--base", required=True, help="sim-pretrained checkpoint (sim-base, bench)")
    p.add_argument("--data", default=None, help="folder of real trials (default: shared data)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    data = real_data_dir(args.data)
    if not data.is_dir():
        raise SystemExit(f"real recordings not found at {data}: pass --data")
    base = load_base(args.base)
    cfg = SimToRealConfig()  # the sim-to-real bench's recipes
    cv = make_baseline("constant-velocity", base.layout)
    t0 = time.perf_counter()
    trials: list[dict[str, Any]] = []
    for ep in load_episodes(data):
        learned, _, _ = fit_learned_rows(base, [ep], [], cfg)  # in-sample: last epoch kept
        models: dict[str, Any] = {"sim-only": base, "cv": cv}
        models.update({f"in-sample {IN_SAMPLE[row]}": m for row, m in learned.items()})
        h50 = {row: float(evaluate(models[row], [ep]).e_rms(50)[0]) for row in ROWS}
        trials.append({"person": ep.meta.subject, "trial": ep.meta.episode_id, "e_rms_h50_mm": h50})
        print(ep.meta.episode_id + ": " + ", ".join(f"{k} {v:.2f}" for k, v in h50.items()))
    summary = person_means(trials, ROWS)
    if args.json:
        record = {
            "bench": "finetune_headroom",
            "command": "python bench/finetune_headroom.py " + " ".join(sys.argv[1:]),
            "base": str(args.base),
            "wall_s": time.perf_counter() - t0,
            "trials": trials,
            "summary": summary,
        }
        Path(args.json).write_text(json.dumps(record, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
