"""The protocols the benches run: the whole comparison, and the twins' recipe on pairs.

:func:`run_sim_to_real` simulates the base dataset, pre-trains on it (or takes a given
base model), simulates each training trial's twins once, runs every fold and summarises
(``bench/sim_to_real.py``). :func:`run_twin_pairs` trains each learned row on one of a
person's trials and scores it on each other (``bench/twin_pairs.py``): the ``sim+twin`` row
cannot pick its epoch on its training trials' validation blocks, whose paths its twins
run, so its recipe is chosen on these pairs; inside a fold of the comparison they are the
pairs of its training trials, and no fold's held-out trial is scored by a model of it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from phri_intent.data.episode import Episode
from phri_intent.experiment.protocols.shared_data import person_means
from phri_intent.experiment.protocols.sim_to_real.base import pretrain, simulate_base
from phri_intent.experiment.protocols.sim_to_real.config import SimToRealConfig
from phri_intent.experiment.protocols.sim_to_real.folds import (
    FoldResult,
    fold_record,
    person_folds,
    run_fold,
)
from phri_intent.experiment.protocols.sim_to_real.recipes import ROWS, fit_learned_rows
from phri_intent.experiment.protocols.sim_to_real.summary import summarize
from phri_intent.experiment.protocols.sim_to_real.twins import simulate_twins
from phri_intent.metrics import H_LONG
from phri_intent.predict.baselines import make_baseline
from phri_intent.predict.checkpoint import save_checkpoint
from phri_intent.predict.evaluate import evaluate
from phri_intent.predict.window import LSTMPredictor

#: Rows scored on the pairs of :func:`run_twin_pairs`, in record order: the first six of
#: :data:`~phri_intent.experiment.protocols.sim_to_real.recipes.ROWS` (the learned rows, the base
#: model as is and constant velocity).
TWIN_PAIR_ROWS: tuple[str, ...] = ROWS[:6]


def run_sim_to_real(
    real: Sequence[Episode],
    config: SimToRealConfig,
    *,
    base: LSTMPredictor | None = None,
    save_base: Path | str | None = None,
    on_fold: Callable[[FoldResult], None] | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """The whole comparison; returns a JSON-able record.

    Args:
        real: The real trials (each with ``meta.subject`` naming the person).
        config: Settings.
        base: A sim-pretrained model to use instead of simulating and pre-training one.
        save_base: Where to save the pre-trained model as a checkpoint (None: not saved).
        on_fold: Called after each fold (e.g. to log progress).
        progress: tqdm bar while pre-training.

    Returns:
        ``{"config", "model_config", "sim": {...}, "pretrain": {...}, "folds": [...],
        "summary": {...}, "wall_s": {...}}``.

    Raises:
        ValueError: No person has two trials (no fold to run).
    """
    folds_in = person_folds(real)
    if not folds_in:
        raise ValueError("no person has at least two real trials: nothing to hold out")
    wall: dict[str, float] = {}
    sim_info: dict[str, Any] = {}
    pre_info: dict[str, Any] = {}
    if base is None:
        t0 = time.perf_counter()
        sim_eps = simulate_base(config)
        wall["simulate"] = time.perf_counter() - t0
        sim_info = {
            "episodes": len(sim_eps),
            "samples": int(sum(len(e) for e in sim_eps)),
            "robot_time_s": float(sum(e.duration for e in sim_eps)),
        }
        t0 = time.perf_counter()
        res = pretrain(sim_eps, config, progress=progress)
        wall["pretrain"] = time.perf_counter() - t0
        base = res.predictor
        pre_info = {
            "best_epoch": res.best_epoch,
            "best_val_e_rms_h50_mm": float(base.provenance.get("best_val_e_rms_mm", np.nan)),
            "n_train_windows": int(base.provenance.get("n_train_windows", 0)),
            "history": [vars(h) for h in res.history],
        }
    if save_base is not None:
        save_checkpoint(save_base, base)
    t0 = time.perf_counter()
    # once per trial that trains some fold (a person's only trial trains none)
    twins: dict[str, list[Episode]] = {}
    for train_trials, _ in folds_in:
        for ep in train_trials:
            if ep.meta.episode_id not in twins:
                twins[ep.meta.episode_id] = simulate_twins(ep, config)
    wall["twins"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    folds: list[FoldResult] = []
    for train_trials, test in folds_in:
        f = run_fold(base, train_trials, test, config, twins)
        folds.append(f)
        if on_fold is not None:
            on_fold(f)
    wall["folds"] = time.perf_counter() - t0
    return {
        "config": config.to_dict(),
        "model_config": base.config.to_dict(),
        "sim": sim_info,
        "pretrain": pre_info,
        "folds": [fold_record(f) for f in folds],
        "summary": summarize(folds),
        "wall_s": wall,
    }


def run_twin_pairs(
    base: LSTMPredictor,
    real: Sequence[Episode],
    config: SimToRealConfig,
    *,
    persons: Sequence[str] | None = None,
    on_pair: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Train each learned row on one trial of a person, score it on each other trial.

    For every ordered pair (train, test) of one person's trials, each learned row of
    :func:`~phri_intent.experiment.protocols.sim_to_real.recipes.fit_learned_rows` is trained on the
    train trial alone (the twin row on it plus its twins), with the last epoch kept, and
    every row of :data:`TWIN_PAIR_ROWS` is scored on the test trial.

    Args:
        base: The sim-pretrained model (not modified).
        real: The real trials (each with ``meta.subject`` naming the person).
        config: Settings (the twins' and the learned rows' recipes).
        persons: The persons, in this order (default: everyone in ``real``, sorted).
        on_pair: Called with each pair's record (e.g. to log progress).

    Returns:
        ``{"pairs": [{"person", "train", "test", "twins", "e_rms_h50_mm": {row: mm}}],
        "summary": {person: {row: mean mm}}}``.

    Raises:
        ValueError: A person with fewer than two trials.
    """
    order = list(persons) if persons is not None else sorted({e.meta.subject for e in real})
    const_vel = make_baseline("constant-velocity", base.layout)
    pairs: list[dict[str, Any]] = []
    for person in order:
        trials = [e for e in real if e.meta.subject == person]
        if len(trials) < 2:
            raise ValueError(f"person {person!r} has {len(trials)} trial(s): needs 2")
        for train in trials:
            twins = simulate_twins(train, config)
            learned, _, _ = fit_learned_rows(base, [train], [], config, twins)
            models: dict[str, Any] = {**learned, "sim-only": base, "constant-velocity": const_vel}
            for test in trials:
                if test is train:
                    continue
                h50 = {
                    r: float(evaluate(models[r], [test]).e_rms(H_LONG)[0]) for r in TWIN_PAIR_ROWS
                }
                pair = {
                    "person": person,
                    "train": train.meta.episode_id,
                    "test": test.meta.episode_id,
                    "twins": len(twins),
                    "e_rms_h50_mm": h50,
                }
                pairs.append(pair)
                if on_pair is not None:
                    on_pair(pair)
    return {"pairs": pairs, "summary": person_means(pairs, TWIN_PAIR_ROWS, order)}
