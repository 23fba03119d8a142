"""Streaming vs window mode: accuracy on held-out trials and training wall time.

The protocol of ``bench/streaming_vs_window.py``. Two data sets, each split by whole
episodes:

* ``real`` (:func:`real_split`): the UR5 recordings; test = adriano/trial_3 and
  davide/trial_5, validation = adriano/trial_2, training = the other five.
* ``sim`` (:func:`sim_split`): simulated trials (subject ``base``, CGT with the nominal
  reference, as D_0), trajectories linear / curved / sine; training 4 per trajectory
  (seed 0), validation 1 (seed 1), test 2 (seed 2).

Both modes get the same small architecture (the ``quick`` preset's: 1 x 64 LSTM, FC 64)
and the same optimiser settings and epochs; the window model trains on windows at the
preset's stride, the streaming model on whole episodes with truncated BPTT, once for the
same epochs and once for about the same wall time (more epochs). Test errors are
e_RMS / e_MAX (eq. 14, mm) at H = 5, 10, 20, 50, mean over test trials, scored at the
same steps (every window end T = k-1 .. len-N-1); the streaming model carries its state
from each trial's first sample, as it would online. Constant velocity is the reference.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from phri_intent.data.episode import Episode
from phri_intent.data.io import load_episodes
from phri_intent.data.layout import FeatureLayout
from phri_intent.data.windows import make_windows
from phri_intent.metrics import HORIZONS, MM, window_rms
from phri_intent.predict.baselines import make_baseline
from phri_intent.predict.config import StreamingConfig
from phri_intent.sim import SimConfig, simulate
from phri_intent.training.config import load_preset
from phri_intent.training.streaming import train_streaming
from phri_intent.training.window import train_model

REAL_TEST = ("adriano/trial_3", "davide/trial_5")
REAL_VAL = ("adriano/trial_2",)

#: Train / validation / test episodes of one data set.
Split = tuple[list[Episode], list[Episode], list[Episode]]


def real_split(root: Path) -> Split | None:
    """Train / val / test real trials of the folder ``root``, or None when it is absent."""
    if not root.is_dir():
        return None
    eps = load_episodes(root)
    test = [e for e in eps if e.meta.episode_id in REAL_TEST]
    val = [e for e in eps if e.meta.episode_id in REAL_VAL]
    train = [e for e in eps if e.meta.episode_id not in REAL_TEST + REAL_VAL]
    return train, val, test


def sim_split() -> Split:
    """Train / val / test simulated trials (D_0-style, nominal reference in the CGT)."""

    def batch(episodes: int, seed: int, tag: str) -> list[Episode]:
        out: list[Episode] = []
        for traj in ("linear", "curved", "sine"):
            cfg = SimConfig(traj, "base", "cgt", episodes=episodes, seed=seed)
            out += [
                e.with_meta(episode_id=f"{tag}-{traj}-{i}") for i, e in enumerate(simulate(cfg))
            ]
        return out

    return batch(4, 0, "train"), batch(1, 1, "val"), batch(2, 2, "test")


def score(
    preds: Sequence[np.ndarray], test: Sequence[Episode], layout: FeatureLayout
) -> dict[str, dict[str, float]]:
    """e_RMS / e_MAX (mm) per horizon, mean over test trials; preds[i] is (T_i, N, d)."""
    k, n = layout.window, layout.horizon
    rms: dict[int, list[float]] = {h: [] for h in HORIZONS}
    mx: dict[int, list[float]] = {h: [] for h in HORIZONS}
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


def window_preds(
    predictor: Any, test: Sequence[Episode], layout: FeatureLayout
) -> list[np.ndarray]:
    """Forecasts at every window end of each test trial, (T_i, N, d)."""
    return [predictor.predict(make_windows([ep], layout).features) for ep in test]


def run_dataset(name: str, split: Split, epochs: int, layout: FeatureLayout) -> dict[str, Any]:
    """Train both modes on one data set and score them on its test trials."""
    train, val, test = split
    mcfg, tcfg = load_preset("quick")
    tcfg = replace(tcfg, epochs=epochs)
    out: dict[str, Any] = {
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
    st = train_streaming(train, val, model_config=scfg, train_config=tcfg, layout=layout)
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
    eq_epochs = equal_time_epochs(epochs, win_wall, st_wall)
    t0 = time.perf_counter()
    st_eq = train_streaming(
        train, val, model_config=scfg, train_config=replace(tcfg, epochs=eq_epochs), layout=layout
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
    const_vel = make_baseline("constant-velocity", layout)
    out["constant-velocity"] = score(window_preds(const_vel, test, layout), test, layout)
    return out


def equal_time_epochs(epochs: int, window_wall_s: float, streaming_wall_s: float) -> int:
    """Streaming epochs for about the window model's training time, in [epochs, 10 epochs]."""
    ratio_epochs = round(epochs * window_wall_s / max(streaming_wall_s, 1e-9))
    return int(min(max(ratio_epochs, epochs), 10 * epochs))


def recommend(results: Sequence[dict[str, Any]]) -> tuple[str, str]:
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
