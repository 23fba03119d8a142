"""Running the unseen-trials protocol: every recipe on every fold, summaries, the choice.

A recipe's validation blocks (:func:`~phri_intent.data.windows.split_validation`) pick
epochs and ridge weights, and their scores are recorded beside the test scores, so that
defaults are chosen on validation and never on the trials a figure reports
(:func:`choose_on_validation`).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout
from phri_intent.data.windows import split_validation
from phri_intent.experiment.protocols.real_cv.config import CVConfig
from phri_intent.experiment.protocols.real_cv.folds import (
    FOLD_KINDS,
    HEADLINE_KINDS,
    Fold,
    make_folds,
)
from phri_intent.experiment.protocols.real_cv.recipes import Recipe, calibration_blocks
from phri_intent.metrics import HORIZONS
from phri_intent.predict.evaluate import evaluate


def str_keys(by_horizon: Mapping[int, float]) -> dict[str, float]:
    """``{H: v}`` with string keys ``"5"``, ``"10"``, ...: a record's form (as JSON reads back)."""
    return {str(h): v for h, v in by_horizon.items()}


@dataclass(frozen=True)
class RowScores:
    """One recipe's scores on one fold, in mm.

    Attributes:
        e_rms_mm: ``{H: e_RMS}`` over the test trials' windows pooled.
        e_max_mm: ``{H: e_MAX}`` over the same windows.
        val_e_rms_mm: ``{H: e_RMS}`` on the fold's validation blocks (pooled); what
            defaults are chosen on.
        fit_s: Wall time of the fit (s).
    """

    e_rms_mm: dict[int, float]
    e_max_mm: dict[int, float]
    val_e_rms_mm: dict[int, float]
    fit_s: float


@dataclass(frozen=True)
class FoldScores:
    """All rows on one fold."""

    fold: Fold
    rows: dict[str, RowScores]


def run_fold(
    fold: Fold,
    recipes: Sequence[Recipe],
    config: CVConfig,
    layout: FeatureLayout | None = None,
) -> FoldScores:
    """Fit every recipe on the fold's training trials and score it on validation and test.

    The training trials are cut into training pieces and validation blocks
    (``config.val_fraction`` in ``config.val_blocks`` blocks of each); every recipe learns
    from the pieces and selects (epochs, ridge weight, calibration) on the blocks. The
    validation score is taken on the second and later blocks of each trial, which no
    calibration fitted on.
    """
    layout = layout or FeatureLayout()
    pieces, blocks = split_validation(fold.train, config.val_fraction, layout, config.val_blocks)
    # Validation is scored on the blocks a calibration does not fit on (all with one block).
    calib = {b.meta.episode_id for b in calibration_blocks(blocks)}
    scored = [b for b in blocks if b.meta.episode_id not in calib] or blocks
    rows: dict[str, RowScores] = {}
    for recipe in recipes:
        t0 = time.perf_counter()
        pred = recipe.fit(pieces, blocks, layout)
        fit_s = time.perf_counter() - t0
        test = evaluate(pred, list(fold.test), horizons=HORIZONS, stride=config.eval_stride)
        val = evaluate(pred, scored, horizons=HORIZONS, stride=config.eval_stride)
        rows[recipe.name] = RowScores(
            dict(test.pooled_e_rms_mm), dict(test.pooled_e_max_mm), dict(val.pooled_e_rms_mm), fit_s
        )
    return FoldScores(fold, rows)


def run_protocol(
    real: Sequence[Episode],
    recipes: Sequence[Recipe],
    config: CVConfig,
    *,
    kinds: Sequence[str] = FOLD_KINDS,
    progress: Callable[[int, int, Fold], None] | None = None,
) -> list[FoldScores]:
    """Every fold of ``kinds`` over the real trials, every recipe on each."""
    folds = make_folds(real, kinds)
    out = []
    for i, fold in enumerate(folds):
        if progress is not None:
            progress(i, len(folds), fold)
        out.append(run_fold(fold, recipes, config))
    return out


