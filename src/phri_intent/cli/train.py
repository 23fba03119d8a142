"""Training commands: ``train`` (window, streaming or ridge)."""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from typing import Any

from phri_intent.cli.common import (
    SEED,
    CLIError,
    add_data_args,
    add_epochs,
    add_no_calibrate,
    add_stride,
    add_threads,
    check_out_file,
    float_in,
    load,
    load_model,
    preset_configs,
    set_threads,
)


def _train_configs(a: argparse.Namespace) -> tuple[Any, Any]:
    flag = "--config" if a.config else "--preset"
    model_config, train_config = preset_configs(flag, a.config or a.preset)
    changes: dict[str, Any] = {}
    if a.epochs is not None:
        changes["epochs"] = a.epochs
    if a.stride is not None:
        changes["stride"] = a.stride
    if a.seed is not None:
        changes["seed"] = a.seed
    if changes:
        train_config = replace(train_config, **changes)
    return model_config, train_config


def _continued(path: str | None, *, streaming: bool) -> Any:
    """The model ``train --from`` continues (None without it); CLIError for another kind."""
    from phri_intent.predict.streaming import StreamingLSTMPredictor
    from phri_intent.predict.window import LSTMPredictor

    if path is None:
        return None
    model = load_model("--from", path)
    kind, what = (StreamingLSTMPredictor, "streaming") if streaming else (LSTMPredictor, "window")
    if not isinstance(model, kind):
        raise CLIError(
            f"--from {path}: holds a {type(model).__name__}, train --mode "
            f"{'streaming' if streaming else 'window'} continues only {what} checkpoints"
        )
    return model


def targeted(a: argparse.Namespace, model_config: Any, train_eps: list[Any]) -> Any:
    """``model_config`` for ``--target`` (None: the config's own); CLIError naming the flag."""
    from phri_intent.data.episode import EpisodeError
    from phri_intent.training.target import with_target

    target = a.target or model_config.target
    if target == model_config.target == "path":
        return model_config
    try:
        return with_target(
            model_config, target, train_eps, what=f"--target {target} (--data {' '.join(a.data)})"
        )
    except EpisodeError as exc:
        raise CLIError(str(exc)) from exc


def cmd_train(a: argparse.Namespace) -> None:
    """Train a predictor on datasets, CSV logs or bags."""
    from phri_intent.data.layout import FeatureLayout
    from phri_intent.data.windows import split_by_episode
    from phri_intent.predict.checkpoint import save_checkpoint

    set_threads(a.threads)
    check_out_file("--out", a.out)
    layout = FeatureLayout()
    episodes = load(
        a.data, min_length=layout.window + layout.horizon, allow_implausible=a.allow_implausible
    )
    tr, va, _ = split_by_episode(len(episodes), val_fraction=a.val_fraction, seed=a.split_seed)
    train_eps = [episodes[i] for i in tr]
    val_eps = [episodes[i] for i in va]
    if not val_eps:
        print("warning: no validation episode: the last epoch is kept", file=sys.stderr)
    model_config, train_config = _train_configs(a)
    if (a.target or model_config.target) == "intention" and a.mode != "window":
        what = "--target intention" if a.target else f"{a.config} (target = 'intention')"
        raise CLIError(f"{what} trains the window model only, not --mode {a.mode}")
    if a.from_model:
        model_config = None  # continuing: the checkpoint's own architecture (and target)
        if a.target is not None:
            raise CLIError(
                "--target with --from: a continued model keeps its checkpoint's target; "
                "fine-tune it to another with `phri-intent finetune --target`"
            )
    elif a.mode == "window":
        model_config = targeted(a, model_config, train_eps)
    result: Any
    if a.mode == "ridge":
        _train_ridge(a, train_eps, val_eps, layout)
        return
    from phri_intent.training.fit import StreamingFit, WindowFit, fit

    config: StreamingFit | WindowFit
    if a.mode == "streaming":
        from phri_intent.predict.config import StreamingConfig

        config = StreamingFit(
            None if model_config is None else StreamingConfig.from_model_config(model_config),
            train_config,
            init=_continued(a.from_model, streaming=True),
            progress=True,
        )
    else:
        config = WindowFit(
            model_config,
            train_config,
            init=_continued(a.from_model, streaming=False),
            init_source=a.from_model,
            progress=True,
        )
    result = fit(a.mode, train_eps, val_eps, config, layout=layout).details
    model = result.predictor if a.mode == "streaming" else calibrated(a, result.predictor, val_eps)
    path = save_checkpoint(a.out, model)
    best = result.history[result.best_epoch]
    print(
        f"target {getattr(model.config, 'target', 'path')}: trained on {len(train_eps)} "
        f"episodes, validated on {len(val_eps)}; best epoch "
        f"{result.best_epoch}/{len(result.history) - 1} (val e_RMS {best.val_e_rms_mm:.2f} mm) "
        f"in {result.wall_s:.0f} s; wrote {path}"
    )


