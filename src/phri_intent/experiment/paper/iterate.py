"""Algorithm 1: iterative training with the model in the loop (paper II-C).

D_0 is recorded with no model (the CGT takes the nominal reference as the human's) and
trains M_0. Then D_k is recorded with M_{k-1} in the loop (the CGT takes the 20th
predicted point as the human reference, so the robot assists and the person's forces
change) and M_k is trained on it starting from M_{k-1}'s weights. M_k is scored on test
repetitions recorded with M_k itself in the loop, which is the data it will meet in use.
The loop stops when |e_RMS^{k} - e_RMS^{k-1}| < tol (after ``min_iterations``) or at
``max_iterations``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.paper.collect import Collection, collect
from phri_intent.experiment.paper.config import ExperimentConfig
from phri_intent.experiment.paper.progress import Hooks, StageCallback, _noop, hooks_from
from phri_intent.metrics import HORIZONS
from phri_intent.predict.base import Predictor
from phri_intent.predict.baselines import BASELINES, make_baseline
from phri_intent.predict.evaluate import evaluate
from phri_intent.predict.window import LSTMPredictor
from phri_intent.training.config import TrainConfig, load_preset
from phri_intent.training.window import WindowTrainResult, train_model


@dataclass
class IterationRecord:
    """One model M_k of the iterations.

    Attributes:
        model: ``"M0"``, ``"M1"``, ...
        predictor: The trained model.
        train_wall_s: Training wall time (s).
        collect_robot_s: Robot time of the data it was trained on (s).
        scores: ``evaluate(...).to_json_dict()`` of the model on its own closed-loop test set.
        baselines: The same for each baseline on that test set.
        test: The test episodes (recorded with this model in the loop).
        history: Per-epoch training statistics (as dicts).
    """

    model: str
    predictor: LSTMPredictor
    train_wall_s: float
    collect_robot_s: float
    scores: dict[str, Any]
    baselines: dict[str, dict[str, Any]]
    test: list[Episode]
    history: list[dict[str, float]] = field(default_factory=list)

    def e_rms(self, horizon: int) -> float:
        """Mean e_RMS (mm) at ``horizon`` on the closed-loop test set."""
        return float(self.scores["horizons"][str(horizon)]["e_rms_mm"])


def score(predictor: Predictor, episodes: list[Episode]) -> dict[str, Any]:
    """Evaluate ``predictor`` on ``episodes`` at the paper's horizons (JSON-able dict)."""
    return evaluate(predictor, episodes, horizons=HORIZONS).to_json_dict()


def score_baselines(episodes: list[Episode], layout: FeatureLayout) -> dict[str, dict[str, Any]]:
    """Score every baseline predictor on ``episodes``."""
    return {name: score(make_baseline(name, layout), episodes) for name in BASELINES}


def scored(
    hooks: Hooks, desc: str, predictor: Predictor, episodes: list[Episode], layout: FeatureLayout
) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """:func:`score` of ``predictor`` and :func:`score_baselines`, timed as ``evaluate``."""
    with hooks.part("evaluate", desc, 1 + len(BASELINES), "model") as tick:
        own = score(predictor, episodes)
        tick(1)
        base = {}
        for n, name in enumerate(BASELINES):
            base[name] = score(make_baseline(name, layout), episodes)
            tick(n + 2)
    return own, base


def trained(
    hooks: Hooks, desc: str, train_config: TrainConfig, fit: Any, **kwargs: Any
) -> WindowTrainResult:
    """``fit(..., train_config=train_config, on_epoch=...)`` timed as ``train``, with a bar.

    ``fit`` is a window trainer (``train_model`` or ``finetune``); its epochs tick the bar.
    """
    with hooks.part("train", desc, train_config.epochs, "epoch") as tick:
        result: WindowTrainResult = fit(
            train_config=train_config, on_epoch=lambda st: tick(st.epoch), **kwargs
        )
    return result


def _history_dicts(result: Any) -> list[dict[str, float]]:
    out = []
    for h in result.history:
        out.append({k: float(v) for k, v in vars(h).items() if isinstance(v, int | float)})
    return out