def summarize(results: Sequence[FoldScores]) -> dict[str, Any]:
    """Per fold kind and row: mean over folds of the pooled e_RMS / e_MAX, and gains.

    Returns:
        ``{kind: {"folds": n, "rows": {row: {"e_rms_mm": {H: ..}, "e_max_mm": {H: ..},
        "val_e_rms_mm": {H: ..}, "vs_impedance": {H: gain}, "vs_ridge": {H: gain}}}}}``;
        a gain is ``1 - row / reference`` of the mean e_RMS (positive: the row is better).
    """
    out: dict[str, Any] = {}
    for kind in FOLD_KINDS:
        mine = [r for r in results if r.fold.kind == kind]
        if not mine:
            continue
        names = list(mine[0].rows)
        rows: dict[str, Any] = {}
        for name in names:
            rows[name] = {
                key: {
                    h: float(np.mean([getattr(r.rows[name], key)[h] for r in mine]))
                    for h in HORIZONS
                }
                for key in ("e_rms_mm", "e_max_mm", "val_e_rms_mm")
            }
        for name in names:
            for ref, key in (("impedance", "vs_impedance"), ("ridge", "vs_ridge")):
                if ref in rows:
                    rows[name][key] = {
                        h: 1.0 - rows[name]["e_rms_mm"][h] / rows[ref]["e_rms_mm"][h]
                        for h in HORIZONS
                    }
        out[kind] = {"folds": len(mine), "rows": rows}
    return out


def choose_on_validation(
    results: Sequence[FoldScores],
    candidates: Sequence[str] | None = None,
    *,
    kinds: Sequence[str] = HEADLINE_KINDS,
    horizon: int = HORIZONS[-1],
) -> tuple[str, dict[str, float]]:
    """The row with the lowest mean validation e_RMS at ``horizon`` over folds of ``kinds``.

    Only validation blocks (cut from the folds' training trials) are read: the test trials
    of the figures never choose anything.

    Returns:
        ``(row, {row: mean validation e_RMS (mm)})``.
    """
    mine = [r for r in results if r.fold.kind in kinds]
    if not mine:
        raise ValueError(f"no fold of kinds {list(kinds)} to choose on")
    names = candidates or list(mine[0].rows)
    scores = {n: float(np.mean([r.rows[n].val_e_rms_mm[horizon] for r in mine])) for n in names}
    return min(scores, key=lambda n: scores[n]), scores


def fold_record(r: FoldScores) -> dict[str, Any]:
    """JSON-ready record of one fold."""
    return {
        "kind": r.fold.kind,
        "name": r.fold.name,
        "train": [e.meta.episode_id for e in r.fold.train],
        "test": [e.meta.episode_id for e in r.fold.test],
        "rows": {
            n: {
                "e_rms_mm": str_keys(s.e_rms_mm),
                "e_max_mm": str_keys(s.e_max_mm),
                "val_e_rms_mm": str_keys(s.val_e_rms_mm),
                "fit_s": s.fit_s,
            }
            for n, s in r.rows.items()
        },
    }


def protocol_record(
    results: Sequence[FoldScores],
    recipes: Sequence[Recipe],
    config: CVConfig,
    *,
    head: Mapping[str, Any],
    bases: Mapping[str, str],
) -> dict[str, Any]:
    """The JSON record of a run, as a reader sees it (string keys).

    Args:
        results: :func:`run_protocol`'s output.
        recipes: The rows that were run (the learned ones are the choice's candidates).
        config: The shared settings.
        head: Leading keys (the bench's name, command, date, wall time).
        bases: Pre-trained bases by label: their checkpoint paths.

    Returns:
        ``head``, then ``config``, ``bases``, ``folds`` (:func:`fold_record`), ``summary``
        (:func:`summarize`) and, with a headline fold, ``chosen`` (:func:`choose_on_validation`
        over the learned rows).
    """
    learned = [r.name for r in recipes if r.learned]
    record = {
        **head,
        "config": {k: v for k, v in vars(config).items()},
        "bases": dict(bases),
        "folds": [fold_record(r) for r in results],
        "summary": summarize(results),
    }
    if any(r.fold.kind in ("new-shape", "new-person") for r in results):
        row, scores = choose_on_validation(results, learned)
        record["chosen"] = {"row": row, "scores": scores}
    return json.loads(json.dumps(record))  # string keys, as a reader sees them
