"""Experiment commands: ``sim-base``, ``iterate`` and ``reproduce``.

``sim-base`` simulates the randomised base dataset and pre-trains on it, ``iterate`` runs
Algorithm 1, ``reproduce`` the paper end to end with its report.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

from phri_intent.cli.common import (
    MAX_EPOCHS,
    MAX_ITERATIONS,
    SEED,
    CLIError,
    add_threads,
    check_out_file,
    check_out_folder,
    flag_message,
    float_in,
    int_in,
    preset_configs,
    set_threads,
)
from phri_intent.cli.progress import Reporter

# OpenMP's threads spin while they wait for work; on a machine whose cores other processes
# also use, two torch threads then ran 10-50x slower than one (training, the predictor in
# the loop). Sleeping threads keep two threads worth having. Read once, when torch loads:
# this module is imported before any command loads torch.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def _experiment_config(a: argparse.Namespace) -> Any:
    from phri_intent.experiment.paper.config import configure

    processes = getattr(a, "processes", None)
    if processes is not None and processes < 1:
        raise CLIError(f"--processes must be >= 1, got {processes}")
    try:
        return configure(
            a.preset,
            seed=a.seed,
            threads=a.threads,
            max_iterations=getattr(a, "max_iterations", None),
            min_iterations=getattr(a, "min_iterations", None),
            tol_mm=getattr(a, "tol", None),
            processes=processes,
        )
    except ValueError as exc:
        msg = flag_message(str(exc), a)
        if "preset" in msg and not msg.startswith("--"):
            msg = f"--preset: {msg}"
        raise CLIError(msg) from None


def cmd_sim_base(a: argparse.Namespace) -> None:
    """Simulate the domain-randomised base dataset and pre-train the model on it."""
    from phri_intent.data.storage import save_dataset
    from phri_intent.experiment.protocols.sim_to_real import (
        SimToRealConfig,
        pretrain,
        simulate_base,
    )
    from phri_intent.predict.checkpoint import save_checkpoint

    set_threads(a.threads)
    out = check_out_file("--out", a.out)
    save_data = check_out_folder("--save-data", a.save_data) if a.save_data else None
    for flag, path in (("--out", out), ("--save-data", save_data)):
        if path is not None and path.exists() and not a.force:
            raise CLIError(f"{flag} {path} exists: pass --force to replace it")
    preset_configs("--preset", a.preset)  # a bad name fails before the simulation
    changes: dict[str, Any] = {"seed": a.seed, "preset": a.preset}
    if a.epochs is not None:
        changes["pretrain_epochs"] = a.epochs
    if a.wide_fraction is not None:
        changes["wide_fraction"] = a.wide_fraction
    config = SimToRealConfig.from_dict(changes)  # flat keys, as in the run records
    t0 = time.perf_counter()
    with Reporter() as rep:
        h = rep.hooks()
        rep.on_stage("sim-base", "simulating the base dataset (no model in the loop)")
        with h.part("simulate", "simulating", 1, "step") as tick:
            episodes = simulate_base(config, progress=tick)
        robot_min = sum(e.duration for e in episodes) / 60
        rep.on_stage(
            "sim-base",
            f"simulated {len(episodes)} episodes ({robot_min:.0f} min of robot time) in "
            f"{time.perf_counter() - t0:.0f} s",
        )
        if a.save_data:
            save_dataset(episodes, a.save_data, overwrite=a.force)
        rep.on_stage("sim-base", f"pre-training for {config.pretrain.epochs} epochs")
        with h.part("train", "pre-training", config.pretrain.epochs, "epoch") as tick:
            result = pretrain(episodes, config, target=a.target, on_epoch=lambda st: tick(st.epoch))
    path = save_checkpoint(out, result.predictor)
    best = result.history[result.best_epoch]
    print(
        f"target {a.target}: pre-trained on {len(episodes)} simulated episodes in "
        f"{result.wall_s:.0f} s (best "
        f"epoch {result.best_epoch} of {config.pretrain.epochs}, validation e_RMS "
        f"{best.val_e_rms_mm:.2f} mm on held-out simulated episodes); wrote {path}"
        + (f" and the dataset {a.save_data}" if a.save_data else "")
    )


def cmd_iterate(a: argparse.Namespace) -> None:
    """Algorithm 1: iterative training with the model in the loop."""
    from phri_intent.data.storage.paths import atomic_write_text
    from phri_intent.experiment.paper.iterate import run_iterations
    from phri_intent.predict.checkpoint import save_checkpoint

    out = check_out_folder("--out", a.out)
    if out.exists() and any(out.iterdir()) and not a.force:
        raise CLIError(f"--out {out} exists and is not empty; pass --force to write into it")
    cfg = _experiment_config(a)
    out.mkdir(parents=True, exist_ok=True)
    set_threads(cfg.threads)
    with Reporter() as rep:
        records = run_iterations(cfg, hooks=rep.hooks())
    summary = []
    for r in records:
        save_checkpoint(out / f"{r.model}.pt", r.predictor)
        summary.append({"model": r.model, "scores": r.scores, "train_wall_s": r.train_wall_s})
    atomic_write_text(out / "iterations.json", json.dumps(summary, indent=2), what="--out")
    for r in records:
        e = r.scores["horizons"]
        print(f"{r.model}: e_RMS " + ", ".join(f"H{h} {e[h]['e_rms_mm']:.2f}" for h in e) + " mm")
    print(f"wrote {len(records)} models and iterations.json to {out}")


def cmd_reproduce(a: argparse.Namespace) -> None:
    """Run the paper's experiments end to end and write the report."""
    from phri_intent.experiment.paper.reproduce import record_report_time, run_reproduce
    from phri_intent.report.render import write_report

    out = check_out_folder("--out", a.out)
    cfg = _experiment_config(a)
    with Reporter() as rep:
        results = run_reproduce(out, cfg, force=a.force, hooks=rep.hooks())
        rep.on_stage("report", "drawing the figures and writing the report")
        w0, c0 = time.perf_counter(), time.process_time()
        md, html = write_report(results, out)
        record_report_time(out, results, time.perf_counter() - w0, time.process_time() - c0)
    n_hold = sum(c["holds"] for c in results["claims"])
    print(f"{n_hold} of {len(results['claims'])} claims hold:")
    for c in results["claims"]:
        print(f"  [{'x' if c['holds'] else ' '}] {c['text']}  ({c['evidence']})")
    prof = results["profile"]
    print(
        f"wrote {out / 'results.json'}, {md} and {html} in {results['wall_s'] / 60:.1f} min "
        f"(+{prof['report']['wall_s']:.0f} s for the report)"
    )


