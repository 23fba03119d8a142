"""How far fine-tuning a sim-pretrained model can go on a real trial: fitted on the trial itself.

A reference point for the sim-to-real bench (docs/results-sim-to-real.md), the protocol of
:func:`phri_intent.experiment.protocols.headroom.finetune_headroom`: the bench's fine-tuning recipes
and its real-only model trained and scored **on the same trial** (in-sample). They bound
what more or better fine-tuning data could buy; they are not results.

    python bench/sim_to_real.py --save-base base.pt --json run.json   # or phri-intent sim-base
    python bench/finetune_headroom.py --base base.pt --json bench/results/finetune_headroom.json
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import torch

from phri_intent.data.io import load_episodes
from phri_intent.experiment.protocols.headroom import FINETUNE_ROWS, finetune_headroom
from phri_intent.experiment.protocols.sim_to_real import SimToRealConfig, load_base
from phri_intent.records import write_record
from shared_data import person_means, real_data_dir


def _print_trial(trial: dict[str, Any]) -> None:
    h50 = trial["e_rms_h50_mm"]
    print(trial["trial"] + ": " + ", ".join(f"{k} {v:.2f}" for k, v in h50.items()))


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
    t0 = time.perf_counter()
    trials = finetune_headroom(base, load_episodes(data), SimToRealConfig(), _print_trial)
    summary = person_means(trials, FINETUNE_ROWS)
    if args.json:
        record = {
            "bench": "finetune_headroom",
            "command": "python bench/finetune_headroom.py " + " ".join(sys.argv[1:]),
            "base": str(args.base),
            "wall_s": time.perf_counter() - t0,
            "trials": trials,
            "summary": summary,
        }
        write_record(args.json, record)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
