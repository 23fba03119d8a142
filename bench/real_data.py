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
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from phri_intent.data.episode import Episode
from phri_intent.data.io import load_episodes
from phri_intent.data.layout import FeatureLayout
from phri_intent.metrics import HORIZONS, mean_std
from phri_intent.predict.baselines import BASELINES, make_baseline
from phri_intent.predict.evaluate import EvalResult, evaluate
from phri_intent.predict.model import ModelConfig
from phri_intent.predict.train import TrainConfig, load_preset, train_model
from phri_intent.predict.transfer import finetune
from shared_data import real_data_dir

#: The paper's Table II (Case I, new trajectory), mm: (mean, std) per horizon.
PAPER_TABLE_II = {
    "M_3": {
        "e_rms_mm": {5: (1.13, 0.034), 10: (1.15, 0.026), 20: (1.15, 0.017), 50: (2.71, 0.052)},
        "e_max_mm": {5: (9.60, 10.9), 10: (9.65, 10.8), 20: (9.96, 10.6), 50: (19.4, 5.43)},
    },
    "M_TL": {
        "e_rms_mm": {5: (0.89, 0.049), 10: (0.95, 0.056), 20: (1.03, 0.060), 50: (1.68, 0.092)},
        "e_max_mm": {5: (3.15, 0.79), 10: (3.36, 0.60), 20: (3.62, 0.40), 50: (12.6, 2.54)},
    },
}

NOTES_MARK = "<!-- notes -->"


def _apply_overrides(
    model_config: ModelConfig, train_config: TrainConfig, items: list[str]
) -> tuple[ModelConfig, TrainConfig]:
    """Apply ``model.KEY=VALUE`` / ``train.KEY=VALUE`` overrides (VALUE in TOML syntax)."""
    changes: dict[str, dict[str, Any]] = {"model": {}, "train": {}}
    for item in items:
        key, sep, value = item.partition("=")
        table, dot, name = key.partition(".")
        if not sep or not dot or table not in changes:
            raise SystemExit(f"--set {item!r}: expected model.KEY=VALUE or train.KEY=VALUE")
        try:
            changes[table][name] = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError as exc:
            raise SystemExit(f"--set {item!r}: VALUE is not a TOML value ({exc})") from exc
    model = ModelConfig.from_dict({**model_config.to_dict(), **changes["model"]}, where="--set")
    train = TrainConfig.from_dict({**train_config.to_dict(), **changes["train"]}, where="--set")
    return model, train


def _trial_scores(res: EvalResult) -> list[dict[str, Any]]:
    return [
        {
            "episode_id": t.episode_id,
            "n_windows": t.n_windows,
            "e_rms_mm": {str(h): v for h, v in t.e_rms_mm.items()},
            "e_max_mm": {str(h): v for h, v in t.e_max_mm.items()},
        }
        for t in res.trials
    ]