def add_sim_base_parser(sub: Any) -> None:
    """Register ``sim-base``."""
    sb = sub.add_parser(
        "sim-base",
        help="simulate the randomised base dataset (6 subjects, 3 trajectories, 36 robots, "
        "75 %% of the tasks with a wide obstacle) and pre-train on it: the starting point for "
        "fine-tuning to a real person",
    )
    sb.add_argument("--out", required=True, help="checkpoint file to write (.pt; required)")
    sb.add_argument(
        "--epochs",
        type=int_in(1, MAX_EPOCHS),
        default=None,
        help=f"pre-training epochs, 1 to {MAX_EPOCHS:,} (default 40)",
    )
    sb.add_argument("--preset", default="quick", help="model / training preset: quick or paper")
    sb.add_argument(
        "--wide-fraction",
        type=float_in(0.0, 1.0),
        default=None,
        help="fraction of the simulated batches with a wide obstacle (0.05-0.4 m half-width; "
        "default: the measured recipe's)",
    )
    sb.add_argument("--seed", type=SEED, default=0, help="seed of the simulation and training")
    sb.add_argument(
        "--save-data",
        default=None,
        metavar="DIR",
        help="also save the episodes as a dataset folder (default: not saved)",
    )
    sb.add_argument(
        "--target",
        choices=("path", "intention"),
        default="path",
        help="what the model forecasts: path (the measured positions) or intention (the "
        "simulated people's hidden x_ref_h, over eq. 12 inverted; docs/intention.md)",
    )
    sb.add_argument("--force", action="store_true", help="replace an existing output")
    add_threads(sb, default=2)
    sb.set_defaults(func=cmd_sim_base)


def add_iterate_parser(sub: Any) -> None:
    """Register ``iterate``."""
    it = sub.add_parser("iterate", help="Algorithm 1: iterative training, model in the loop")
    it.add_argument(
        "--out", required=True, help="folder for the models and iterations.json (required)"
    )
    it.add_argument("--preset", default="quick", help="experiment preset: quick or paper")
    it.add_argument(
        "--max-iterations",
        type=int_in(1, MAX_ITERATIONS),
        default=None,
        help=f"most iterations, 1 to {MAX_ITERATIONS} (default: the preset's)",
    )
    it.add_argument(
        "--min-iterations",
        type=int_in(1, MAX_ITERATIONS),
        default=None,
        help=f"fewest iterations, 1 to {MAX_ITERATIONS} (default: the preset's)",
    )
    it.add_argument(
        "--tol",
        type=float_in(0.0, 1000.0, "mm", lo_open=True),
        default=None,
        help="stop once e_RMS improves by less than this (mm, > 0; default: the preset's)",
    )
    it.add_argument("--seed", type=SEED, default=None, help="seed (default: the preset's)")
    it.add_argument("--force", action="store_true", help="write into a non-empty --out")
    add_threads(it)
    it.set_defaults(func=cmd_iterate)


def add_reproduce_parser(sub: Any) -> None:
    """Register ``reproduce``."""
    r = sub.add_parser("reproduce", help="the paper's experiments end to end, with a report")
    r.add_argument(
        "--preset",
        default="quick",
        help="smoke (every stage in ~1 min; not the paper's figures), quick (a few minutes "
        "here), paper, or an experiment TOML file",
    )
    r.add_argument("--out", default="runs/reproduce", help="folder of the run and its report")
    r.add_argument("--seed", type=SEED, default=None, help="seed (default: the preset's)")
    r.add_argument("--force", action="store_true", help="replace an earlier run in --out")
    r.add_argument(
        "--processes",
        type=int,
        default=None,
        help="processes the independent stages run in (default: the preset's; 1: one "
        "after the other); no result depends on it",
    )
    add_threads(r)
    r.set_defaults(func=cmd_reproduce)
