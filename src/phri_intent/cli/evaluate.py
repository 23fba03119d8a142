"""Scoring commands: ``evaluate``, ``predict`` (forecasts for plots), ``memory``."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from phri_intent.cli.common import (
    MAX_NEIGHBOURS,
    CLIError,
    add_data_args,
    add_stride,
    add_threads,
    add_view,
    check_out_file,
    data_for,
    float_in,
    int_in,
    predictor_of,
    set_threads,
    view_of,
)
from phri_intent.metrics import HORIZONS
from phri_intent.predict.baselines import BASELINES


def _out_predictor_data(a: argparse.Namespace) -> tuple[Path, Any, list[Any]]:
    """Threads set, then ``--out`` (.npz) checked, the predictor and the episodes loaded."""
    set_threads(a.threads)
    out = check_out_file("--out", a.out, ".npz")
    predictor = predictor_of(a)
    return out, predictor, data_for(predictor, a)


def cmd_memory(a: argparse.Namespace) -> None:
    """Fit a task memory: the predictor's errors over a person's own trials."""
    from phri_intent.predict.memory import RADII, fit_memory
    from phri_intent.training.transfer import finetune_blocks

    out, predictor, episodes = _out_predictor_data(a)
    lay = predictor.layout
    t0 = time.perf_counter()
    radius: float | None = None
    blocks = None
    if a.radius == "auto":
        try:
            blocks = finetune_blocks(episodes, lay)
        except ValueError as exc:
            raise CLIError(f"{exc}; pass --radius R (m)") from exc
    else:
        try:
            radius = float(a.radius)
        except ValueError:
            radius = float("nan")
        if not (np.isfinite(radius) and radius > 0):
            raise CLIError(
                f"--radius must be 'auto' or a finite distance > 0 in m, got {a.radius!r}"
            )
    memory, score = fit_memory(
        predictor, episodes, blocks=blocks, radius=radius, k=a.k, tau=a.tau, stride=a.stride
    )
    how = ""
    if score is not None:
        how = f", chosen among {list(RADII)} m by cross-fitting ({score:.2f} mm at H{lay.horizon})"
    elif a.radius == "auto":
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

    set_threads(a.threads)
    predictor = predictor_of(a)
    episodes = data_for(predictor, a)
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
    from phri_intent.data.storage.paths import atomic_write
    from phri_intent.data.windows import make_windows

    out, predictor, episodes = _out_predictor_data(a)
    lay = predictor.layout
    view = view_of(a, f"predict {predictor.name}")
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
        if view is not None:
            view.log_episode(ep, (w.step, pred))
    if view is not None:
        view.close()
    arrays["episode_ids"] = np.array([ep.meta.episode_id for ep in episodes])

    def write(fh: BinaryIO) -> None:
        np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]

    atomic_write(out, write, what="--out")
    print(
        f"wrote forecasts of {len(episodes)} episodes to {out} (per episode i: epi_t (W,), "
        f"epi_step (W,), epi_pred (W, {lay.horizon}, {lay.dof}) m, epi_x (T, {lay.dof}) m)"
    )


def _model_or_baseline(sp: argparse.ArgumentParser) -> None:
    g = sp.add_mutually_exclusive_group(required=True)
    g.add_argument("--model", default=None, help="checkpoint (.pt) to score (this or --baseline)")
    g.add_argument(
        "--baseline",
        choices=BASELINES,
        help="a baseline instead of a model: " + ", ".join(BASELINES),
    )


def add_evaluate_parsers(sub: Any) -> None:
    """Register ``evaluate`` and ``predict``."""
    commands = (("evaluate", "score a model or a baseline"), ("predict", "write forecasts"))
    for name, helptext in commands:
        e = sub.add_parser(name, help=helptext)
        _model_or_baseline(e)
        add_data_args(e)
        add_stride(e, "scored windows", 1, "8 ms each")
        e.add_argument(
            "--memory",
            default=None,
            help="task memory (.npz from `phri-intent memory`) to add (default: none)",
        )
        add_threads(e)
        if name == "evaluate":
            e.add_argument("--json", action="store_true", help="print one JSON object")
            e.set_defaults(func=cmd_evaluate)
        else:
            e.add_argument("--out", required=True, help="forecasts file to write (.npz; required)")
            add_view(e)
            e.set_defaults(func=cmd_predict)


def add_memory_parser(sub: Any) -> None:
    """Register ``memory``."""
    m = sub.add_parser(
        "memory", help="fit a task memory of a person's own trials (nearest-neighbour correction)"
    )
    _model_or_baseline(m)
    add_data_args(m)
    m.add_argument("--out", required=True, help="memory file to write (.npz; required)")
    add_stride(m, "stored windows", 2)
    m.add_argument(
        "--k",
        type=int_in(1, MAX_NEIGHBOURS),
        default=40,
        help=f"neighbours averaged per query, 1 to {MAX_NEIGHBOURS:,}",
    )
    m.add_argument(
        "--tau",
        type=float_in(0.0, 3600.0, "s", lo_open=True),
        default=1.0,
        help="velocity scale of the key (s): a finite time in (0, 3600]",
    )
    m.add_argument(
        "--radius",
        default="auto",
        help="fade distance (m, a finite number > 0), or auto: cross-fitted on validation "
        "blocks of the episodes",
    )
    add_threads(m)
    m.set_defaults(func=cmd_memory)
