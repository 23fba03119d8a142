"""The LSTM+FC predictor on the real UR5 recordings, cross-validated by trial.

Leave-one-trial-out over the 8 real trials of ``<shared data>/real``: for each held-out
trial the model is trained on the other trials only (one of them, the next trial of the
list, held back for validation unless ``--val none``), the normaliser is fitted on the
training trials only, and the held-out trial is scored at H = 5, 10, 20, 50 (eq. 14)
together with every baseline. With ``--tl`` the fold's model is also fine-tuned (FC head
only, paper II-D) on the first half of the held-out trial and scored, with the un-tuned
model and the baselines, on its second half: the analogue of the paper's M_TL column.

    python bench/real_data.py --epochs 30 --tl --json bench_real.json --md docs/results-real.md
    python bench/real_data.py --render bench_real.json --md docs/results-real.md

The markdown keeps whatever follows the line ``<!-- notes -->`` in an existing file.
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
from phri_intent.experiment.protocols.real_data import (
    OverrideError,
    TrialCVConfig,
    run_trial_cv,
    trial_configs,
    trial_cv_record,
)
from phri_intent.metrics import HORIZONS
from phri_intent.records import write_record
from phri_intent.report.notes import preserved_notes
from phri_intent.report.real_data import render_real_data
from shared_data import real_data_dir


def _print_fold(fold: dict[str, Any], per_trial: dict[str, list[dict[str, Any]]]) -> None:
    cv = per_trial["constant-velocity"][-1]["e_rms_mm"]
    lm = per_trial["lstm"][-1]["e_rms_mm"]
    print(
        f"[{time.strftime('%H:%M:%S')}] fold {fold['test']}: lstm H20 {lm['20']:.3f} H50 "
        f"{lm['50']:.3f} mm | constant-velocity H20 {cv['20']:.3f} H50 {cv['50']:.3f} mm "
        f"(best epoch {fold['best_epoch']}, {fold['train_wall_s']:.0f} s)",
        file=sys.stderr,
        flush=True,
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Cross-validate by trial (:mod:`~phri_intent.experiment.protocols.real_data`); the record."""
    torch.set_num_threads(args.threads)
    data = real_data_dir(args.data)
    if not data.is_dir():
        raise SystemExit(
            f"real recordings not found at {data}: pass --data or set PHRI_SHARED_DATA to the "
            "shared data folder holding real/<subject>/trial_N"
        )
    episodes = load_episodes(data)
    try:
        model_config, train_config = trial_configs(
            args.preset, epochs=args.epochs, stride=args.stride, overrides=args.set
        )
    except OverrideError as exc:
        raise SystemExit(str(exc)) from exc
    config = TrialCVConfig(
        val=args.val,
        folds=None if args.folds is None else tuple(int(i) for i in args.folds.split(",")),
        eval_stride=args.eval_stride,
        tl=args.tl,
        tl_epochs=args.tl_epochs,
    )
    result = run_trial_cv(
        episodes,
        model_config,
        train_config,
        config,
        progress=args.progress,
        on_fold=_print_fold,
    )
    head = {
        "bench": "real_data",
        "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
        "created_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "data": str(data),
    }
    return trial_cv_record(
        result, episodes, model_config, train_config, config, head=head, threads=args.threads
    )


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, run the cross-validation, write JSON / markdown."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default=None, help="folder of real trials (default: shared data)")
    p.add_argument("--preset", default="quick", help="paper, quick, or a TOML file")
    p.add_argument("--epochs", type=int, default=None, help="override the preset's epochs")
    p.add_argument("--stride", type=int, default=None, help="override the training stride")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="TABLE.KEY=VALUE",
        help="override a preset field, e.g. train.lr=5e-3 or model.ref_origin='ref_T'",
    )
    p.add_argument("--val", choices=("next", "none"), default="next")
    p.add_argument("--folds", default=None, help="comma-separated held-out trial indices")
    p.add_argument("--eval-stride", type=int, default=1)
    p.add_argument("--tl", action="store_true", help="also fine-tune on half the held-out trial")
    p.add_argument("--tl-epochs", type=int, default=5)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--progress", action="store_true")
    p.add_argument("--json", default=None, help="write the JSON record here")
    p.add_argument("--md", default=None, help="write the markdown page here")
    p.add_argument(
        "--render", default=None, metavar="JSON", help="only re-render --md from a JSON record"
    )
    args = p.parse_args(argv)
    if args.render:
        record = json.loads(Path(args.render).read_text())
    else:
        record = run(args)
    if args.json and not args.render:
        write_record(args.json, record)
    if args.md:
        md = Path(args.md)
        md.write_text(render_real_data(record, preserved_notes(md)))
    s = record["summary"]
    for name in ("lstm", "constant-velocity"):
        hz = s[name]["horizons"]
        print(name, " ".join(f"H{h} {hz[str(h)]['e_rms_mm']:.3f}" for h in HORIZONS))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
