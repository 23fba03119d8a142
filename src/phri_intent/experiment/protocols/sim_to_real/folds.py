"""Leave-one-trial-out folds inside each real person, and one fold end to end.

For each real person and each of their trials held out in turn (:func:`person_folds`),
:func:`run_fold` trains every learned row on the person's other trials and scores every
row on the held-out trial. Model selection never sees the held-out trial: every learned row
keeps the epoch with the lowest e_RMS on a validation split *inside the training trials*
(``folds.val_fraction`` of each, in ``folds.val_blocks`` contiguous blocks, so the
validation windows do not overlap the training windows).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from phri_intent.data.episode import Episode
from phri_intent.data.windows import split_validation
from phri_intent.experiment.protocols.sim_to_real.config import SimToRealConfig
from phri_intent.experiment.protocols.sim_to_real.recipes import (
    BASELINE_ROWS,
    MEMORY_ROWS,
    ROWS,
    fit_learned_rows,
    fit_task_memory,
)
from phri_intent.experiment.protocols.sim_to_real.twins import simulate_twins
from phri_intent.metrics import H_LONG
from phri_intent.predict.baselines import make_baseline
from phri_intent.predict.evaluate import EvalResult, evaluate
from phri_intent.predict.window import LSTMPredictor


@dataclass
class FoldResult:
    """One held-out trial.

    Attributes:
        person: Subject of the trial.
        test: Held-out trial id.
        train: Ids of the trials the fold trained on.
        scores: Per row, the held-out trial's errors (mm).
        val_e_rms_h50_mm: Per row, e_RMS at H50 on the validation blocks (mm): what settings
            may be chosen by.
        best_epoch: Per learned row, the epoch kept.
        wall_s: Per learned row, training wall time (s).
        memory_radius: Per ``+mem`` row, the radius (m) kept by cross-fitting on the
            validation blocks (:func:`~phri_intent.experiment.protocols.sim_to_real.recipes.
            fit_task_memory`).
    """

    person: str
    test: str
    train: list[str]
    scores: dict[str, EvalResult]
    val_e_rms_h50_mm: dict[str, float] = field(default_factory=dict)
    best_epoch: dict[str, int] = field(default_factory=dict)
    wall_s: dict[str, float] = field(default_factory=dict)
    memory_radius: dict[str, float] = field(default_factory=dict)


def person_folds(real: Sequence[Episode]) -> list[tuple[list[Episode], Episode]]:
    """Leave-one-trial-out inside each person: ``(that person's other trials, held-out)``.

    Persons are taken from ``meta.subject`` in first-appearance order; a person with a single
    trial gives no fold.
    """
    persons: dict[str, list[Episode]] = {}
    for ep in real:
        persons.setdefault(ep.meta.subject, []).append(ep)
    folds = []
    for trials in persons.values():
        if len(trials) < 2:
            continue
        for i, test in enumerate(trials):
            folds.append(([e for j, e in enumerate(trials) if j != i], test))
    return folds


def run_fold(
    base: LSTMPredictor,
    train_trials: Sequence[Episode],
    test_trial: Episode,
    config: SimToRealConfig,
    twins: Mapping[str, Sequence[Episode]] | None = None,
) -> FoldResult:
    """Train every learned row on ``train_trials`` and score all rows on ``test_trial``.

    Args:
        base: The sim-pretrained model (not modified).
        train_trials: The person's other trials; the test trial must not be among them.
        test_trial: The held-out trial.
        config: Settings.
        twins: Simulated twins (:func:`~phri_intent.experiment.protocols.sim_to_real.twins.
            simulate_twins`) by trial id, reused across folds; a training trial missing
            from it gets its twins simulated here. Never read for the held-out trial.

    Returns:
        :class:`FoldResult`.

    Raises:
        ValueError: The test trial is also a training trial, or no training trial.
    """
    if not train_trials:
        raise ValueError("run_fold needs at least one training trial")
    test_id = test_trial.meta.episode_id
    if any(e.meta.episode_id == test_id or e is test_trial for e in train_trials):
        raise ValueError(f"held-out trial {test_id!r} is also a training trial")
    layout = base.layout
    fc = config.folds
    pieces, val_blocks = split_validation(train_trials, fc.val_fraction, layout, fc.val_blocks)
    t0 = time.perf_counter()
    twins = twins or {}
    fold_twins = [
        ep
        for trial in train_trials
        for ep in (twins.get(trial.meta.episode_id) or simulate_twins(trial, config))
    ]
    twin_s = time.perf_counter() - t0
    learned, best, wall = fit_learned_rows(base, pieces, val_blocks, config, fold_twins)
    wall["twins"] = twin_s
    models: dict[str, Any] = {
        **learned,
        "sim-only": base,
        **{name: make_baseline(name, layout) for name in BASELINE_ROWS},
    }

    radius: dict[str, float] = {}
    mem_val: dict[str, float] = {}
    for row in MEMORY_ROWS:
        t0 = time.perf_counter()
        mp, r_best, v_best = fit_task_memory(models[row], train_trials, val_blocks, config)
        models[f"{row}+mem"] = mp
        radius[f"{row}+mem"], mem_val[f"{row}+mem"] = r_best, v_best
        wall[f"{row}+mem"] = time.perf_counter() - t0

    scores: dict[str, EvalResult] = {}
    val: dict[str, float] = {}
    for row in ROWS:
        scores[row] = evaluate(models[row], [test_trial], stride=fc.eval_stride)
        if row in mem_val:  # the memory holds the validation blocks: the cross-fitted score
            val[row] = mem_val[row]
            continue
        v = evaluate(models[row], val_blocks, horizons=(50,), stride=fc.stride)
        val[row] = v.e_rms(H_LONG)[0]
    return FoldResult(
        person=test_trial.meta.subject,
        test=test_id,
        train=[e.meta.episode_id for e in train_trials],
        scores=scores,
        val_e_rms_h50_mm=val,
        best_epoch=best,
        wall_s=wall,
        memory_radius=radius,
    )


def fold_record(f: FoldResult) -> dict[str, Any]:
    """One fold as plain JSON types."""
    return {
        "person": f.person,
        "test": f.test,
        "train": f.train,
        "e_rms_mm": {
            row: {str(h): v for h, v in s.trials[0].e_rms_mm.items()} for row, s in f.scores.items()
        },
        "e_max_mm": {
            row: {str(h): v for h, v in s.trials[0].e_max_mm.items()} for row, s in f.scores.items()
        },
        "val_e_rms_h50_mm": f.val_e_rms_h50_mm,
        "best_epoch": f.best_epoch,
        "wall_s": f.wall_s,
        "memory_radius_m": f.memory_radius,
    }
