"""Streaming vs window mode: accuracy on held-out trials and training wall time.

Usage::

    python bench/streaming_vs_window.py --json OUT [--docs docs/runtime.md] [--epochs 8]

Two data sets, each split by whole episodes:

* ``real``: the UR5 recordings in ``$PHRI_SHARED_DATA`` (default ``../shared/data``)
  ``/real``; test = adriano/trial_3 and davide/trial_5, validation = adriano/trial_2,
  training = the other five.
* ``sim``: simulated trials (subject ``base``, CGT with the nominal reference, as D_0),
  trajectories linear / curved / sine; training 4 per trajectory (seed 0), validation 1
  (seed 1), test 2 (seed 2).

Both modes get the same small architecture (the ``quick`` preset's: 1 x 64 LSTM, FC 64)
and the same optimiser settings and epochs; the window model trains on windows at the
preset's stride, the streaming model on whole episodes with truncated BPTT, once for the
same epochs and once for about the same wall time (more epochs). Test errors
are e_RMS / e_MAX (eq. 14, mm) at H = 5, 10, 20, 50, mean over test trials, scored at the
same steps (every window end T = k-1 .. len-N-1); the streaming model carries its state
from each trial's first sample, as it would online. Constant velocity is the reference.

With ``--docs`` the section between the markers ``<!-- streaming-vs-window:begin -->``
and ``<!-- streaming-vs-window:end -->`` of that file is regenerated from the results.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from docs_section import replace_section
from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout
from phri_intent.data.windows import make_windows
from phri_intent.metrics import HORIZONS, MM, window_rms
from phri_intent.predict.baselines import make_baseline
from phri_intent.predict.streaming import StreamingConfig, train_streaming
from phri_intent.predict.train import load_preset, train_model
from shared_data import real_data_dir

BEGIN = "<!-- streaming-vs-window:begin -->"
END = "<!-- streaming-vs-window:end -->"
REAL_TEST = ("adriano/trial_3", "davide/trial_5")
REAL_VAL = ("adriano/trial_2",)
MODES = ("window", "streaming", "streaming-equal-time", "constant-velocity")


def real_split() -> tuple[list[Episode], list[Episode], list[Episode]] | None:
    """Train / val / test real trials, or None when the shared data is absent."""
    from phri_intent.data.io import load_episodes

    root = real_data_dir()
    if not root.is_dir():
        return None
    eps = load_episodes(root)
    test = [e for e in eps if e.meta.episode_id in REAL_TEST]
    val = [e for e in eps if e.meta.episode_id in REAL_VAL]
    train = [e for e in eps if e.meta.episode_id not in REAL_TEST + REAL_VAL]
    return train, val, test


def sim_split() -> tuple[list[Episode], list[Episode], list[Episode]]:
    """Train / val / test simulated trials (D_0-style, nominal reference in the CGT)."""
    from phri_intent.sim import SimConfig, simulate

    def batch(episodes: int, seed: int, tag: str) -> list[Episode]:
        out: list[Episode] = []
        for traj in ("linear", "curved", "sine"):
            cfg = SimConfig(traj, "base", "cgt", episodes=episodes, seed=seed)
            out += [
                e.with_meta(episode_id=f"{tag}-{traj}-{i}") for i, e in enumerate(simulate(cfg))
            ]
        return out

    return batch(4, 0, "train"), batch(1, 1, "val"), batch(2, 2, "test")


def score(preds: list[np.ndarray], test: list[Episode], layout: FeatureLayout) -> dict:
    """e_RMS / e_MAX (mm) per horizon, mean over test trials; preds[i] is (T_i, N, d)."""
    k, n = layout.window, layout.horizon
    rms = {h: [] for h in HORIZONS}
    mx = {h: [] for h in HORIZONS}
    for pred, ep in zip(preds, test, strict=True):
        steps = np.arange(k - 1, len(ep) - n)
        target = ep.x[steps[:, None] + np.arange(1, n + 1)[None, :]]
        for h in HORIZONS:
            r = window_rms(pred, target, h) * MM
            rms[h].append(float(r.mean()))
            mx[h].append(float(r.max()))
    return {
        "e_rms_mm": {str(h): float(np.mean(v)) for h, v in rms.items()},
        "e_max_mm": {str(h): float(np.mean(v)) for h, v in mx.items()},
    }


def window_preds(predictor, test: list[Episode], layout: FeatureLayout) -> list[np.ndarray]:
    """Forecasts at every window end of each test trial, (T_i, N, d)."""
    return [predictor.predict(make_windows([ep], layout).features) for ep in test]


def run_dataset(name: str, split, epochs: int, layout: FeatureLayout) -> dict:
    """Train both modes on one data set and score them on its test trials."""
    train, val, test = split
    mcfg, tcfg = load_preset("quick")
    tcfg = replace(tcfg, epochs=epochs)
    out: dict = {
        "dataset": name,
        "episodes": {"train": len(train), "val": len(val), "test": len(test)},
        "train_samples": int(sum(len(e) for e in train)),
        "train_config": tcfg.to_dict(),
    }
    k = layout.window
    steps_of = [np.arange(k - 1, len(e) - layout.horizon) for e in test]

    t0 = time.perf_counter()
    win = train_model(train, val, model_config=mcfg, train_config=tcfg, layout=layout)
    win_wall = time.perf_counter() - t0
    out["window"] = {
        "model": f"LSTM {mcfg.layers}x{mcfg.hidden} FC {list(mcfg.fc)}, k={k}, "
        f"stride {tcfg.stride}",
        "train_wall_s": win_wall,
        "best_epoch": win.best_epoch,
        **score(window_preds(win.predictor, test, layout), test, layout),
    }

    scfg = StreamingConfig.from_model_config(mcfg)
    t0 = time.perf_counter()
    st = train_streaming(train, val, config=scfg, train_config=tcfg, layout=layout)
    st_wall = time.perf_counter() - t0
    preds = [st.predictor.predict_episode(ep)[s] for ep, s in zip(test, steps_of, strict=True)]
    out["streaming"] = {
        "model": f"LSTM {scfg.layers}x{scfg.hidden} FC {list(scfg.fc)}, TBPTT chunk "
        f"{scfg.chunk}, whole episodes",
        "train_wall_s": st_wall,
        "best_epoch": st.best_epoch,
        **score(preds, test, layout),
    }
    # The same training time as the window model: more epochs of the cheaper mode.
    eq_epochs = int(min(max(round(epochs * win_wall / max(st_wall, 1e-9)), epochs), 10 * epochs))
    t0 = time.perf_counter()
    st_eq = train_streaming(
        train, val, config=scfg, train_config=replace(tcfg, epochs=eq_epochs), layout=layout
    )
    eq_wall = time.perf_counter() - t0
    preds = [st_eq.predictor.predict_episode(ep)[s] for ep, s in zip(test, steps_of, strict=True)]
    out["streaming-equal-time"] = {
        "model": out["streaming"]["model"] + f", {eq_epochs} epochs",
        "epochs": eq_epochs,
        "train_wall_s": eq_wall,
        "best_epoch": st_eq.best_epoch,
        **score(preds, test, layout),
    }
    cv = make_baseline("constant-velocity", layout)
    out["constant-velocity"] = score(window_preds(cv, test, layout), test, layout)
    return out


def recommend(results: list[dict]) -> tuple[str, str]:
    """The default mode by the numbers, and why.

    Rule: streaming is the default when, on every data set, its e_RMS at H = 20 (the
    point the controller uses), trained for the same wall time as the window model, is
    within 10 % of the window model's; otherwise window.
    """
    ratios = {
        r["dataset"]: r["streaming-equal-time"]["e_rms_mm"]["20"] / r["window"]["e_rms_mm"]["20"]
        for r in results
    }
    worst = max(ratios.values())
    detail = ", ".join(f"{k}: {v:.2f}" for k, v in ratios.items())
    if worst <= 1.10:
        return "streaming", (
            f"streaming (equal training time) e_RMS(H=20) / window e_RMS(H=20) = {detail} "
            "(all <= 1.10), with one LSTM step per control period instead of k"
        )
    return "window", (
        f"streaming (equal training time) e_RMS(H=20) / window e_RMS(H=20) = {detail}: "
        "streaming is more than "
        "10 % worse on at least one data set, so window mode stays the default for accuracy "
        "(streaming remains the option when the latency budget demands it)"
    )


def markdown(results: list[dict], choice: str, why: str, command: str) -> str:
    """The docs section."""
    lines = [
        BEGIN,
        "",
        f"Generated by `{command}` ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
        f"{torch.get_num_threads()} torch thread(s), this machine's CPU).",
        "",
    ]
    for r in results:
        e = r["episodes"]
        lines += [
            f"**{r['dataset']}** ({e['train']} train / {e['val']} val / {e['test']} test "
            f"episodes, {r['train_samples']} training samples, "
            f"{r['train_config']['epochs']} epochs):",
            "",
            "| mode | train wall (s) | e_RMS H=5 | H=10 | H=20 | H=50 | e_MAX H=20 | H=50 |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for mode in MODES:
            m = r[mode]
            wall = f"{m['train_wall_s']:.1f}" if "train_wall_s" in m else "-"
            if "epochs" in m:
                mode = f"{mode} ({m['epochs']} epochs)"
            rms, mx = m["e_rms_mm"], m["e_max_mm"]
            lines.append(
                f"| {mode} | {wall} | {rms['5']:.2f} | {rms['10']:.2f} | {rms['20']:.2f} | "
                f"{rms['50']:.2f} | {mx['20']:.2f} | {mx['50']:.2f} |"
            )
        lines.append("")
    lines += [
        "Errors in mm, mean over the test trials.",
        "",
        f"**Recommended default: `{choice}`** — {why}.",
        "",
        END,
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the comparison and write the JSON (and the docs section)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", required=True, type=Path, help="output JSON file")
    ap.add_argument("--docs", type=Path, help="markdown file whose section to regenerate")
    ap.add_argument("--epochs", type=int, default=8, help="epochs for both modes (>= 1)")
    ap.add_argument("--skip-sim", action="store_true", help="real data only")
    args = ap.parse_args(argv)
    if args.epochs < 1:
        ap.error("--epochs must be >= 1")
    torch.set_num_threads(1)
    layout = FeatureLayout()
    results = []
    real = real_split()
    if real is None:
        print("shared real data not found: real data set skipped", file=sys.stderr)
    else:
        results.append(run_dataset("real", real, args.epochs, layout))
    if not args.skip_sim:
        results.append(run_dataset("sim", sim_split(), args.epochs, layout))
    if not results:
        print("no data set to run", file=sys.stderr)
        return 1
    choice, why = recommend(results)
    report = {"results": results, "recommended_default": choice, "why": why}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    command = "python bench/streaming_vs_window.py " + " ".join(argv or sys.argv[1:])
    if args.docs:
        replace_section(args.docs, BEGIN, END, markdown(results, choice, why, command.strip()))
    for r in results:
        for mode in MODES:
            m = r[mode]
            wall = f"{m.get('train_wall_s', 0.0):6.1f} s" if "train_wall_s" in m else "       -"
            print(
                f"{r['dataset']:5s} {mode:21s} train {wall}  e_RMS H=20 "
                f"{m['e_rms_mm']['20']:.3f} mm  H=50 {m['e_rms_mm']['50']:.3f} mm"
            )
    print(f"recommended default: {choice} ({why})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
