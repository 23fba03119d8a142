"""The ``phri-intent`` command: a thin argparse front end over the library.

Every command parses its arguments, builds configs, calls one library function and prints
where it wrote what. Errors of the user's making (bad names, bad files) are printed as one
line and exit with status 2; nothing half-written is left behind.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from phri_intent.predict.baselines import BASELINES

HORIZONS = (5, 10, 20, 50)


class CLIError(Exception):
    """A user error: printed without a traceback, exit status 2."""


def _set_threads(n: int | None) -> None:
    import torch

    if n is not None:
        if n < 1:
            raise CLIError(f"--threads must be >= 1, got {n}")
        torch.set_num_threads(n)


def _check_out_file(flag: str, path: str | Path, suffix: str | None = None) -> Path:
    """An output file path that can be written: not a folder, right suffix (else CLIError).

    Checked before any long work, so a bad ``--out`` fails at once.
    """
    out = Path(path)
    if out.is_dir():
        raise CLIError(f"{flag} {out} is an existing folder; expected a file path")
    if suffix is not None and out.suffix != suffix:
        raise CLIError(f"{flag} must end in {suffix}, got {out}")
    if out.parent.exists() and not out.parent.is_dir():
        raise CLIError(f"{flag} {out}: its parent {out.parent} is not a folder")
    return out


def _load(
    paths: Sequence[str], *, min_length: int | None = None, allow_implausible: bool = False
) -> list[Any]:
    from phri_intent.data.io import load_with_report

    report = load_with_report(
        list(paths),
        min_length=min_length,
        on_short="skip",
        allow_implausible=allow_implausible,
    )
    for s in report.skipped:
        print(f"skipped {s}", file=sys.stderr)
    if not report.episodes:
        raise CLIError(f"no usable episodes in {', '.join(paths)}")
    return list(report.episodes)


def _progress_bar(desc: str) -> tuple[Callable[[int, int], None], Callable[[], None]]:
    from tqdm import tqdm

    bar = tqdm(total=0, desc=desc, unit="step", file=sys.stderr, leave=False)

    def update(done: int, total: int) -> None:
        if bar.total != total:
            bar.reset(total=total)
        bar.n = done
        bar.refresh()

    return update, bar.close


# ---------------------------------------------------------------- simulate
def _obstacle_size(text: str) -> tuple[float, float]:
    """``small``, ``wide`` or ``LOW,HIGH`` (m) of --obstacle-size; CLIError if neither."""
    from phri_intent.tasks import OBSTACLE_SIZE, WIDE_OBSTACLE_SIZE, check_obstacle_size

    named = {"small": OBSTACLE_SIZE, "wide": WIDE_OBSTACLE_SIZE}
    if text in named:
        return named[text]
    try:
        lo, hi = (float(v) for v in text.split(","))
        check_obstacle_size((lo, hi))
    except ValueError:
        raise CLIError(
            f"--obstacle-size must be small, wide or LOW,HIGH in m with 0 < LOW <= HIGH <= 1, "
            f"got {text!r}"
        ) from None
    return lo, hi


def _arbitration(policy: str | None) -> Any:
    """The ArbitrationConfig of --alpha-policy (None: the controller's fixed alpha)."""
    if policy is None:
        return None
    from phri_intent.control import ArbitrationConfig

    try:
        return ArbitrationConfig(policy=policy)
    except ValueError as exc:
        raise CLIError(f"--alpha-policy: {exc}") from None


def cmd_simulate(a: argparse.Namespace) -> None:
    """Simulate episodes and write them as a dataset."""
    from phri_intent.data.storage import save_dataset
    from phri_intent.operator import SubjectProfile
    from phri_intent.sim import SimConfig, simulate

    _set_threads(a.threads)
    subject: str | SubjectProfile = a.subject
    if a.subject.endswith(".toml"):
        subject = SubjectProfile.from_toml(a.subject)
    cfg = SimConfig(
        trajectory=a.trajectory,
        subject=subject,
        controller=a.controller,
        obj=a.object,
        episodes=a.episodes,
        seed=a.seed,
        obstacle_size=_obstacle_size(a.obstacle_size),
        round_trip=a.round_trip,
        arbitration=_arbitration(a.alpha_policy),
    )
    predictor = None
    if a.model:
        from phri_intent.predict.checkpoint import load_predictor

        predictor = load_predictor(a.model)
    out = Path(a.out)
    if out.exists() and not out.is_dir():
        raise CLIError(f"--out {out} is an existing file; expected a dataset folder")
    if out.exists() and any(out.iterdir()) and not a.force:
        raise CLIError(f"{out} exists and is not empty; pass --force to replace it")
    extra: dict[str, Any] = {"simulate": {k: v for k, v in vars(a).items() if k != "func"}}
    robots = None
    if a.random_robots:
        from phri_intent.experiment.sim_to_real import random_robots

        if a.controller != "cgt":
            raise CLIError(
                "--random-robots draws each episode's controller (CGT or MG) itself; "
                f"leave --controller at cgt (got {a.controller!r})"
            )
        robots = random_robots(a.episodes, seed=a.seed)
        extra["robots"] = [vars(r).copy() for r in robots]
    label = "random robots" if robots else a.controller
    update, close = _progress_bar(f"simulate {a.trajectory}/{a.subject}/{label}")
    t0 = time.perf_counter()
    try:
        if robots is None:
            episodes = simulate(cfg, predictor, progress=update)
        else:
            from dataclasses import replace

            from phri_intent.sim import simulate_many

            configs = [
                replace(cfg, episodes=1, seed=a.seed * 1000 + i, **r.sim_kwargs())
                for i, r in enumerate(robots)
            ]
            sims = simulate_many(configs, predictor, progress=update)
            episodes = [r.log(ep) for r, ep in zip(robots, sims, strict=True)]
    finally:
        close()
    wall = time.perf_counter() - t0
    path = save_dataset(episodes, out, overwrite=a.force, extra_meta=extra)
    sim_s = sum(ep.duration for ep in episodes)
    print(
        f"wrote {len(episodes)} episodes ({sim_s:.0f} s of robot time, simulated in "
        f"{wall:.1f} s) to {path}"
    )


# ---------------------------------------------------------------- train
def _train_configs(a: argparse.Namespace) -> tuple[Any, Any]:
    from phri_intent.predict.train import load_preset

    model_config, train_config = load_preset(a.config or a.preset)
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


def cmd_train(a: argparse.Namespace) -> None:
    """Train a predictor on datasets, CSV logs or bags."""
    from phri_intent.data.layout import FeatureLayout
    from phri_intent.data.windows import split_by_episode
    from phri_intent.predict.checkpoint import save_checkpoint

    _set_threads(a.threads)
    _check_out_file("--out", a.out)
    layout = FeatureLayout()
    episodes = _load(
        a.data, min_length=layout.window + layout.horizon, allow_implausible=a.allow_implausible
    )
    tr, va, _ = split_by_episode(len(episodes), val_fraction=a.val_fraction, seed=a.split_seed)
    train_eps = [episodes[i] for i in tr]
    val_eps = [episodes[i] for i in va]
    if not val_eps:
        print("warning: no validation episode: the last epoch is kept", file=sys.stderr)
    model_config, train_config = _train_configs(a)
    if a.from_model:
        model_config = None  # continuing: the checkpoint's own architecture
    init = a.from_model  # a checkpoint path: training continues from its weights
    result: Any
    if a.mode == "ridge":
        _train_ridge(a, train_eps, val_eps, layout)
        return
    if a.mode == "streaming":
        from phri_intent.predict.streaming import StreamingConfig, train_streaming

        result = train_streaming(
            train_eps,
            val_eps,
            config=None
            if model_config is None
            else StreamingConfig.from_model_config(model_config),
            train_config=train_config,
            layout=layout,
            init=init,
            progress=True,
        )
    else:
        from phri_intent.predict.train import train_model

        result = train_model(
            train_eps,
            val_eps,
            model_config=model_config,
            train_config=train_config,
            layout=layout,
            init=init,
            progress=True,
        )
    model = result.predictor if a.mode == "streaming" else _calibrated(a, result.predictor, val_eps)
    path = save_checkpoint(a.out, model)
    best = result.history[result.best_epoch]
    print(
        f"trained on {len(train_eps)} episodes, validated on {len(val_eps)}; best epoch "
        f"{result.best_epoch}/{len(result.history) - 1} (val e_RMS {best.val_e_rms_mm:.2f} mm) "
        f"in {result.wall_s:.0f} s; wrote {path}"
    )


def _calibrated(a: argparse.Namespace, model: Any, val_eps: list[Any]) -> Any:
    """``model`` with its residual calibrated on the validation episodes (unless disabled).

    Prints the validation e_RMS per horizon of the physical base, the raw and the calibrated
    model, and a warning where the model does not beat its base.
    """
    from phri_intent.data.windows import make_windows
    from phri_intent.predict.calibrate import calibrate_residual, has_residual

    if not getattr(a, "calibrate", True) or not val_eps or not has_residual(model):
        return model
    windows = make_windows(val_eps, model.layout, stride=2)
    if len(windows) == 0:
        return model
    out, cal = calibrate_residual(model, windows)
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
    from phri_intent.predict.ridge import fit_ridge

    if a.from_model:
        raise CLIError("--from continues an LSTM; a ridge model is refitted from scratch")
    t0 = time.perf_counter()
    fit = fit_ridge(
        train_eps, val_eps or None, layout=layout, stride=2 if a.stride is None else a.stride
    )
    path = save_checkpoint(a.out, _calibrated(a, fit.predictor, val_eps))
    alpha = fit.predictor.config.alpha
    msg = f"fitted the linear residual on {len(train_eps)} episodes (alpha {alpha:g}"
    if fit.val_horizons_mm:
        base = fit.base_val_e_rms_mm
        vs = ", ".join(f"H{h} {v:.2f} vs {base[h]:.2f}" for h, v in fit.val_horizons_mm.items())
        msg += f", chosen on {len(val_eps)} validation episodes; e_RMS mm vs the rollout: {vs}"
    print(f"{msg}) in {time.perf_counter() - t0:.1f} s; wrote {path}")


# ---------------------------------------------------------------- evaluate / predict
def _predictor(a: argparse.Namespace) -> Any:
    if a.model:
        from phri_intent.predict.checkpoint import load_predictor

        predictor = load_predictor(a.model)
    else:
        from phri_intent.data.layout import FeatureLayout
        from phri_intent.predict.baselines import make_baseline

        predictor = make_baseline(a.baseline, FeatureLayout())
    if getattr(a, "memory", None):
        from phri_intent.predict.memory import TaskMemory, check_fitted_on, with_memory

        memory = TaskMemory.load(a.memory)
        check_fitted_on(memory, predictor, str(a.memory))
        predictor = with_memory(predictor, memory)
    return predictor


def _data_for(predictor: Any, a: argparse.Namespace) -> list[Any]:
    """The episodes of ``--data``, checked against the predictor's sample period."""
    from phri_intent.data.plausibility import check_period

    lay = predictor.layout
    episodes = _load(
        a.data, min_length=lay.window + lay.horizon, allow_implausible=a.allow_implausible
    )
    span = lay.window * lay.dt
    what = f"{a.model or predictor.name} (window k={lay.window} samples = {span:g} s)"
    check_period(episodes, lay.dt, what=what)
    return episodes


def cmd_memory(a: argparse.Namespace) -> None:
    """Fit a task memory: the predictor's errors over a person's own trials."""
    from phri_intent.data.windows import split_validation
    from phri_intent.predict.memory import RADII, TaskMemory, cross_fit
    from phri_intent.predict.transfer import FINETUNE_VAL_BLOCKS, FINETUNE_VAL_FRACTION

    _set_threads(a.threads)
    out = _check_out_file("--out", a.out, ".npz")
    predictor = _predictor(a)
    lay = predictor.layout
    episodes = _data_for(predictor, a)
    t0 = time.perf_counter()
    how = ""
    if a.radius == "auto" and len(episodes) >= 2:
        try:
            # The blocks `finetune` validates on by default: unseen by the model too.
            _, blocks = split_validation(episodes, FINETUNE_VAL_FRACTION, lay, FINETUNE_VAL_BLOCKS)
        except ValueError as exc:
            raise CLIError(f"{exc}; pass --radius R (m)") from exc
        memory, score = cross_fit(
            predictor, episodes, blocks, radii=RADII, k=a.k, tau=a.tau, stride=a.stride
        )
        how = f", chosen among {list(RADII)} m by cross-fitting ({score:.2f} mm at H{lay.horizon})"
    else:
        try:
            radius = RADII[0] if a.radius == "auto" else float(a.radius)
        except ValueError as exc:
            raise CLIError(f"--radius must be 'auto' or a distance in m, got {a.radius!r}") from exc
        memory = TaskMemory.fit(
            predictor, episodes, stride=a.stride, k=a.k, tau=a.tau, radius=radius
        )
        if a.radius == "auto":
            how = " (one episode: nothing to cross-fit, the default radius)"
    memory.save(out)
    print(
        f"stored {len(memory)} states of {len(episodes)} episodes with the errors of "
        f"{predictor.name!r} in {time.perf_counter() - t0:.1f} s (k {memory.k}, tau "
        f"{memory.tau:g} s, radius {memory.radius:g} m{how}); wrote {out}"
    )


def cmd_evaluate(a: argparse.Namespace) -> None:
    """Score a model or a baseline (e_RMS, e_MAX per horizon)."""
    from phri_intent.predict.evaluate import evaluate

    _set_threads(a.threads)
    predictor = _predictor(a)
    episodes = _data_for(predictor, a)
    result = evaluate(predictor, episodes, horizons=HORIZONS, stride=a.stride)
    d = result.to_json_dict()
    if a.json:
        try:
            text = json.dumps(d, allow_nan=False)
        except ValueError:
            raise CLIError(f"non-finite scores (NaN / inf), not valid JSON: {d}") from None
        print(text)
        return
    print(f"{d['predictor']}: {d['n_trials']} trials, {d['n_windows']} windows")
    print(f"{'H':>4} {'e_RMS (mm)':>18} {'e_MAX (mm)':>11}")
    for h, v in d["horizons"].items():
        print(f"{h:>4} {v['e_rms_mm']:>9.3f} ± {v['e_rms_std_mm']:<6.3f} {v['e_max_mm']:>11.3f}")


def cmd_predict(a: argparse.Namespace) -> None:
    """Write the forecasts of a model or baseline for plots."""
    from phri_intent.data.windows import make_windows

    _set_threads(a.threads)
    out = _check_out_file("--out", a.out, ".npz")
    predictor = _predictor(a)
    lay = predictor.layout
    episodes = _data_for(predictor, a)
    arrays: dict[str, np.ndarray] = {}
    for i, ep in enumerate(episodes):
        w = make_windows([ep], lay, stride=a.stride)
        arrays[f"ep{i}_t"] = ep.t[w.step]
        arrays[f"ep{i}_step"] = w.step
        pred = np.asarray(predictor.predict(w.features, w.ref_future))
        if not np.all(np.isfinite(pred)):
            raise CLIError(
                f"{predictor.name!r} made {int((~np.isfinite(pred)).sum())} non-finite forecast "
                f"values on episode {ep.meta.episode_id!r}; nothing written to {out}"
            )
        arrays[f"ep{i}_pred"] = pred
        arrays[f"ep{i}_x"] = ep.x
    arrays["episode_ids"] = np.array([ep.meta.episode_id for ep in episodes])
    tmp = out.with_name(out.stem + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)  # type: ignore[arg-type]
    tmp.replace(out)
    print(
        f"wrote forecasts of {len(episodes)} episodes to {out} (per episode i: epi_t (W,), "
        f"epi_step (W,), epi_pred (W, {lay.horizon}, {lay.dof}) m, epi_x (T, {lay.dof}) m)"
    )


# ---------------------------------------------------------------- sim-base
def cmd_sim_base(a: argparse.Namespace) -> None:
    """Simulate the domain-randomised base dataset and pre-train the model on it."""
    from phri_intent.data.storage import save_dataset
    from phri_intent.experiment.sim_to_real import SimToRealConfig, pretrain, simulate_base
    from phri_intent.predict.checkpoint import save_checkpoint

    _set_threads(a.threads)
    out = _check_out_file("--out", a.out)
    for path in (out, Path(a.save_data) if a.save_data else None):
        if path is not None and path.exists() and not a.force:
            raise CLIError(f"{path} exists: pass --force to replace it")
    changes: dict[str, Any] = {"seed": a.seed, "preset": a.preset}
    if a.epochs is not None:
        changes["pretrain_epochs"] = a.epochs
    if a.wide_fraction is not None:
        changes["wide_fraction"] = a.wide_fraction
    config = SimToRealConfig(**changes)
    t0 = time.perf_counter()
    episodes = simulate_base(config)
    robot_min = sum(e.duration for e in episodes) / 60
    print(
        f"simulated {len(episodes)} episodes ({robot_min:.0f} min of robot time) in "
        f"{time.perf_counter() - t0:.0f} s",
        file=sys.stderr,
        flush=True,
    )
    if a.save_data:
        save_dataset(episodes, a.save_data, overwrite=a.force)
    result = pretrain(episodes, config, progress=True)
    path = save_checkpoint(out, result.predictor)
    best = result.history[result.best_epoch]
    print(
        f"pre-trained on {len(episodes)} simulated episodes in {result.wall_s:.0f} s (best "
        f"epoch {result.best_epoch} of {config.pretrain_epochs}, validation e_RMS "
        f"{best.val_e_rms_mm:.2f} mm on held-out simulated episodes); wrote {path}"
        + (f" and the dataset {a.save_data}" if a.save_data else "")
    )


# ---------------------------------------------------------------- finetune
def cmd_finetune(a: argparse.Namespace) -> None:
    """Transfer learning: freeze the LSTM, fine-tune the FC layers."""
    from phri_intent.data.windows import split_by_episode, split_validation
    from phri_intent.predict.checkpoint import load_predictor, save_checkpoint
    from phri_intent.predict.train import load_preset
    from phri_intent.predict.transfer import (
        FINETUNE_EPOCHS,
        FINETUNE_FREEZE,
        FINETUNE_LR,
        FINETUNE_STRIDE,
        FINETUNE_VAL_FRACTION,
        finetune,
    )

    _set_threads(a.threads)
    from phri_intent.predict.model import LSTMPredictor

    _check_out_file("--out", a.out)
    base = load_predictor(a.model)
    if not isinstance(base, LSTMPredictor):
        raise CLIError(f"{a.model}: finetune needs a window LSTM+FC checkpoint, got {base.name!r}")
    lay = base.layout
    episodes = _data_for(base, a)
    mode = a.validation
    if mode == "auto":
        mode = "blocks" if len(episodes) < 5 else "episodes"
    if mode == "blocks":
        frac = FINETUNE_VAL_FRACTION if a.val_fraction is None else a.val_fraction
        try:
            train_eps, val_eps = split_validation(episodes, frac, lay, a.val_blocks)
        except ValueError as exc:
            raise CLIError(f"{exc}; pass --validation episodes") from exc
        where = f"{a.val_blocks} block(s) of {frac:.0%} cut from each of {len(episodes)} trials"
    else:
        frac = 0.2 if a.val_fraction is None else a.val_fraction
        tr, va, _ = split_by_episode(len(episodes), val_fraction=frac, seed=a.split_seed)
        train_eps = [episodes[i] for i in tr]
        val_eps = [episodes[i] for i in va]
        where = f"{len(val_eps)} of {len(episodes)} episodes held out"
    _, train_config = load_preset(a.preset)
    freeze = FINETUNE_FREEZE if a.freeze is None else a.freeze
    train_config = replace(
        train_config,
        epochs=FINETUNE_EPOCHS if a.epochs is None else a.epochs,
        lr=FINETUNE_LR[freeze] if a.lr is None else a.lr,
        stride=FINETUNE_STRIDE if a.stride is None else a.stride,
        val_stride=FINETUNE_STRIDE if a.stride is None else a.stride,
    )
    result = finetune(
        base, train_eps, val_eps, train_config=train_config, freeze=freeze, progress=True
    )
    model = _calibrated(a, result.predictor, val_eps)
    path = save_checkpoint(a.out, model)
    best = result.history[result.best_epoch]
    layers = "FC layers" if freeze == "lstm" else "all layers"
    print(
        f"fine-tuned the {layers} for {train_config.epochs} epochs (lr {train_config.lr:g}) in "
        f"{result.wall_s:.0f} s; validation on {where}: e_RMS {best.val_e_rms_mm:.2f} mm at "
        f"epoch {result.best_epoch} (epoch 0 is the base model); wrote {path}"
    )


# ---------------------------------------------------------------- iterate / reproduce
def _stage_printer(stage: str, message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {stage:<11} {message}", file=sys.stderr, flush=True)


def _experiment_config(a: argparse.Namespace) -> Any:
    from phri_intent.experiment.config import experiment_preset, with_overrides

    return with_overrides(
        experiment_preset(a.preset),
        seed=a.seed,
        threads=a.threads,
        max_iterations=getattr(a, "max_iterations", None),
        min_iterations=getattr(a, "min_iterations", None),
        tol_mm=getattr(a, "tol", None),
    )


def cmd_iterate(a: argparse.Namespace) -> None:
    """Algorithm 1: iterative training with the model in the loop."""
    from phri_intent.experiment.iterate import run_iterations
    from phri_intent.predict.checkpoint import save_checkpoint

    if a.max_iterations is not None and a.max_iterations < 1:
        raise CLIError(f"--max-iterations must be >= 1, got {a.max_iterations}")
    if a.tol is not None and not a.tol > 0:
        raise CLIError(f"--tol must be positive, got {a.tol}")
    cfg = _experiment_config(a)
    if a.min_iterations is None:
        cfg = replace(cfg, min_iterations=min(cfg.min_iterations, cfg.max_iterations))
    out = Path(a.out)
    if out.exists() and any(out.iterdir()) and not a.force:
        raise CLIError(f"{out} exists and is not empty; pass --force to write into it")
    out.mkdir(parents=True, exist_ok=True)
    _set_threads(cfg.threads)
    records = run_iterations(cfg, on_stage=_stage_printer)
    summary = []
    for r in records:
        save_checkpoint(out / f"{r.model}.pt", r.predictor)
        summary.append({"model": r.model, "scores": r.scores, "train_wall_s": r.train_wall_s})
    (out / "iterations.json").write_text(json.dumps(summary, indent=2))
    for r in records:
        e = r.scores["horizons"]
        print(f"{r.model}: e_RMS " + ", ".join(f"H{h} {e[h]['e_rms_mm']:.2f}" for h in e) + " mm")
    print(f"wrote {len(records)} models and iterations.json to {out}")


def cmd_reproduce(a: argparse.Namespace) -> None:
    """Run the paper's experiments end to end and write the report."""
    from phri_intent.experiment.reproduce import run_reproduce
    from phri_intent.report.render import write_report

    cfg = _experiment_config(a)
    out = Path(a.out)
    results = run_reproduce(out, cfg, force=a.force, on_stage=_stage_printer)
    md, html = write_report(results, out)
    n_hold = sum(c["holds"] for c in results["claims"])
    print(f"{n_hold} of {len(results['claims'])} claims hold:")
    for c in results["claims"]:
        print(f"  [{'x' if c['holds'] else ' '}] {c['text']}  ({c['evidence']})")
    print(f"wrote {out / 'results.json'}, {md} and {html} in {results['wall_s'] / 60:.1f} min")


# ---------------------------------------------------------------- inspect / subjects
def cmd_inspect(a: argparse.Namespace) -> None:
    """Describe the episodes of datasets, CSV logs or bags, with their topic alignment."""
    from phri_intent.data.io import load_with_report

    report = load_with_report(list(a.data), allow_nonfinite=True, allow_implausible=True)
    align = {r.episode_id: r for r in report.alignments}
    for ep in report.episodes:
        bad = sum(int((~np.isfinite(getattr(ep, f))).sum()) for f in ("x", "xd", "u_h", "x_ref_r"))
        print(
            f"{ep.meta.episode_id}: subject {ep.meta.subject}, trajectory {ep.meta.trajectory}, "
            f"{len(ep)} samples, {ep.duration:.1f} s, {ep.dof} DoF, source {ep.meta.source}"
            + (f", {bad} non-finite input values" if bad else "")
            + (", has ground-truth intention" if ep.has_intention else "")
        )
        rep = align.get(ep.meta.episode_id)
        if rep is not None:
            for tp in rep.topics:
                print(
                    f"    {tp.field:<8} {tp.n_samples} samples, dt median "
                    f"{tp.median_dt_s * 1e3:.1f} ms max {tp.max_dt_s * 1e3:.1f} ms, "
                    f"{tp.n_gaps} gaps, {tp.n_outside} outside its range"
                )


def cmd_subjects(a: argparse.Namespace) -> None:
    """List the simulated subjects, show one as TOML, or export one to a file."""
    from phri_intent.operator import SUBJECTS, get_subject

    if a.show:
        print(get_subject(a.show).to_toml(), end="")
    elif a.export:
        name, path = a.export
        get_subject(name).save(path)
        print(f"wrote {path}")
    else:
        for name, prof in SUBJECTS.items():
            print(f"{name:<10} {prof.description}")


# ---------------------------------------------------------------- tune
def cmd_tune(a: argparse.Namespace) -> None:
    """Optuna search (one worker), or write the best trial as a config with --best."""
    from phri_intent.predict.tune import TuneConfig, TuneError, tune, write_best_config

    try:
        if a.best:
            if not a.out:
                raise CLIError("--best needs --out CONFIG.toml")
            path = write_best_config(a.storage, a.study, a.out, overwrite=a.force)
            print(f"wrote the best trial of study {a.study!r} to {path}")
            return
        if not a.data or a.trials is None:
            raise CLIError("a search needs --data PATH [PATH ...] and --trials N")
        _set_threads(a.threads)
        episodes = _load(a.data, min_length=125 + 50)
        study = tune(
            episodes,
            n_trials=a.trials,
            storage=a.storage,
            study_name=a.study,
            timeout=a.timeout,
            base_preset=a.preset,
            seed=a.seed,
            config=TuneConfig(val_fraction=a.val_fraction, split_seed=a.split_seed),
        )
    except TuneError as e:
        raise CLIError(str(e)) from e
    import optuna

    states: dict[str, int] = {}
    for t in study.trials:
        states[t.state.name] = states.get(t.state.name, 0) + 1
    print(f"study {a.study!r} in {a.storage}: " + ", ".join(f"{v} {k}" for k, v in states.items()))
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if done:
        best = min(done, key=lambda t: t.value if t.value is not None else float("inf"))
        print(f"best: trial {best.number}, validation e_RMS {best.value:.3f} mm, {best.params}")


# ---------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    p = argparse.ArgumentParser(
        prog="phri-intent",
        description="Human motion-intention prediction and assistive game-theoretic control "
        "for physical human-robot interaction.",
    )
    sub = p.add_subparsers(dest="command", required=True)

    def threads(sp: argparse.ArgumentParser, default: int | None = None) -> None:
        sp.add_argument("--threads", type=int, default=default, help="torch threads")

    s = sub.add_parser("simulate", help="simulate a person co-manipulating the robot")
    s.add_argument("--trajectory", required=True, help="linear, curved, sine or eval")
    s.add_argument(
        "--subject", default="base", help="subject name (phri-intent subjects) or a TOML profile"
    )
    s.add_argument("--controller", default="cgt", help="cgt, imp, mg or mpc")
    s.add_argument(
        "--alpha-policy",
        default=None,
        help="online assistance level for cgt or mpc: fixed, force or confidence (default: "
        "the fixed alpha 0.8, no arbitration)",
    )
    s.add_argument("--object", default=None, help="co-carried object (panel)")
    s.add_argument("--episodes", type=int, default=10)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--model", default=None, help="predictor checkpoint in the loop (CGT)")
    s.add_argument("--out", required=True, help="dataset folder to write")
    s.add_argument("--force", action="store_true", help="replace an existing dataset")
    s.add_argument(
        "--obstacle-size",
        default="small",
        help="half-width range of the obstacle: small (0.02-0.04 m), wide (0.05-0.4 m, the "
        "detours of adriano's logs) or LOW,HIGH in m",
    )
    s.add_argument(
        "--round-trip",
        action="store_true",
        help="there and back, like adriano's trials: a longer, faster path, a 3-10 s wait at "
        "the far end, and back along it",
    )
    s.add_argument(
        "--random-robots",
        action="store_true",
        help="domain randomisation: each episode on its own robot (CGT or MG, inertia, "
        "damping, pull, force lead) drawn from the documented ranges, seeded by --seed",
    )
    threads(s)
    s.set_defaults(func=cmd_simulate)

    def data_args(sp: argparse.ArgumentParser) -> None:
        sp.add_argument(
            "--data",
            nargs="+",
            required=True,
            help="datasets, CSV trial folders or ROS bags (format detected)",
        )
        sp.add_argument(
            "--allow-implausible",
            action="store_true",
            help="accept suspicious data (values beyond the plausibility limits, e.g. "
            "positions in mm, a truncated topic) with a warning; impossible values "
            "(1000 x a limit) are refused anyway",
        )

    t = sub.add_parser("train", help="train the LSTM+FC predictor")
    data_args(t)
    t.add_argument("--out", required=True, help="checkpoint file to write (.pt)")
    t.add_argument("--preset", default="quick", help="paper or quick")
    t.add_argument(
        "--config", default=None, help="TOML with [model] and [train] (e.g. from tune --best)"
    )
    t.add_argument("--epochs", type=int, default=None)
    t.add_argument("--stride", type=int, default=None, help="window stride (samples)")
    t.add_argument("--seed", type=int, default=None)
    t.add_argument("--from", dest="from_model", default=None, help="continue from this checkpoint")
    t.add_argument(
        "--mode",
        choices=("window", "streaming", "ridge"),
        default="window",
        help="window: the LSTM+FC; streaming: the streaming LSTM; ridge: the linear residual "
        "over the impedance rollout (closed form, seconds; the floor a deeper model must clear)",
    )
    t.add_argument("--val-fraction", type=float, default=0.2, help="episodes kept for validation")
    t.add_argument("--split-seed", type=int, default=0)
    t.add_argument(
        "--no-calibrate",
        dest="calibrate",
        action="store_false",
        help="keep the raw residual (default: shrink it per step towards the physical base "
        "where the validation episodes say it does not help; window and ridge modes)",
    )
    threads(t)
    t.set_defaults(func=cmd_train)

    commands = (("evaluate", "score a model or a baseline"), ("predict", "write forecasts"))
    for name, helptext in commands:
        e = sub.add_parser(name, help=helptext)
        g = e.add_mutually_exclusive_group(required=True)
        g.add_argument("--model", default=None)
        g.add_argument("--baseline", choices=BASELINES)
        data_args(e)
        e.add_argument("--stride", type=int, default=1, help="window stride (samples)")
        e.add_argument(
            "--memory", default=None, help="task memory (.npz from `phri-intent memory`) to add"
        )
        threads(e)
        if name == "evaluate":
            e.add_argument("--json", action="store_true", help="print one JSON object")
            e.set_defaults(func=cmd_evaluate)
        else:
            e.add_argument("--out", required=True, help="forecasts file (.npz)")
            e.set_defaults(func=cmd_predict)

    m = sub.add_parser(
        "memory", help="fit a task memory of a person's own trials (nearest-neighbour correction)"
    )
    g = m.add_mutually_exclusive_group(required=True)
    g.add_argument("--model", default=None)
    g.add_argument("--baseline", choices=BASELINES)
    data_args(m)
    m.add_argument("--out", required=True, help="memory file to write (.npz)")
    m.add_argument("--stride", type=int, default=2, help="step between stored windows")
    m.add_argument("--k", type=int, default=40, help="neighbours averaged per query")
    m.add_argument("--tau", type=float, default=1.0, help="velocity scale of the key (s)")
    m.add_argument(
        "--radius",
        default="auto",
        help="fade distance (m), or auto: cross-fitted on validation blocks of the episodes",
    )
    threads(m)
    m.set_defaults(func=cmd_memory)

    sb = sub.add_parser(
        "sim-base",
        help="simulate the randomised base dataset (6 subjects, 3 trajectories, 36 robots, "
        "75 %% of the tasks with a wide obstacle) and pre-train on it: the starting point for "
        "fine-tuning to a real person",
    )
    sb.add_argument("--out", required=True, help="checkpoint file to write (.pt)")
    sb.add_argument("--epochs", type=int, default=None, help="pre-training epochs (default 40)")
    sb.add_argument("--preset", default="quick", help="model / training preset")
    sb.add_argument(
        "--wide-fraction",
        type=float,
        default=None,
        help="fraction of the simulated batches with a wide obstacle (0.05-0.4 m half-width; "
        "default: the measured recipe's)",
    )
    sb.add_argument("--seed", type=int, default=0)
    sb.add_argument("--save-data", default=None, metavar="DIR", help="also save the episodes")
    sb.add_argument("--force", action="store_true", help="replace an existing output")
    threads(sb, default=2)
    sb.set_defaults(func=cmd_sim_base)

    f = sub.add_parser("finetune", help="transfer learning: freeze the LSTM, fine-tune the FC")
    f.add_argument("--model", required=True)
    data_args(f)
    f.add_argument("--out", required=True)
    f.add_argument("--epochs", type=int, default=None, help="default 20")
    f.add_argument(
        "--lr", type=float, default=None, help="default 2e-3 (--freeze lstm), 3e-4 (none)"
    )
    f.add_argument("--preset", default="quick", help="training preset for the optimiser settings")
    f.add_argument("--stride", type=int, default=None, help="window stride, default 8")
    f.add_argument(
        "--freeze",
        choices=("lstm", "none"),
        default=None,
        help="lstm: the paper's TL (FC layers only); none: every layer (the default, chosen on "
        "the validation blocks of new-shape and new-person folds, docs/results-unseen.md)",
    )
    f.add_argument(
        "--no-calibrate",
        dest="calibrate",
        action="store_false",
        help="keep the raw residual (default: shrink it per step towards the impedance "
        "rollout where the validation blocks say it does not help)",
    )
    f.add_argument(
        "--validation",
        choices=("auto", "blocks", "episodes"),
        default="auto",
        help="blocks: cut validation blocks out of every trial (all trials train); episodes: "
        "hold whole episodes out; auto: blocks with fewer than 5 episodes",
    )
    f.add_argument(
        "--val-blocks", type=int, default=2, help="blocks per trial (--validation blocks)"
    )
    f.add_argument(
        "--val-fraction",
        type=float,
        default=None,
        help="share of each trial in its blocks (default 0.25), or of the episodes held out "
        "(default 0.2)",
    )
    f.add_argument("--split-seed", type=int, default=0)
    threads(f)
    f.set_defaults(func=cmd_finetune)

    it = sub.add_parser("iterate", help="Algorithm 1: iterative training, model in the loop")
    it.add_argument("--out", required=True)
    it.add_argument("--preset", default="quick", help="quick or paper")
    it.add_argument("--max-iterations", type=int, default=None)
    it.add_argument("--min-iterations", type=int, default=None)
    it.add_argument("--tol", type=float, default=None, help="stop tolerance on e_RMS (mm)")
    it.add_argument("--seed", type=int, default=None)
    it.add_argument("--force", action="store_true")
    threads(it)
    it.set_defaults(func=cmd_iterate)

    r = sub.add_parser("reproduce", help="the paper's experiments end to end, with a report")
    r.add_argument("--preset", default="quick", help="quick (~15 min here) or paper")
    r.add_argument("--out", default="runs/reproduce")
    r.add_argument("--seed", type=int, default=None)
    r.add_argument("--force", action="store_true", help="replace an earlier run in --out")
    threads(r)
    r.set_defaults(func=cmd_reproduce)

    ins = sub.add_parser("inspect", help="describe datasets, CSV logs or bags")
    data_args(ins)
    ins.set_defaults(func=cmd_inspect)

    sj = sub.add_parser("subjects", help="list, show or export the simulated subjects")
    sj.add_argument("--show", default=None, metavar="NAME", help="print a profile as TOML")
    sj.add_argument("--export", nargs=2, metavar=("NAME", "PATH"), help="write a profile")
    sj.set_defaults(func=cmd_subjects)

    from phri_intent.predict.tune import DEFAULT_STORAGE

    tu = sub.add_parser("tune", help="hyperparameter search with Optuna (one worker per call)")
    tu.add_argument("--data", nargs="+", default=None, help="training data (not with --best)")
    tu.add_argument("--trials", type=int, default=None, help="finished trials the study needs")
    tu.add_argument(
        "--storage",
        default=DEFAULT_STORAGE,
        help="journal file path (default) or a database URL (postgresql://...)",
    )
    tu.add_argument("--study", default="phri-intent")
    tu.add_argument("--timeout", type=float, default=None, help="stop starting trials after S s")
    tu.add_argument("--preset", default="quick", help="base preset of the search")
    tu.add_argument("--seed", type=int, default=0)
    tu.add_argument("--val-fraction", type=float, default=0.25)
    tu.add_argument("--split-seed", type=int, default=0)
    tu.add_argument("--best", action="store_true", help="write the best trial as a config")
    tu.add_argument("--out", default=None, help="config file for --best")
    tu.add_argument("--force", action="store_true", help="overwrite --out")
    threads(tu)
    tu.set_defaults(func=cmd_tune)

    _add_runtime_commands(sub)
    from phri_intent.cli_ros import add_ros_parser

    add_ros_parser(sub)
    return p


def cmd_export(a: argparse.Namespace) -> None:
    """Export a checkpoint to ONNX and check it against the eager model."""
    from phri_intent.predict.checkpoint import load_predictor
    from phri_intent.runtime.onnx_backend import export_onnx

    out = _check_out_file("--out", a.out, ".onnx")
    path = export_onnx(load_predictor(a.model), out)
    print(f"wrote {path}")


def cmd_serve(a: argparse.Namespace) -> None:
    """Serve forecasts to a robot controller over ZeroMQ until interrupted."""
    import logging

    from phri_intent.runtime.server import check_endpoint, check_record_dir, serve

    if a.threads < 1:
        raise CLIError(f"--threads must be >= 1, got {a.threads}")
    if a.flush_every < 0:
        raise CLIError(f"--flush-every must be >= 0 samples, got {a.flush_every}")
    check_endpoint(a.endpoint)
    if a.record is not None:
        check_record_dir(a.record)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    print(f"serving {a.model} on {a.endpoint} (Ctrl-C to stop)", file=sys.stderr, flush=True)
    summary = serve(
        a.model,
        a.endpoint,
        a.record,
        None,
        fallback=a.fallback,
        reference_index=a.reference_index,
        flush_every=a.flush_every,
        backend=a.backend,
        threads=a.threads,
        memory_path=a.memory,
    )
    print(
        f"answered {summary.requests} requests ({summary.errors} errors), recorded "
        f"{summary.episodes_recorded} episodes"
        + (f"; model did not load: {summary.load_error}" if summary.load_error else "")
    )


def _add_runtime_commands(sub: Any) -> None:
    """Commands of the real-time module (export, serve)."""
    from phri_intent.runtime.server import DEFAULT_ENDPOINT

    ex = sub.add_parser("export", help="export a checkpoint to ONNX")
    ex.add_argument("--model", required=True)
    ex.add_argument("--out", required=True, help="FILE.onnx")
    ex.set_defaults(func=cmd_export)

    sv = sub.add_parser("serve", help="serve forecasts to a robot controller (ZeroMQ REQ/REP)")
    sv.add_argument("--model", required=True)
    sv.add_argument("--endpoint", default=DEFAULT_ENDPOINT)
    sv.add_argument("--record", default=None, metavar="DIR", help="record samples as a dataset")
    sv.add_argument("--backend", choices=("torch", "onnx"), default="torch")
    sv.add_argument("--memory", default=None, help="task memory (.npz) fitted on this model")
    sv.add_argument(
        "--fallback",
        default="constant-velocity",
        choices=BASELINES,
        help="baseline before k samples and when the model cannot forecast",
    )
    sv.add_argument("--reference-index", type=int, default=19, help="0-based; 19 is the 20th")
    sv.add_argument("--flush-every", type=int, default=0, help="write chunks of N samples")
    sv.add_argument("--threads", type=int, default=1)
    sv.set_defaults(func=cmd_serve)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``phri-intent`` console script."""
    parser = build_parser()
    a = parser.parse_args(argv)
    try:
        a.func(a)
    except CLIError as e:
        print(f"phri-intent {a.command}: error: {e}", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError, KeyError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        print(f"phri-intent {a.command}: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"phri-intent {a.command}: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
