"""Transfer learning (paper II-D, III-C) and the controller comparison (III-D).

Case I: a trajectory not used in training; Case II: new subjects, each with their own
fine-tuned model; Case III: the base subject co-carrying the panel. In every case a small
dataset D_TL is recorded with the iterated model M_K in the loop, M_TL is obtained by
freezing the LSTM and fine-tuning the FC layers, and both M_K and M_TL are scored on the
same held-out repetitions (recorded with M_K in the loop), so the comparison is paired.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy import stats

from phri_intent.data.episode import Episode
from phri_intent.experiment.paper.collect import Collection, collect, split_by_subject
from phri_intent.experiment.paper.config import ExperimentConfig
from phri_intent.experiment.paper.iterate import collect_training, score, scored, trained
from phri_intent.experiment.paper.progress import Hooks, StageCallback, _noop, hooks_from
from phri_intent.metrics import f_rms
from phri_intent.predict.base import Predictor
from phri_intent.predict.window import LSTMPredictor
from phri_intent.training.config import load_preset
from phri_intent.training.transfer import finetune
from phri_intent.training.window import train_model


@dataclass
class TransferRecord:
    """One transfer: before/after scores and costs.

    Attributes:
        case: ``"case_I"``, ``"case_II"`` or ``"case_III"``.
        label: Who/what was transferred to (subject name, trajectory, object).
        before: Scores of M_K on the held-out repetitions.
        after: Scores of M_TL on the same repetitions.
        baselines: Baseline scores on the same repetitions.
        collect_robot_s: Robot time of D_TL (train + validation) (s).
        train_wall_s: Fine-tuning wall time (s).
        predictor: M_TL.
        test: The held-out repetitions.
        best_epoch: Fine-tuning epoch M_TL holds, chosen on D_TL's validation episodes
            (0: no epoch beat M_K there, so M_TL is M_K).
        epochs: Fine-tuning epochs run.
    """

    case: str
    label: str
    before: dict[str, Any]
    after: dict[str, Any]
    baselines: dict[str, dict[str, Any]]
    collect_robot_s: float
    train_wall_s: float
    predictor: LSTMPredictor
    test: list[Episode]
    best_epoch: int = -1
    epochs: int = 0


def record_transfer_data(
    base: Predictor,
    config: ExperimentConfig,
    *,
    subjects: Sequence[str],
    trajectories: Sequence[str],
    obj: str | None,
    seed: int,
    hooks: Hooks | None = None,
) -> dict[str, Collection]:
    """Record D_TL (train, validation, held-out test) with ``base`` in the loop.

    Several subjects are recorded in one vectorised loop and returned apart.
    """
    h = hooks_from(None, hooks)
    with h.part("simulate", f"D_TL, {len(subjects)} subject(s)", 1, "step") as tick:
        pooled = collect(
            progress=tick,
            trajectories=trajectories,
            subject=list(subjects),
            controller="cgt",
            n_train=config.transfer_episodes_per_trajectory,
            n_val=1,
            n_test=config.transfer_test_episodes_per_trajectory,
            seed=seed,
            predictor=base,
            obj=obj,
        )
    return split_by_subject(pooled, subjects)


def transfer(
    base: LSTMPredictor,
    data: Collection,
    config: ExperimentConfig,
    *,
    case: str,
    label: str,
    on_stage: StageCallback = _noop,
    hooks: Hooks | None = None,
) -> TransferRecord:
    """Fine-tune the FC layers of ``base`` on ``data`` (D_TL), score before and after."""
    h = hooks_from(on_stage, hooks)
    _, train_config = load_preset(config.preset)
    train_config = replace(train_config, epochs=config.transfer_epochs, stride=config.window_stride)
    h.on_stage(case, f"{label}: fine-tuning the FC layers ({len(data.train)} episodes)")
    t0 = time.perf_counter()
    result = trained(
        h,
        f"fine-tuning {label}",
        train_config,
        finetune,
        predictor=base,
        train_episodes=data.train,
        val_episodes=data.val,
    )
    wall = time.perf_counter() - t0
    before, baselines = scored(h, f"scoring M_K on {label}", base, data.test, base.layout)
    with h.part("evaluate", f"scoring M_TL on {label}", 1, "model"):
        after = score(result.predictor, data.test)
    rec = TransferRecord(
        case=case,
        label=label,
        before=before,
        after=after,
        baselines=baselines,
        collect_robot_s=data.robot_time_s,
        train_wall_s=wall,
        predictor=result.predictor,
        test=data.test,
        best_epoch=result.best_epoch,
        epochs=len(result.history) - 1,
    )
    h.on_stage(
        case,
        f"{label}: e_RMS H50 {rec.before['horizons']['50']['e_rms_mm']:.2f} -> "
        f"{rec.after['horizons']['50']['e_rms_mm']:.2f} mm",
    )
    return rec


#: Epochs of the paper-form M_K per epoch of one iteration (it is trained once, from
#: scratch, where M_K had K + 1 warm-started trainings).
ABSOLUTE_EPOCH_FACTOR = 2


def absolute_model(
    m_k: LSTMPredictor,
    config: ExperimentConfig,
    *,
    seed: int,
    on_stage: StageCallback = _noop,
    hooks: Hooks | None = None,
) -> LSTMPredictor:
    """M_K in the paper's own form: absolute inputs and outputs (II-B), for Case I.

    The library's default model is a residual over a physical rollout in a frame centred
    on the current position, so a new path shape does not surprise it and Case I cannot
    show what the paper measured. This model has M_K's architecture with
    ``output = inputs = "absolute"``, trained from scratch on a collection recorded with
    M_K in the loop on the training trajectories (what D_{K+1} would be), for
    :data:`ABSOLUTE_EPOCH_FACTOR` times an iteration's epochs.
    """
    h = hooks_from(on_stage, hooks)
    h.on_stage("case_I", "recording training data for the paper-form (absolute) M_K")
    with h.part("simulate", "D for the absolute M_K", 1, "step") as tick:
        data = collect_training(config, seed=seed, predictor=m_k, progress=tick)
    _, train_config = load_preset(config.preset)
    epochs = (config.epochs or train_config.epochs) * ABSOLUTE_EPOCH_FACTOR
    train_config = replace(train_config, epochs=epochs, stride=config.window_stride)
    model_config = replace(m_k.config, output="absolute", inputs="absolute")
    h.on_stage("case_I", f"training the absolute M_K ({len(data.train)} episodes, {epochs} epochs)")
    result = trained(
        h,
        "training the absolute M_K",
        train_config,
        train_model,
        train_episodes=data.train,
        val_episodes=data.val,
        model_config=model_config,
        layout=m_k.layout,
    )
    model = result.predictor
    model.name = "lstm-absolute"
    return model


@dataclass
class ControllerComparison:
    """Force RMS (eq. 15) per trial for MG, IMP and CGT with the fine-tuned model.

    Attributes:
        f_rms_n: Controller name -> per-trial f_RMS (N), trials in the same order.
        p_values: Welch t-test p-value per pair (``cgt_tl_vs_mg``, ``cgt_tl_vs_imp``,
            ``mg_vs_imp``).
        p_values_paired: Paired t-test p-values (the trials share seeds across controllers).
        subject: Subject of the comparison.
        episodes: Controller name -> the episodes.
    """

    f_rms_n: dict[str, list[float]]
    p_values: dict[str, float]
    p_values_paired: dict[str, float]
    subject: str
    episodes: dict[str, list[Episode]]


def compare_controllers(
    predictor_tl: Predictor,
    config: ExperimentConfig,
    *,
    subject: str,
    seed: int,
    on_stage: StageCallback = _noop,
    hooks: Hooks | None = None,
) -> ControllerComparison:
    """Run MG, IMP and CGT (+M_TL) on the same subject, trajectories and seeds."""
    h = hooks_from(on_stage, hooks)
    runs: dict[str, list[Episode]] = {}
    for key, controller, predictor in (
        ("mg", "mg", None),
        ("imp", "imp", None),
        ("cgt_tl", "cgt", predictor_tl),
    ):
        h.on_stage(
            "controllers", f"{key}: {config.controller_trials_per_trajectory} trials per trajectory"
        )
        with h.part("controllers", f"{key} trials", 1, "step") as tick:
            data = collect(
                trajectories=config.trajectories,
                subject=subject,
                controller=controller,
                n_train=config.controller_trials_per_trajectory,
                n_val=0,
                n_test=0,
                seed=seed,  # the same seed for every controller: same obstacles and noise
                predictor=predictor,
                progress=tick,
            )
        runs[key] = data.train
    f = {k: [float(f_rms(ep.u_h, ep.t)) for ep in eps] for k, eps in runs.items()}
    pairs = (("cgt_tl", "mg"), ("cgt_tl", "imp"), ("mg", "imp"))
    p = {
        f"{a}_vs_{b}": float(stats.ttest_ind(f[a], f[b], equal_var=False).pvalue) for a, b in pairs
    }
    pp = {f"{a}_vs_{b}": float(stats.ttest_rel(f[a], f[b]).pvalue) for a, b in pairs}
    h.on_stage(
        "controllers",
        "f_RMS mean: " + ", ".join(f"{k} {np.mean(v):.2f} N" for k, v in f.items()),
    )
    return ControllerComparison(
        f_rms_n=f, p_values=p, p_values_paired=pp, subject=subject, episodes=runs
    )