def _summary(per_trial: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean and std across held-out trials of per-trial e_RMS / e_MAX (mm)."""
    out: dict[str, Any] = {"n_trials": len(per_trial), "horizons": {}}
    for h in HORIZONS:
        rm, rs = mean_std([t["e_rms_mm"][str(h)] for t in per_trial])
        xm, xs = mean_std([t["e_max_mm"][str(h)] for t in per_trial])
        out["horizons"][str(h)] = {
            "e_rms_mm": rm,
            "e_rms_std_mm": rs,
            "e_max_mm": xm,
            "e_max_std_mm": xs,
        }
    return out


def _wins(a: list[dict[str, Any]], b: list[dict[str, Any]], h: int) -> int:
    return sum(x["e_rms_mm"][str(h)] < y["e_rms_mm"][str(h)] for x, y in zip(a, b, strict=True))


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Cross-validate by trial; return the JSON record."""
    torch.set_num_threads(args.threads)
    layout = FeatureLayout()
    data = real_data_dir(args.data)
    if not data.is_dir():
        raise SystemExit(
            f"real recordings not found at {data}: pass --data or set PHRI_SHARED_DATA to the "
            "shared data folder holding real/<subject>/trial_N"
        )
    episodes: list[Episode] = load_episodes(data)
    model_config, train_config = load_preset(args.preset)
    if args.epochs is not None:
        train_config = replace(train_config, epochs=args.epochs)
    if args.stride is not None:
        train_config = replace(train_config, stride=args.stride)
    model_config, train_config = _apply_overrides(model_config, train_config, args.set)
    n = len(episodes)
    ids = [e.meta.episode_id for e in episodes]
    folds_run = range(n) if args.folds is None else [int(i) for i in args.folds.split(",")]
    names = ["lstm", *BASELINES]
    per_trial: dict[str, list[dict[str, Any]]] = {k: [] for k in names}
    tl_trial: dict[str, list[dict[str, Any]]] = {k: [] for k in ["lstm", "lstm-tl", *BASELINES]}
    folds: list[dict[str, Any]] = []
    t_start = time.perf_counter()
    for i in folds_run:
        val_idx = [] if args.val == "none" else [(i + 1) % n]
        train_idx = [j for j in range(n) if j != i and j not in val_idx]
        t0 = time.perf_counter()
        result = train_model(
            [episodes[j] for j in train_idx],
            [episodes[j] for j in val_idx],
            model_config=model_config,
            train_config=train_config,
            layout=layout,
            progress=args.progress,
        )
        train_s = time.perf_counter() - t0
        test = [episodes[i]]
        model = result.predictor
        scores = {"lstm": evaluate(model, test, stride=args.eval_stride)}
        for b in BASELINES:
            scores[b] = evaluate(make_baseline(b, layout), test, stride=args.eval_stride)
        for k in names:
            per_trial[k].extend(_trial_scores(scores[k]))
        fold = {
            "test": ids[i],
            "val": [ids[j] for j in val_idx],
            "train": [ids[j] for j in train_idx],
            "best_epoch": result.best_epoch,
            "train_wall_s": train_s,
            "history": [vars(h) for h in result.history],
        }
        if args.tl:
            ep = episodes[i]
            half = len(ep) // 2
            first = ep.slice(0, half).with_meta(episode_id=f"{ep.meta.episode_id}[:half]")
            second = ep.slice(half, len(ep)).with_meta(episode_id=f"{ep.meta.episode_id}[half:]")
            t1 = time.perf_counter()
            tl = finetune(
                model,
                [first],
                [],
                train_config=replace(train_config, epochs=args.tl_epochs, stride=1),
            )
            fold["tl_wall_s"] = time.perf_counter() - t1
            tl_scores = {
                "lstm": evaluate(model, [second], stride=args.eval_stride),
                "lstm-tl": evaluate(tl.predictor, [second], stride=args.eval_stride),
            }
            for b in BASELINES:
                tl_scores[b] = evaluate(make_baseline(b, layout), [second], stride=args.eval_stride)
            for k, v in tl_scores.items():
                tl_trial[k].extend(_trial_scores(v))
        folds.append(fold)
        cv = per_trial["constant-velocity"][-1]["e_rms_mm"]
        lm = per_trial["lstm"][-1]["e_rms_mm"]
        print(
            f"[{time.strftime('%H:%M:%S')}] fold {ids[i]}: lstm H20 {lm['20']:.3f} H50 "
            f"{lm['50']:.3f} mm | constant-velocity H20 {cv['20']:.3f} H50 {cv['50']:.3f} mm "
            f"(best epoch {result.best_epoch}, {train_s:.0f} s)",
            file=sys.stderr,
            flush=True,
        )
    record: dict[str, Any] = {
        "bench": "real_data",
        "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
        "created_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "data": str(data),
        "subjects": {
            name: sum(e.meta.subject == name for e in episodes)
            for name in sorted({e.meta.subject for e in episodes})
        },
        "cv": "leave-one-trial-out" + ("" if args.val == "none" else ", validation = next trial"),
        "threads": args.threads,
        "eval_stride": args.eval_stride,
        "model_config": model_config.to_dict(),
        "train_config": train_config.to_dict(),
        "wall_s": time.perf_counter() - t_start,
        "folds": folds,
        "per_trial": per_trial,
        "summary": {k: _summary(v) for k, v in per_trial.items()},
        "wins_vs_constant_velocity": {
            str(h): _wins(per_trial["lstm"], per_trial["constant-velocity"], h) for h in HORIZONS
        },
        "paper_table_ii": {
            m: {k: {str(h): list(v) for h, v in d.items()} for k, d in t.items()}
            for m, t in PAPER_TABLE_II.items()
        },
    }
    if args.tl:
        record["tl"] = {
            "protocol": "fine-tune the FC head on the first half of the held-out trial, score "
            "the second half",
            "epochs": args.tl_epochs,
            "per_trial": tl_trial,
            "summary": {k: _summary(v) for k, v in tl_trial.items()},
        }
    return record


def _fmt(m: float, s: float) -> str:
    return f"{m:.2f} ± {s:.2f}"


def _table(
    record: dict[str, Any], block: dict[str, Any], metric: str, cols: list[str]
) -> list[str]:
    paper = record["paper_table_ii"]
    head = ["H", "paper M_3", "paper M_TL", *cols]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for h in HORIZONS:
        row = [f"H{h} ({h * 8} ms)"]
        for m in ("M_3", "M_TL"):
            row.append(_fmt(*paper[m][metric][str(h)]))
        for c in cols:
            v = block[c]["horizons"][str(h)]
            row.append(_fmt(v[metric], v[metric.replace("_mm", "_std_mm")]))
        lines.append("| " + " | ".join(row) + " |")
    return lines


def render_markdown(record: dict[str, Any], notes: str) -> str:
    """The results page, from the JSON record alone (plus preserved notes)."""
    s = record["summary"]
    cols = ["lstm", "constant-velocity", "nominal", "hold"]
    mc, tc = record["model_config"], record["train_config"]
    wins = record["wins_vs_constant_velocity"]
    n = s["lstm"]["n_trials"]
    out = [
        "# Predictor on the real UR5 recordings",
        "",
        "Generated by `bench/real_data.py` from its JSON record; do not edit above the notes "
        "marker.",
        "",
        f"- Command: `python bench/{record['command']}` ({record['created_utc']}, "
        f"{record['threads']} thread(s), {record['wall_s'] / 60:.1f} min in total)",
        f"- Data: {n} held-out trials; recordings of {len(record['subjects'])} people ("
        + ", ".join(f"{k}: {v} trials" for k, v in record["subjects"].items())
        + f"), "
        f"{record['cv']}; the normaliser is fitted on the training trials of each fold only.",
        f"- Model: LSTM {mc['layers']} x {mc['hidden']}, FC {mc['fc']} -> 50 x 2, output "
        f"`{mc['output']}` over `{mc['base']}`, inputs `{mc['inputs']}` (reference from "
        f"`{mc['ref_origin']}`), dropout {mc['dropout']}.",
        f"- Training: {tc['epochs']} epochs, {tc['optimizer']} lr {tc['lr']:g} (factor -> "
        f"{tc['lr_final_factor']} over {tc['lr_decay_epochs']} epochs), batch {tc['batch_size']}, "
        f"window stride {tc['stride']}, rotation augmentation {tc['augment_rotation']}, seed "
        f"{tc['seed']}.",
        f"- Scored on every window (stride {record['eval_stride']}) of each held-out trial; "
        "mean ± sample std across held-out trials of the per-trial values (eq. 14, mm).",
        "",
        "The paper's numbers (Table II, Case I) are for a different setting: one operator, "
        "60 training trials, a new trajectory, after 3 iterations (M_3) and after transfer "
        "learning (M_TL). They are given for scale, not as a like-for-like comparison.",
        "",
        "## e_RMS (mm), held-out trials",
        "",
        *_table(record, s, "e_rms_mm", cols),
        "",
        "## e_MAX (mm), held-out trials",
        "",
        *_table(record, s, "e_max_mm", cols),
        "",
        "LSTM better than constant velocity (e_RMS) on "
        + ", ".join(f"H{h}: {wins[str(h)]}/{n}" for h in HORIZONS)
        + " held-out trials.",
        "",
        "## Per held-out trial, e_RMS at H50 (mm)",
        "",
        "| trial | lstm | constant-velocity | nominal | hold | best epoch |",
        "|---|---|---|---|---|---|",
    ]
    for k, fold in enumerate(record["folds"]):
        vals = [record["per_trial"][c][k]["e_rms_mm"]["50"] for c in cols]
        out.append(
            f"| {fold['test']} | "
            + " | ".join(f"{v:.2f}" for v in vals)
            + f" | {fold['best_epoch']} |"
        )
    if "tl" in record:
        tl = record["tl"]
        out += [
            "",
            "## Transfer learning on the held-out trial",
            "",
            f"Protocol: {tl['protocol']} ({tl['epochs']} epochs, LSTM frozen).",
            "",
            "e_RMS (mm), second halves:",
            "",
            *_table(record, tl["summary"], "e_rms_mm", ["lstm", "lstm-tl", "constant-velocity"]),
            "",
            "e_MAX (mm), second halves:",
            "",
            *_table(record, tl["summary"], "e_max_mm", ["lstm", "lstm-tl", "constant-velocity"]),
        ]
    out += ["", NOTES_MARK, notes.strip("\n"), ""]
    return "\n".join(out)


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
        Path(args.json).write_text(json.dumps(record, indent=1))
    if args.md:
        md = Path(args.md)
        notes = ""
        if md.is_file() and NOTES_MARK in md.read_text():
            notes = md.read_text().split(NOTES_MARK, 1)[1]
        md.write_text(render_markdown(record, notes))
    s = record["summary"]
    for name in ("lstm", "constant-velocity"):
        hz = s[name]["horizons"]
        print(name, " ".join(f"H{h} {hz[str(h)]['e_rms_mm']:.3f}" for h in HORIZONS))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