def calibrated(a: argparse.Namespace, model: Any, val_eps: list[Any]) -> Any:
    """``model`` with its residual calibrated on the validation episodes (unless disabled).

    Prints the validation e_RMS per horizon of the physical base, the raw and the calibrated
    model, and a warning where the model does not beat its base.
    """
    from phri_intent.predict.calibrate import calibrate_on_episodes

    if not getattr(a, "calibrate", True):
        return model
    out, cal = calibrate_on_episodes(model, val_eps)
    if cal is None:
        return model
    rows = ", ".join(
        f"H{h} {cal.base_mm[h]:.2f} / {cal.raw_mm[h]:.2f} / {cal.calibrated_mm[h]:.2f}"
        for h in cal.base_mm
    )
    print(
        f"validation e_RMS (mm), base rollout / model / calibrated: {rows}; residual weight "
        f"per step {cal.gain.min():.2f}-{cal.gain.max():.2f}",
        file=sys.stderr,
    )
    worse = [h for h in cal.base_mm if cal.calibrated_mm[h] > cal.base_mm[h]]
    if worse:
        print(
            f"warning: on validation the model does not beat its physical base at "
            f"H{', H'.join(map(str, worse))}; consider `phri-intent sim-base` + `finetune`, or "
            "the base alone (`--baseline impedance`)",
            file=sys.stderr,
        )
    return out


def _train_ridge(
    a: argparse.Namespace, train_eps: list[Any], val_eps: list[Any], layout: Any
) -> None:
    """``train --mode ridge``: the linear residual over the impedance rollout."""
    from phri_intent.predict.checkpoint import save_checkpoint
    from phri_intent.training.fit import RidgeFitConfig
    from phri_intent.training.fit import fit as fit_predictor

    if a.from_model:
        raise CLIError("--from continues an LSTM; a ridge model is refitted from scratch")
    t0 = time.perf_counter()
    config = RidgeFitConfig(stride=2 if a.stride is None else a.stride)
    fit = fit_predictor("ridge", train_eps, val_eps, config, layout=layout).details
    path = save_checkpoint(a.out, calibrated(a, fit.predictor, val_eps))
    alpha = fit.predictor.config.alpha
    msg = f"fitted the linear residual on {len(train_eps)} episodes (alpha {alpha:g}"
    if fit.val_horizons_mm:
        base = fit.base_val_e_rms_mm
        vs = ", ".join(f"H{h} {v:.2f} vs {base[h]:.2f}" for h, v in fit.val_horizons_mm.items())
        msg += f", chosen on {len(val_eps)} validation episodes; e_RMS mm vs the rollout: {vs}"
    print(f"{msg}) in {time.perf_counter() - t0:.1f} s; wrote {path}")


def add_target_arg(p: Any, default: str) -> None:
    """Register ``--target path|intention`` (the checkpoint records it)."""
    p.add_argument(
        "--target",
        choices=("path", "intention"),
        default=None,
        help=f"what the model forecasts; {default}; intention: the person's hidden "
        "intention x_ref_h, over eq. 12 inverted (x + u_h / K_h, K_h fitted on the data): "
        "only data that hold it (simulated people; a real log is an error)",
    )


def add_train_parser(sub: Any) -> None:
    """Register ``train``."""
    t = sub.add_parser("train", help="train the LSTM+FC predictor")
    add_data_args(t)
    t.add_argument("--out", required=True, help="checkpoint file to write (.pt; required)")
    t.add_argument("--preset", default="quick", help="training preset: paper or quick")
    t.add_argument(
        "--config",
        default=None,
        help="TOML with [model] and [train] (e.g. from tune --best; default: --preset)",
    )
    add_epochs(t, "training", "default: the preset's; quick 12, paper 25")
    add_stride(t, "training windows", None, "8 ms each; default: the preset's, 2 for --mode ridge")
    t.add_argument(
        "--seed",
        type=SEED,
        default=None,
        help="seed of the weights, shuffling and augmentation (default: the preset's, 0)",
    )
    t.add_argument(
        "--from",
        dest="from_model",
        default=None,
        help="continue training this checkpoint (.pt; default: start from scratch)",
    )
    t.add_argument(
        "--mode",
        choices=("window", "streaming", "ridge"),
        default="window",
        help="window: the LSTM+FC; streaming: the streaming LSTM; ridge: the linear residual "
        "over the impedance rollout (closed form, seconds; the floor a deeper model must clear)",
    )
    t.add_argument(
        "--val-fraction",
        type=float_in(0.0, 1.0, hi_open=True),
        default=0.2,
        help="share of the episodes kept for validation, in [0, 1)",
    )
    t.add_argument(
        "--split-seed", type=SEED, default=0, help="seed of the train / validation split"
    )
    add_target_arg(t, "path (the default): the measured positions, eq. 14")
    add_no_calibrate(t, "physical base", "episodes say it does not help; window and ridge modes)")
    add_threads(t)
    t.set_defaults(func=cmd_train)
