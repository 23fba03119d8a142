"""Reference points for the sim-to-real results: how far a model could get on real trials.

Two protocols, neither a result (the held-out rows of the sim-to-real bench are):

* **ridge headroom** (``bench/ridge_headroom.py``): ridge regression of the 50 future
  positions, as a correction to constant velocity, on the last ``history`` samples (every
  5th) of velocity, force, position relative to the current one and the nominal
  reference, fitted leave-one-trial-out inside each person (:func:`ridge_headroom`). It is
  not a predictor the library ships; it says how far a model that only sees one person's
  few trials gets on their held-out trial.
* **fine-tuning headroom** (``bench/finetune_headroom.py``): the sim-to-real bench's
  fine-tuning recipes (FC head only, all layers) and its real-only model trained **on the
  very trial they are scored on** (in-sample, last epoch kept; :func:`finetune_headroom`).
  No held-out score can honestly beat these, so they bound what more or better fine-tuning
  data could buy with a given pre-trained model.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from phri_intent.data.episode import Episode
from phri_intent.experiment.protocols.sim_to_real import (
    SimToRealConfig,
    fit_learned_rows,
    person_folds,
)
from phri_intent.predict.baselines import make_baseline
from phri_intent.predict.evaluate import evaluate
from phri_intent.predict.window import LSTMPredictor

#: Future steps (0.4 s at 8 ms) and the window the library's models see.
N = 50
WINDOW = 125

#: The sim-to-real bench's learned rows, and their names in the fine-tuning headroom.
IN_SAMPLE = {"sim+ft-fc": "ft-fc", "sim+ft-all": "ft-all", "real-only": "real-only"}
FINETUNE_ROWS = ("in-sample ft-fc", "in-sample ft-all", "in-sample real-only", "sim-only", "cv")


def ridge_features(ep: Episode, history: int, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """``(X, Y)``: history features and the future's correction to constant velocity (m)."""
    dt = float(np.median(np.diff(ep.t)))
    idx = np.arange(WINDOW, len(ep) - N, stride)
    past = idx[:, None] + np.arange(-history + 1, 1, 5)[None, :]
    x0 = ep.x[idx]
    rows = len(idx)
    x = np.concatenate(
        [
            ep.xd[past].reshape(rows, -1),
            ep.u_h[past].reshape(rows, -1) / 50.0,
            ((ep.x[past] - x0[:, None]) * 10.0).reshape(rows, -1),
            (ep.x_ref_r[idx] - x0) * 10.0,
            ((ep.x_ref_r[past] - ep.x_ref_r[idx][:, None]) * 10.0).reshape(rows, -1),
            np.ones((rows, 1)),
        ],
        axis=1,
    )
    steps = np.arange(1, N + 1)
    future = ep.x[idx[:, None] + steps[None, :]]
    cv = x0[:, None] + ep.xd[idx][:, None, :] * (steps * dt)[None, :, None]
    return x, (future - cv).reshape(rows, -1)


def e_rms_h50_mm(residual: np.ndarray) -> float:
    """Eq. 14 at H = 50 from (windows, N * dof) position errors (m)."""
    r = residual.reshape(len(residual), N, -1)
    return float(np.mean(np.sqrt(np.mean(np.sum(r**2, axis=-1), axis=1))) * 1000.0)


def ridge_headroom(real: Sequence[Episode], history: int, ridge: float) -> list[dict[str, Any]]:
    """One record per held-out trial: constant velocity and ridge e_RMS at H50 (mm).

    Args:
        real: The real trials (folds:
            :func:`~phri_intent.experiment.protocols.sim_to_real.person_folds`).
        history: Samples of history the features see (every 5th is used).
        ridge: Ridge weight per training sample.
    """
    out = []
    for train, test in person_folds(real):
        pairs = [ridge_features(ep, history, stride=4) for ep in train]
        x = np.vstack([p[0] for p in pairs])
        y = np.vstack([p[1] for p in pairs])
        w = np.linalg.solve(x.T @ x + ridge * len(x) * np.eye(x.shape[1]), x.T @ y)
        xt, yt = ridge_features(test, history, stride=1)
        out.append(
            {
                "person": test.meta.subject,
                "test": test.meta.episode_id,
                "constant_velocity_mm": e_rms_h50_mm(yt),
                "ridge_mm": e_rms_h50_mm(yt - xt @ w),
            }
        )
    return out


def ridge_summary(trials: Sequence[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per person (sorted): mean constant-velocity and ridge errors (mm), gain 1 - ridge / cv."""
    summary = {}
    for person in sorted({t["person"] for t in trials}):
        mine = [t for t in trials if t["person"] == person]
        cv = float(np.mean([t["constant_velocity_mm"] for t in mine]))
        rd = float(np.mean([t["ridge_mm"] for t in mine]))
        summary[person] = {"constant_velocity_mm": cv, "ridge_mm": rd, "gain": 1 - rd / cv}
    return summary


def finetune_headroom(
    base: LSTMPredictor,
    episodes: Sequence[Episode],
    config: SimToRealConfig | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Fit the learned rows on each trial itself and score every row on it (e_RMS H50, mm).

    Args:
        base: The sim-pretrained window model (``sim-only``; fine-tuned from).
        episodes: The real trials, each fitted and scored on its own.
        config: The sim-to-real recipes (default: the bench's, ``SimToRealConfig()``).
        progress: Called with each trial's record as it is done.

    Returns:
        One ``{"person", "trial", "e_rms_h50_mm": row -> mm}`` per trial, rows
        :data:`FINETUNE_ROWS`.
    """
    cfg = config if config is not None else SimToRealConfig()
    cv = make_baseline("constant-velocity", base.layout)
    trials: list[dict[str, Any]] = []
    for ep in episodes:
        learned, _, _ = fit_learned_rows(base, [ep], [], cfg)  # in-sample: last epoch kept
        models: dict[str, Any] = {"sim-only": base, "cv": cv}
        models.update({f"in-sample {IN_SAMPLE[row]}": m for row, m in learned.items()})
        h50 = {row: float(evaluate(models[row], [ep]).e_rms(50)[0]) for row in FINETUNE_ROWS}
        trials.append({"person": ep.meta.subject, "trial": ep.meta.episode_id, "e_rms_h50_mm": h50})
        if progress is not None:
            progress(trials[-1])
    return trials
