"""What a forecast is worth to the person: the closed-loop forecast-value protocol (issue 26).

Every predictor in this project is scored offline on how close it comes to the path the tip
then took; the paper builds it for one purpose, that the controller assists the person with
less effort. This protocol measures that: it runs the CGT and the MPC at fixed alphas
(:data:`ALPHAS`) with each forecast (:data:`BASELINE_FORECASTS`, plus learned ones given as
checkpoints) on the same trials and seeds, and reports per cell and trial f_RMS (eq. 15),
the RMS distance from the simulated person's hidden intention and whether the trial
diverged (:func:`divergent_trials`), with and without the forecast guard
(:mod:`phri_intent.predict.guard`).

Trials and seeds are those of ``reproduce``'s controller stage: ``trials`` per trajectory,
seeded ``seed * 1000 + 10 j`` for the j-th trajectory (``collect``'s training seeds), so the
CGT at 0.8 with the fine-tuned model is ``reproduce``'s ``cgt_tl`` and the MPC at 0.8 / 0.95
its ``mpc_tl`` / ``mpc_tl_alpha_max``, to the digit. The paired t-tests and summaries are in
:mod:`phri_intent.experiment.paper.forecast_value_stats`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from phri_intent.control import CGTConfig, MPCConfig
from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.paper.mpc_comparison import COMPARISON_MPC, intent_rms_mm
from phri_intent.metrics import f_rms
from phri_intent.operator import SUBJECTS
from phri_intent.operator.population import is_drawn, person
from phri_intent.predict.base import Predictor
from phri_intent.predict.baselines import BASELINES, make_baseline
from phri_intent.predict.guard import ForecastGuard, GuardConfig
from phri_intent.predict.intention import IntentionBaseline
from phri_intent.sim import SimConfig, simulate_many
from phri_intent.sim.loop import IntentionOracle

#: The intention's physical baseline as a forecast name.
INTENTION_BASELINE = "intention-baseline"
#: The fixed assistance levels of the grid.
ALPHAS: tuple[float, ...] = (0.6, 0.8, 0.95, 0.99)
#: The controllers of the grid.
CONTROLLERS: tuple[str, ...] = ("cgt", "mpc")
#: Forecasts that need no checkpoint: no forecast (the nominal reference, the paper's
#: recording of D_0), constant velocity, the impedance rollout, the authors' held target
#: ``x + K F``, the intention's physical baseline (eq. 12 inverted,
#: :class:`~phri_intent.predict.intention.IntentionBaseline` at its default K_h) and the
#: intention oracle.
BASELINE_FORECASTS: tuple[str, ...] = (
    "none",
    "constant-velocity",
    "impedance",
    "human-target",
    INTENTION_BASELINE,
    "oracle",
)
#: Every name :func:`make_forecast` takes (a checkpoint path is taken too).
FORECAST_NAMES: tuple[str, ...] = ("none", *BASELINES, INTENTION_BASELINE, "oracle")
#: The reference forecasts of the paired tests and of the divergence ratio.
CV, ROLLOUT = "constant-velocity", "impedance"


class ForecastError(ValueError):
    """A forecast name that is neither a known forecast nor a checkpoint file."""


def make_forecast(name: str, layout: FeatureLayout | None = None) -> Predictor | None:
    """The predictor of a forecast name, or None for ``none`` (the nominal reference).

    Args:
        name: One of :data:`FORECAST_NAMES` or the path of a predictor checkpoint.
        layout: The loop's layout (None: the default 125/50 at 8 ms, 2 DoF).

    Raises:
        ForecastError: Neither a known name nor an existing file.
    """
    lay = FeatureLayout() if layout is None else layout
    if name == "none":
        return None
    if name == "oracle":
        return IntentionOracle(lay)
    if name in BASELINES:
        return make_baseline(name, lay)
    if name == INTENTION_BASELINE:
        return IntentionBaseline(lay, name=INTENTION_BASELINE)
    path = Path(name)
    if not path.is_file():
        raise ForecastError(
            f"unknown forecast {name!r}: expected one of {', '.join(FORECAST_NAMES)} or a "
            "predictor checkpoint file"
        )
    from phri_intent.predict.load import load_predictor

    return load_predictor(path)


def controller_config(controller: str, alpha: float) -> CGTConfig | MPCConfig:
    """The paper's CGT, or the comparison's MPC, at a fixed alpha in (0, 1)."""
    if isinstance(alpha, bool) or not isinstance(alpha, int | float) or not 0 < alpha < 1:
        raise ValueError(f"alpha must be a number in the open interval (0, 1), got {alpha!r}")
    if controller == "cgt":
        return CGTConfig.paper(2, float(alpha))
    if controller == "mpc":
        return COMPARISON_MPC.with_alpha(float(alpha))
    raise ValueError(f"the forecast-value grid runs cgt or mpc, got controller {controller!r}")


@dataclass(frozen=True)
class ForecastValueConfig:
    """The grid: controllers x alphas x forecasts x subjects, guard off and on.

    Attributes:
        subjects: Simulated subjects: names in :data:`phri_intent.operator.SUBJECTS`, or
            people kept aside, ``aside-<seed>-<index>``
            (:func:`phri_intent.operator.population.draw_people`).
        trajectories: Nominal trajectories, ``trials`` episodes each.
        trials: Episodes per trajectory and subject, >= 2 (the t-tests pair them).
        seed: Seed of the trials, as ``reproduce``'s controller stage gives it (90 for
            ``--seed 0``).
        alphas: Fixed alphas, each in (0, 1).
        controllers: ``cgt`` and/or ``mpc``.
        guard: The guard of the guarded rows; None runs the unguarded rows only.
        unguarded: Whether to run the unguarded rows too.
        divergence_m: A trial diverges if its tip is ever this far from the intention (m) ...
        divergence_ratio: ... or its f_RMS exceeds this many times constant velocity's on
            the same trial (unguarded).
    """

    subjects: tuple[str, ...] = ("cautious",)
    trajectories: tuple[str, ...] = ("linear", "curved", "sine")
    trials: int = 6
    seed: int = 90
    alphas: tuple[float, ...] = ALPHAS
    controllers: tuple[str, ...] = CONTROLLERS
    guard: GuardConfig | None = field(default_factory=GuardConfig)
    unguarded: bool = True
    divergence_m: float = 0.1
    divergence_ratio: float = 3.0

    def __post_init__(self) -> None:
        for name in ("subjects", "trajectories", "alphas", "controllers"):
            v = tuple(getattr(self, name))
            if not v:
                raise ValueError(f"ForecastValueConfig.{name} must not be empty")
            object.__setattr__(self, name, v)
        for s in self.subjects:
            if s not in SUBJECTS and not is_drawn(s):
                raise ValueError(
                    f"ForecastValueConfig.subjects: unknown subject {s!r}; built-in: "
                    f"{', '.join(SUBJECTS)}, or a drawn person aside-<seed>-<index>"
                )
        for c in self.controllers:
            controller_config(c, 0.8)
        for a in self.alphas:
            controller_config("cgt", a)
        if isinstance(self.trials, bool) or not isinstance(self.trials, int) or self.trials < 2:
            raise ValueError(
                f"ForecastValueConfig.trials must be an integer >= 2, got {self.trials!r}"
            )
        if self.guard is None and not self.unguarded:
            raise ValueError("ForecastValueConfig: no guard and no unguarded rows: nothing to run")
        if not (self.divergence_m > 0 and self.divergence_ratio > 1):
            raise ValueError(
                "ForecastValueConfig.divergence_m must be > 0 m and divergence_ratio > 1, got "
                f"{self.divergence_m!r}, {self.divergence_ratio!r}"
            )


def simulate_cell(
    controller: str,
    alpha: float,
    predictor: Predictor | None,
    config: ForecastValueConfig,
    guard: GuardConfig | None,
    subjects: Sequence[str] | None = None,
) -> tuple[list[Episode], dict[str, float]]:
    """Every subject's trials of one cell in one vectorised loop.

    Returns:
        The episodes (subject by subject, trajectory by trajectory) and the guard's counters
        summed over the loops (empty without a guard).
    """
    cc = controller_config(controller, alpha)
    configs = [
        SimConfig(
            trajectory=traj,
            subject=person(s) if is_drawn(s) else s,
            controller=controller,
            episodes=config.trials,
            seed=config.seed * 1000 + j * 10,  # collect's train seeds, as reproduce's
            controller_config=cc,
        )
        for s in (config.subjects if subjects is None else subjects)
        for j, traj in enumerate(config.trajectories)
    ]
    g = None if guard is None else ForecastGuard(guard, configs[0].layout)
    log: list[dict[str, Any]] = []
    eps = simulate_many(configs, predictor, controller_log=log, guard=g)
    stats: dict[str, float] = {}
    for entry in log:
        for k, v in entry.get("guard", {}).items():
            stats[k] = max(stats.get(k, 0), v) if k.startswith("max") else stats.get(k, 0) + v
    return eps, stats


def divergent_trials(
    max_dev_m: Sequence[float],
    f: Sequence[float],
    f_cv: Sequence[float],
    config: ForecastValueConfig,
) -> list[bool]:
    """Per trial: the tip was ever ``divergence_m`` from the intention, or f_RMS > ratio x CV's."""
    return [
        bool(d > config.divergence_m or fi > config.divergence_ratio * fc)
        for d, fi, fc in zip(max_dev_m, f, f_cv, strict=True)
    ]


