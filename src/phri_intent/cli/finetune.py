"""``finetune``: transfer learning of a window LSTM+FC checkpoint to new data."""

from __future__ import annotations

import argparse
from typing import Any

from phri_intent.cli.common import (
    MAX_BLOCKS,
    SEED,
    CLIError,
    add_data_args,
    add_epochs,
    add_no_calibrate,
    add_stride,
    add_threads,
    check_out_file,
    data_for,
    float_in,
    int_in,
    load_model,
    preset_configs,
    set_threads,
)
from phri_intent.cli.train import add_target_arg, calibrated


def cmd_finetune(a: argparse.Namespace) -> None:
    """Transfer learning: freeze the LSTM, fine-tune the FC layers."""
    from phri_intent.data.episode import EpisodeError
    from phri_intent.data.windows import check_intention
    from phri_intent.predict.checkpoint import save_checkpoint
    from phri_intent.training.fit import FinetuneFit, fit
    from phri_intent.training.transfer import (
        finetune_split,
        finetune_train_config,
        finetune_validation,
    )

    set_threads(a.threads)
    check_out_file("--out", a.out)
    _, train_config = preset_configs("--preset", a.preset)
    base = load_model("--model", a.model, lstm_for="finetune")
    episodes = data_for(base, a)
    target = a.target or base.config.target
    if target == "intention":
        try:
            asked = "--target intention" if a.target else f"{a.model} forecasts the intention"
            check_intention(episodes, what=f"{asked} (--data {' '.join(a.data)})")
        except EpisodeError as exc:
            raise CLIError(
                f"{exc}. A model of a real person's intention: keep the sim-pretrained "
                "intention model, or fine-tune it on their path (--target path), see "
                "docs/intention.md"
            ) from exc
    mode, frac = finetune_validation(len(episodes), a.validation, a.val_fraction)
    try:
        train_eps, val_eps = finetune_split(
            episodes, base.layout, mode, frac, val_blocks=a.val_blocks, split_seed=a.split_seed
        )
    except ValueError as exc:
        if mode != "blocks":
            raise
        raise CLIError(f"{exc}; pass --validation episodes") from exc
    if mode == "blocks":
        where = f"{a.val_blocks} block(s) of {frac:.0%} cut from each of {len(episodes)} trials"
    else:
        where = f"{len(val_eps)} of {len(episodes)} episodes held out"
    train_config, freeze = finetune_train_config(
        train_config, freeze=a.freeze, epochs=a.epochs, lr=a.lr, stride=a.stride
    )
    config = FinetuneFit(base, train_config, freeze=freeze, target=target, progress=True)
    result = fit("finetune", train_eps, val_eps, config).details
    model = calibrated(a, result.predictor, val_eps)
    path = save_checkpoint(a.out, model)
    best = result.history[result.best_epoch]
    layers = "FC layers" if freeze == "lstm" else "all layers"
    print(
        f"target {result.predictor.config.target}: fine-tuned the {layers} for "
        f"{train_config.epochs} epochs (lr {train_config.lr:g}) in "
        f"{result.wall_s:.0f} s; validation on {where}: e_RMS {best.val_e_rms_mm:.2f} mm at "
        f"epoch {result.best_epoch} (epoch 0 is the base model); wrote {path}"
    )


def add_finetune_parser(sub: Any) -> None:
    """Register ``finetune``."""
    f = sub.add_parser("finetune", help="transfer learning: freeze the LSTM, fine-tune the FC")
    f.add_argument("--model", required=True, help="window LSTM checkpoint (.pt) to fine-tune")
    add_data_args(f)
    f.add_argument("--out", required=True, help="checkpoint file to write (.pt; required)")
    add_epochs(f, "fine-tuning", "default 20")
    f.add_argument(
        "--lr",
        type=float_in(0.0, 10.0, lo_open=True),
        default=None,
        help="learning rate, > 0 (default 2e-3 with --freeze lstm, 3e-4 with none)",
    )
    f.add_argument("--preset", default="quick", help="training preset for the optimiser settings")
    add_stride(f, "training windows", None, "default 8")
    f.add_argument(
        "--freeze",
        choices=("lstm", "none"),
        default=None,
        help="lstm: the paper's TL (FC layers only); none: every layer (the default, chosen on "
        "the validation blocks of new-shape and new-person folds, docs/results-unseen.md)",
    )
    add_no_calibrate(f, "impedance rollout", "blocks say it does not help)")
    f.add_argument(
        "--validation",
        choices=("auto", "blocks", "episodes"),
        default="auto",
        help="blocks: cut validation blocks out of every trial (all trials train); episodes: "
        "hold whole episodes out; auto: blocks with fewer than 5 episodes",
    )
    f.add_argument(
        "--val-blocks",
        type=int_in(1, MAX_BLOCKS),
        default=2,
        help=f"validation blocks per trial, 1 to {MAX_BLOCKS} (--validation blocks)",
    )
    f.add_argument(
        "--val-fraction",
        type=float_in(0.0, 1.0, lo_open=True, hi_open=True),
        default=None,
        help="share of each trial in its blocks (default 0.25), or of the episodes held out "
        "(default 0.2)",
    )
    f.add_argument(
        "--split-seed", type=SEED, default=0, help="seed of the held-out episodes or blocks"
    )
    add_target_arg(f, "default: the base model's own")
    add_threads(f)
    f.set_defaults(func=cmd_finetune)