def collect_training(
    config: ExperimentConfig,
    *,
    seed: int,
    predictor: Predictor | None,
    progress: Callable[[int, int], None] | None = None,
) -> Collection:
    """A training collection D_k: the base subject under CGT on the training trajectories.

    ``config.episodes_per_trajectory`` training and ``config.val_episodes_per_trajectory``
    validation repetitions per trajectory, no test split, ``predictor`` in the loop;
    ``progress(done, total)`` gets the simulated steps.
    """
    return collect(
        progress=progress,
        trajectories=config.trajectories,
        subject=config.base_subject,
        controller="cgt",
        n_train=config.episodes_per_trajectory,
        n_val=config.val_episodes_per_trajectory,
        n_test=0,
        seed=seed,
        predictor=predictor,
    )


def run_iterations(
    config: ExperimentConfig,
    *,
    on_stage: StageCallback = _noop,
    layout: FeatureLayout | None = None,
    hooks: Hooks | None = None,
) -> list[IterationRecord]:
    """Run Algorithm 1 on the base subject over the training trajectories.

    Args:
        config: Experiment configuration.
        on_stage: Progress callback (used when ``hooks`` is not given).
        layout: Feature layout (default: the paper's k=125, N=50, 2 DoF).
        hooks: Progress lines, bars and the time per part (simulate, train, evaluate).

    Returns:
        One record per trained model M_0..M_K.
    """
    h = hooks_from(on_stage, hooks)
    layout = layout or FeatureLayout()
    model_config, train_config = load_preset(config.preset)
    if config.epochs is not None:
        train_config = replace(train_config, epochs=config.epochs)
    train_config = replace(train_config, stride=config.window_stride)
    records: list[IterationRecord] = []
    predictor: LSTMPredictor | None = None
    data: Collection | None = None
    for k in range(config.max_iterations):
        name = f"M{k}"
        in_loop = "no model" if predictor is None else f"M{k - 1}"
        if data is None:
            h.on_stage("iterate", f"recording D{k} with {in_loop} in the loop")
            with h.part("simulate", f"D{k}, {in_loop} in the loop", 1, "step") as tick:
                data = collect_training(
                    config, seed=config.seed * 100 + k, predictor=predictor, progress=tick
                )
        h.on_stage("iterate", f"training {name} on D{k} ({len(data.train)} episodes)")
        t0 = time.perf_counter()
        result = trained(
            h,
            f"training {name}",
            train_config,
            train_model,
            train_episodes=data.train,
            val_episodes=data.val,
            model_config=model_config,
            layout=layout,
            init=predictor,  # M_k starts from M_{k-1}'s weights (paper II-C)
        )
        wall = time.perf_counter() - t0
        model = result.predictor
        h.on_stage("iterate", f"recording {name}'s closed-loop data (next D and its test set)")
        # The data recorded with M_k in the loop both scores M_k (its test split) and
        # trains M_{k+1} (its train/val splits): that is D_{k+1} of Algorithm 1.
        with h.part("simulate", f"D{k + 1}, {name} in the loop", 1, "step") as tick:
            nxt = collect(
                trajectories=config.trajectories,
                subject=config.base_subject,
                controller="cgt",
                n_train=config.episodes_per_trajectory if k + 1 < config.max_iterations else 0,
                n_val=config.val_episodes_per_trajectory if k + 1 < config.max_iterations else 0,
                n_test=config.test_episodes_per_trajectory,
                seed=config.seed * 100 + k + 1,
                predictor=model,
                progress=tick,
            )
        own, base = scored(h, f"scoring {name}", model, nxt.test, layout)
        rec = IterationRecord(
            model=name,
            predictor=model,
            train_wall_s=wall,
            collect_robot_s=data.robot_time_s,
            scores=own,
            baselines=base,
            test=nxt.test,
            history=_history_dicts(result),
        )
        records.append(rec)
        h.on_stage(
            "iterate",
            f"{name}: e_RMS H{config.stop_horizon} = {rec.e_rms(config.stop_horizon):.2f} mm "
            f"(train {wall:.0f} s)",
        )
        predictor = model
        data = nxt
        if len(records) >= max(2, config.min_iterations):
            delta = abs(
                records[-1].e_rms(config.stop_horizon) - records[-2].e_rms(config.stop_horizon)
            )
            if delta < config.tol_mm:
                h.on_stage("iterate", f"stop: |delta e_RMS| = {delta:.3f} mm < tol {config.tol_mm}")
                break
    return records