def run_forecast_value(
    config: ForecastValueConfig,
    learned: Mapping[str, Predictor] | None = None,
    *,
    forecasts: Sequence[str] = BASELINE_FORECASTS,
    on_cell: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Run the grid and return its cells (the ``forecast_value`` record).

    Args:
        config: The grid.
        learned: Learned forecasts by name (``path-lstm``, ``intention``), each run like a
            baseline.
        forecasts: The baseline forecasts to run (:data:`BASELINE_FORECASTS` names);
            constant velocity is always run (the divergence ratio and the tests need it).
        on_cell: Called with each finished cell (progress).

    Returns:
        ``{"config": ..., "cells": [...]}``; a cell holds ``controller``, ``alpha``,
        ``forecast``, ``subject``, ``guard`` (bool), per-trial ``f_rms_n``,
        ``intent_rms_mm``, ``max_intent_dev_mm`` and ``divergent_trials``, the count
        ``divergent`` and, guarded, the guard's counters ``fallbacks``.
    """
    names = [CV, *[f for f in forecasts if f != CV]]
    for nm in names:
        if nm not in BASELINE_FORECASTS:
            raise ForecastError(f"unknown baseline forecast {nm!r}; expected {BASELINE_FORECASTS}")
    preds: dict[str, Predictor | None] = {nm: make_forecast(nm) for nm in names}
    preds.update(dict(learned or {}))
    guards: list[GuardConfig | None] = ([None] if config.unguarded else []) + (
        [config.guard] if config.guard is not None else []
    )
    cells: list[dict[str, Any]] = []
    for controller in config.controllers:
        for alpha in config.alphas:
            cv_f: dict[str, list[float]] = {}
            for name, pred in preds.items():
                for g in guards:
                    eps, gstats = simulate_cell(controller, alpha, pred, config, g)
                    per = len(config.trajectories) * config.trials
                    for si, subject in enumerate(config.subjects):
                        sub = eps[si * per : (si + 1) * per]
                        f = [float(f_rms(e.u_h, e.t)) for e in sub]
                        if name == CV and subject not in cv_f:
                            cv_f[subject] = f  # unguarded (the guard leaves CV as it is)
                        dev = [float(np.max(np.linalg.norm(e.x - e.x_ref_h, axis=1))) for e in sub]
                        div = divergent_trials(dev, f, cv_f[subject], config)
                        cell: dict[str, Any] = {
                            "controller": controller,
                            "alpha": float(alpha),
                            "forecast": name,
                            "subject": subject,
                            "guard": g is not None,
                            "f_rms_n": f,
                            "intent_rms_mm": [intent_rms_mm(e) for e in sub],
                            "max_intent_dev_mm": [v * 1000.0 for v in dev],
                            "divergent_trials": div,
                            "divergent": int(sum(div)),
                        }
                        if g is not None:
                            cell["fallbacks"] = gstats  # over every subject of the loop
                        cells.append(cell)
                        if on_cell is not None:
                            on_cell(cell)
    return {"config": config_dict(config), "cells": cells}


def config_dict(config: ForecastValueConfig) -> dict[str, Any]:
    """The grid's configuration as JSON."""
    return {
        "subjects": list(config.subjects),
        "trajectories": list(config.trajectories),
        "trials_per_trajectory": config.trials,
        "seed": config.seed,
        "alphas": list(config.alphas),
        "controllers": list(config.controllers),
        "guard": None if config.guard is None else vars(config.guard).copy(),
        "divergence_m": config.divergence_m,
        "divergence_ratio": config.divergence_ratio,
    }
