"""Summaries of the folds: mean +- std per person and pooled, H50 gains and wins."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from phri_intent.experiment.protocols.sim_to_real.folds import FoldResult
from phri_intent.experiment.protocols.sim_to_real.recipes import ROWS
from phri_intent.metrics import H_LONG, H_LONG_KEY, HORIZONS, mean_std

#: ``gain_h50`` keys: ``1 - e(row) / e(other)`` of the mean e_RMS at H50.
GAINS: tuple[tuple[str, str, str], ...] = (
    ("vs_real_only", "sim+ft-fc", "real-only"),
    ("vs_constant_velocity", "sim+ft-fc", "constant-velocity"),
    ("ft_all_vs_real_only", "sim+ft-all", "real-only"),
    ("ft_all_vs_constant_velocity", "sim+ft-all", "constant-velocity"),
    ("twin_vs_real_only", "sim+twin", "real-only"),
    ("twin_vs_constant_velocity", "sim+twin", "constant-velocity"),
    ("mem_vs_real_only_mem", "sim+ft-fc+mem", "real-only+mem"),
    ("mem_vs_real_only", "sim+ft-fc+mem", "real-only"),
    ("mem_vs_constant_velocity", "sim+ft-fc+mem", "constant-velocity"),
    ("mem_vs_constant_velocity_mem", "sim+ft-fc+mem", "constant-velocity+mem"),
)

#: ``wins_h50`` pairs: on how many held-out trials ``row`` beats ``other`` at H50.
WINS: tuple[tuple[str, str], ...] = (
    ("sim+ft-fc", "real-only"),
    ("sim+ft-fc", "constant-velocity"),
    ("sim+ft-all", "real-only"),
    ("sim+ft-all", "constant-velocity"),
    ("sim+twin", "real-only"),
    ("sim+twin", "constant-velocity"),
    ("sim+ft-fc+mem", "real-only+mem"),
    ("sim+ft-fc+mem", "constant-velocity"),
)


def summarize(folds: Sequence[FoldResult]) -> dict[str, Any]:
    """Mean +- std across held-out trials, per person and pooled, and the H50 gains.

    Returns:
        ``{group: {"n_trials", "rows": {row: {"H": {"e_rms_mm", "e_rms_std_mm", "e_max_mm",
        "e_max_std_mm"}}}, "val_e_rms_h50_mm": {row: mean}, "gain_h50": {...},
        "wins_h50": {...}}}`` for each person and ``"pooled"``. A gain (:data:`GAINS`) is
        ``1 - e(row) / e(other)`` of the mean e_RMS at H50 across held-out trials.
    """
    groups: dict[str, list[FoldResult]] = {}
    for f in folds:
        groups.setdefault(f.person, []).append(f)
    groups["pooled"] = list(folds)
    out: dict[str, Any] = {}
    for g, members in groups.items():
        rows: dict[str, Any] = {}
        for row in ROWS:
            hz: dict[str, dict[str, float]] = {}
            for h in HORIZONS:
                rm, rs = mean_std([f.scores[row].trials[0].e_rms_mm[h] for f in members])
                xm, xs = mean_std([f.scores[row].trials[0].e_max_mm[h] for f in members])
                hz[str(h)] = {
                    "e_rms_mm": rm,
                    "e_rms_std_mm": rs,
                    "e_max_mm": xm,
                    "e_max_std_mm": xs,
                }
            rows[row] = hz
        h50 = {row: rows[row][H_LONG_KEY]["e_rms_mm"] for row in ROWS}
        out[g] = {
            "n_trials": len(members),
            "rows": rows,
            "val_e_rms_h50_mm": {
                row: float(np.mean([f.val_e_rms_h50_mm[row] for f in members])) for row in ROWS
            },
            "gain_h50": {key: 1.0 - h50[row] / h50[other] for key, row, other in GAINS},
            "wins_h50": {
                f"{row}_beats_{other}": int(
                    sum(
                        f.scores[row].trials[0].e_rms_mm[H_LONG]
                        < f.scores[other].trials[0].e_rms_mm[H_LONG]
                        for f in members
                    )
                )
                for row, other in WINS
            },
        }
    return out
