"""Reference points for the sim-to-real results: how far a model could get on real trials.

Two protocols, neither a result (the held-out rows of the sim-to-real bench are):

* **ridge headroom** (``bench/ridge_headroom.py``): the library's linear residual
  (:mod:`phri_intent.predict.ridge`) over constant velocity, on the last ``history``
  samples (every 5th) of position and nominal reference relative to the current position,
  velocity and force, fitted leave-one-trial-out inside each person
  (:func:`ridge_headroom`). It says how far a model that only sees one person's few trials
  gets on their held-out trial.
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
from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.protocols.sim_to_real import (
    SimToRealConfig,
    fit_learned_rows,
    person_folds,
)
from phri_intent.predict.baselines import make_baseline
from phri_intent.predict.evaluate import evaluate
from phri_intent.predict.ridge import RidgeConfig, fit_ridge
from phri_intent.predict.window import LSTMPredictor

#: The sim-to-real bench's learned rows, and their names in the fine-tuning headroom.
IN_SAMPLE = {"sim+ft-fc": "ft-fc", "sim+ft-all": "ft-all", "real-only": "real-only"}
FINETUNE_ROWS = ("in-sample ft-fc", "in-sample ft-all", "in-sample real-only", "sim-only", "cv")

#: Subsampling of the ridge's history (samples): every 5th, or every sample of a shorter one.
RIDGE_EVERY = 5
#: Step between the ridge's training windows (samples).
RIDGE_STRIDE = 4


def ridge_config(history: int, ridge: float) -> RidgeConfig:
    """The ridge of the headroom: the library's linear residual over constant velocity.

    Args:
        history: Samples of history the model reads (every :data:`RIDGE_EVERY`-th).
        ridge: Ridge weight per training sample (normalised columns).
    """
    return RidgeConfig(
        base="constant-velocity", history=history, every=min(RIDGE_EVERY, history), alpha=ridge
    )


def ridge_headroom(
    real: Sequence[Episode],
    history: int,
    ridge: float,
    layout: FeatureLayout | None = None,
) -> list[dict[str, Any]]:
    """One record per held-out trial: constant velocity and ridge e_RMS at H50 (mm).

    The ridge is :func:`phri_intent.predict.ridge.fit_ridge` with :func:`ridge_config`,
    constant velocity :class:`phri_intent.predict.baselines.ConstantVelocity`; both are
    scored by :func:`phri_intent.predict.evaluate.evaluate` on every window of the held-out
    trial.

    Args:
        real: The real trials (folds:
            :func:`~phri_intent.experiment.protocols.sim_to_real.person_folds`).
        history: Samples of history the model reads.
        ridge: Ridge weight per training sample.
        layout: Feature layout (default: the paper's, k = 125, N = 50).
    """
    layout = layout if layout is not None else FeatureLayout()
    cv = make_baseline("constant-velocity", layout)
    config = ridge_config(history, ridge)
    out = []
    for train, test in person_folds(real):
        model = fit_ridge(train, model_config=config, layout=layout, stride=RIDGE_STRIDE).predictor
        out.append(
            {
                "person": test.meta.subject,
                "test": test.meta.episode_id,
                "constant_velocity_mm": float(evaluate(cv, [test]).e_rms(50)[0]),
                "ridge_mm": float(evaluate(model, [test]).e_rms(50)[0]),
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
