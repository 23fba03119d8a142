r"""Predictions on unseen trials: folds of new path shapes, new persons and single trials.

Runs :func:`phri_intent.experiment.protocols.real_cv.run_protocol` over the real recordings with the
physical baselines, the linear residual, the LSTM trained on real trials only and, per
pre-trained base given with ``--base LABEL=PATH`` (e.g. from ``phri-intent sim-base``), its
two fine-tunings; picks the learned row with the lowest validation error on the new-shape
and new-person folds; writes the record and a markdown page.

    python bench/unseen_trials.py --base sim=base.pt \\
        --json bench/results/unseen_trials.json --md docs/results-unseen.md

``--from-json RECORD --md PAGE`` re-renders a page from an earlier record.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
import time
from pathlib import Path
from typing import Any

import torch

from phri_intent.data.io import load_episodes
from phri_intent.experiment.protocols.real_cv import (
    FOLD_KINDS,
    CVConfig,
    default_recipes,
    protocol_record,
    run_protocol,
)
from phri_intent.experiment.protocols.sim_to_real import load_base
from phri_intent.records import write_record
from phri_intent.report.cv import render_unseen
from phri_intent.report.notes import NOTES_MARK, preserved_notes
from shared_data import real_data_dir


def _base(text: str) -> tuple[str, str]:
    label, sep, path = text.partition("=")
    if not sep or not label or not path:
        raise argparse.ArgumentTypeError(f"--base takes LABEL=PATH, got {text!r}")
    return label, path


def main(argv: list[str] | None = None) -> int:
    """Run the protocol (or re-render a record) and write JSON / markdown."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default=None, help="folder of real trials (default: shared data)")
    p.add_argument("--base", type=_base, action="append", default=[], help="LABEL=checkpoint")
    p.add_argument("--kinds", nargs="+", default=list(FOLD_KINDS), choices=FOLD_KINDS)
    p.add_argument("--preset", default=CVConfig.preset, help="preset of the real-only LSTM")
    p.add_argument("--scratch-epochs", type=int, default=CVConfig.scratch_epochs)
    p.add_argument("--finetune-epochs", type=int, default=CVConfig.finetune_epochs)
    p.add_argument("--eval-stride", type=int, default=CVConfig.eval_stride)
    p.add_argument(
        "--scratch-bases",
        nargs="*",
        default=[],
        help="also real-only LSTMs over these bases (e.g. constant-velocity)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json", default=None, help="record to write")
    p.add_argument("--md", default=None, help="markdown page to write")
    p.add_argument("--from-json", default=None, help="re-render this record")
    args = p.parse_args(argv)
    if args.from_json:
        record = json.loads(Path(args.from_json).read_text())
    else:
        torch.set_num_threads(args.threads)
        data = real_data_dir(args.data)
        if not data.is_dir():
            raise SystemExit(f"real recordings not found at {data}: pass --data")
        real = load_episodes(data)
        config = CVConfig(
            preset=args.preset,
            scratch_epochs=args.scratch_epochs,
            finetune_epochs=args.finetune_epochs,
            eval_stride=args.eval_stride,
            seed=args.seed,
        )
        bases = {label: load_base(path) for label, path in args.base}
        recipes = default_recipes(config, bases, scratch_bases=args.scratch_bases)
        t0 = time.perf_counter()

        def progress(i: int, n: int, fold: Any) -> None:
            print(
                f"[{time.perf_counter() - t0:6.0f} s] fold {i + 1}/{n}: {fold.kind}: {fold.name}",
                file=sys.stderr,
                flush=True,
            )

        results = run_protocol(real, recipes, config, kinds=args.kinds, progress=progress)
        head = {
            "bench": "unseen_trials",
            "command": "python bench/unseen_trials.py " + " ".join(argv or sys.argv[1:]),
            "date": dt.date.today().isoformat(),
            "wall_min": (time.perf_counter() - t0) / 60,
        }
        record = protocol_record(results, recipes, config, head=head, bases=dict(args.base))
        if args.json:
            write_record(args.json, record)
    page = render_unseen(record)
    if args.md:
        md = Path(args.md)
        # Hand-written notes after the mark survive a regeneration of the page.
        notes = preserved_notes(md)
        md.write_text(page + "\n\n" + NOTES_MARK + notes.rstrip("\n") + "\n")
    else:
        print(page)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
