"""``reproduce``'s ``forecast_value`` stage: the cells of the forecast-value claims.

The full grid (every alpha, forecast and subject) is the bench's
(``bench/forecast_value.py``); ``reproduce`` runs only what its claims read, on the
controller stage's subject, trials and seeds: CGT at 0.8 and the MPC at 0.95 and 0.99, with
constant velocity, the impedance rollout, the intention's physical baseline, the fine-tuned
path model and the oracle (and an intention model where the run holds one), guard off and on.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from phri_intent.experiment.paper.config import ExperimentConfig
from phri_intent.experiment.paper.forecast_value import (
    INTENTION_BASELINE,
    ForecastValueConfig,
    run_forecast_value,
)
from phri_intent.experiment.paper.forecast_value_stats import summarize
from phri_intent.experiment.paper.iterate import StageCallback, _noop
from phri_intent.predict.base import Predictor
from phri_intent.predict.load import load_predictor

#: (controller, alphas) the stage runs: the claims' cells.
STAGE_GRID: tuple[tuple[str, tuple[float, ...]], ...] = (("cgt", (0.8,)), ("mpc", (0.95, 0.99)))
#: Baseline forecasts the stage runs.
STAGE_FORECASTS: tuple[str, ...] = ("constant-velocity", "impedance", INTENTION_BASELINE, "oracle")


def run_forecast_value_stage(
    out: Path,
    config: ExperimentConfig,
    models: dict[str, Path],
    *,
    seed: int,
    on_stage: StageCallback = _noop,
) -> dict[str, Any]:
    """The stage's result: ``cells``, ``models`` (relative to ``out``) and ``summary``.

    Args:
        out: The run folder.
        config: The experiment (its first transfer subject, trajectories and controller
            trials).
        models: Learned forecasts by name (``path-lstm``, ``intention``): checkpoint paths.
        seed: The controller stage's seed.
        on_stage: Progress callback.
    """
    learned: dict[str, Predictor] = {name: load_predictor(p) for name, p in models.items()}
    cells: list[dict[str, Any]] = []
    for controller, alphas in STAGE_GRID:
        fv = ForecastValueConfig(
            subjects=(config.transfer_subjects[0],),
            trajectories=tuple(config.trajectories),
            trials=config.controller_trials_per_trajectory,
            seed=seed,
            alphas=alphas,
            controllers=(controller,),
        )
        on_stage("forecast_value", f"{controller} at alpha {', '.join(map(str, alphas))}")
        cells += run_forecast_value(fv, learned, forecasts=STAGE_FORECASTS)["cells"]
    return {
        "cells": cells,
        "models": {k: str(Path(p).resolve().relative_to(out.resolve())) for k, p in models.items()},
        "summary": summarize(cells),
    }
