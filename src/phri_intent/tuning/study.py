"""The search loop: one worker of a shared Optuna study (:func:`tune`).

The paper (IV) obtains "the learning rate, decay function and optimizer" with Optuna.

One call of :func:`tune` is one *worker*: it joins (or creates) a study in a shared
storage and runs trials until the study holds ``n_trials`` finished trials, so any number
of workers, on one machine (journal file) or on many (PostgreSQL), share one budget. Each
trial trains a model on the training episodes and is scored on the validation episodes;
the split is by episode, never by window, so no validation window shares samples with a
training window.

Objective (minimised): the validation e_RMS of eq. 14 in mm over the full horizon N, as
:func:`phri_intent.training.window.train_model` reports it per epoch
(``EpochStats.val_e_rms_mm``), taken at the epoch whose weights the trainer returns (see
:func:`_objective_value`). Every epoch's value is reported to the pruner, which stops
trials that are worse than the median of earlier trials at the same epoch.

Robustness:

- The study stores a signature of what the objective depends on (search space, base
  configuration, data split, layout); a worker whose signature differs is refused with
  the differing keys named, so two searches can never be mixed in one study.
- Each trial records which process runs it (host, boot, pid, process start time) and,
  for storages without a native heartbeat (journal files), refreshes a heartbeat in its
  user attributes. Every worker, before each trial, fails RUNNING trials whose process is
  gone (same host) or whose heartbeat is older than the grace period (any host), so a
  worker killed mid-trial never leaves a trial stuck in RUNNING. RDB storages also use
  Optuna's own heartbeat (:mod:`phri_intent.tuning.workers`).
- Trials are claimed under a lock (a file lock next to a journal or SQLite file, an
  advisory lock on PostgreSQL) so that concurrent workers never run more than
  ``n_trials`` trials in total (:mod:`phri_intent.tuning.storage`).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from optuna.samplers import BaseSampler
from optuna.study import Study, StudyDirection
from optuna.trial import Trial, TrialState

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout
from phri_intent.data.windows import split_by_episode
from phri_intent.predict.config import ModelConfig
from phri_intent.training.config import TrainConfig, load_preset
from phri_intent.training.window import TrainResult, train_model
from phri_intent.tuning.space import (
    TUNED,
    Trainer,
    TrialSeededTPE,
    TuneConfig,
    configs_from_params,
    effective_space,
    suggest,
)
from phri_intent.tuning.storage import StorageHandle, TuneError, claim_lock, open_handle
from phri_intent.tuning.workers import (
    ATTR_WORKER,
    Heartbeat,
    claim_trial,
    fail_dead_trials,
    worker_identity,
)

#: Version of the study signature layout; bump when its meaning changes.
SIGNATURE_VERSION = 1

#: User attribute of a study: the signature of what its objective depends on.
ATTR_SIGNATURE = "phri_tune_signature"

# --------------------------------------------------------------------------------------
# Study signature


def _data_signature(episodes: Sequence[Episode], idx: np.ndarray) -> list[list[Any]]:
    out = []
    for i in idx:
        ep = episodes[int(i)]
        h = hashlib.sha256()
        for name in ("t", "x", "xd", "u_h", "x_ref_r"):
            h.update(np.ascontiguousarray(getattr(ep, name), dtype=np.float64).tobytes())
        out.append([ep.meta.episode_id, len(ep), h.hexdigest()[:16]])
    return out


def _signature(
    space: dict[str, list[Any]],
    model_config: ModelConfig,
    train_config: TrainConfig,
    layout: FeatureLayout,
    episodes: Sequence[Episode],
    train_idx: np.ndarray,
    val_idx: np.ndarray,
) -> dict[str, Any]:
    sig = {
        "version": SIGNATURE_VERSION,
        "objective": "val_e_rms_mm",
        "val_horizon": train_config.val_horizon or layout.horizon,
        "space": space,
        "base": {"model": model_config.to_dict(), "train": train_config.to_dict()},
        "layout": layout.to_dict(),
        "train_episodes": _data_signature(episodes, train_idx),
        "val_episodes": _data_signature(episodes, val_idx),
    }
    # Round-trip through JSON so it compares equal to what the storage gives back.
    return dict(json.loads(json.dumps(sig)))


def _comparable(sig: dict[str, Any]) -> dict[str, Any]:
    """The signature without the base values the search overrides anyway."""
    out = json.loads(json.dumps(sig))
    for table, key in TUNED.values():
        out.get("base", {}).get(table, {}).pop(key, None)
    return dict(out)


def _differences(stored: Any, mine: Any, prefix: str = "") -> list[str]:
    if isinstance(stored, dict) and isinstance(mine, dict):
        out: list[str] = []
        for k in sorted(set(stored) | set(mine)):
            out += _differences(stored.get(k), mine.get(k), f"{prefix}.{k}" if prefix else k)
        return out
    if stored != mine:
        return [
            f"{prefix}: study has {json.dumps(stored)[:120]}, this worker {json.dumps(mine)[:120]}"
        ]
    return []


# --------------------------------------------------------------------------------------
# Study


def _join_study(
    handle: StorageHandle,
    study_name: str,
    signature: dict[str, Any],
    sampler: BaseSampler,
    pruner: optuna.pruners.BasePruner,
) -> Study:
    try:
        study = optuna.create_study(
            storage=handle.storage,
            study_name=study_name,
            direction="minimize",
            sampler=sampler,
            pruner=pruner,
        )
        study.set_user_attr(ATTR_SIGNATURE, signature)
        return study
    except optuna.exceptions.DuplicatedStudyError:
        study = optuna.load_study(
            study_name=study_name, storage=handle.storage, sampler=sampler, pruner=pruner
        )
    if study._is_multi_objective() or study.direction != StudyDirection.MINIMIZE:  # noqa: SLF001
        raise TuneError(
            f"study {study_name!r} in {handle.where}: is not a single-objective minimisation "
            "study; it was not created by phri-intent tune, pick another study name"
        )
    stored = study.user_attrs.get(ATTR_SIGNATURE)
    for _ in range(50):  # the creator sets the signature right after creating the study
        if stored is not None:
            break
        time.sleep(0.1)
        stored = study.user_attrs.get(ATTR_SIGNATURE)
    if stored is None:
        if study.get_trials(deepcopy=False):
            raise TuneError(
                f"study {study_name!r} in {handle.where}: has trials but no phri-intent search "
                "signature; it was not created by phri-intent tune, pick another study name"
            )
        study.set_user_attr(ATTR_SIGNATURE, signature)
        return study
    diffs = _differences(_comparable(stored), _comparable(signature))
    if diffs:
        raise TuneError(
            f"study {study_name!r} in {handle.where} was created with a different search "
            f"(search space, base preset, layout or data); differences: {'; '.join(diffs[:6])}"
            + (f"; and {len(diffs) - 6} more" if len(diffs) > 6 else "")
            + ". Use a new --study name, or the same data and settings as the study."
        )
    return study


def trial_counts(study: Study) -> dict[str, int]:
    """Number of the study's trials per state name (every state, zeros included)."""
    counts = {s.name: 0 for s in TrialState}
    for t in study.get_trials(deepcopy=False):
        counts[t.state.name] += 1
    return counts


def tune(
    episodes: Sequence[Episode],
    *,
    n_trials: int,
    storage: str | None,
    study_name: str,
    timeout: float | None = None,
    base_preset: str | Path = "quick",
    seed: int = 0,
    config: TuneConfig | None = None,
    layout: FeatureLayout | None = None,
    trainer: Trainer | None = None,
) -> Study:
    """Run one search worker until the study holds ``n_trials`` finished trials.

    Start the same call in several processes or on several machines (same storage, study
    name, data and settings) to share the work. Trials killed with their worker are failed
    by the next worker and do not count; pruned trials count.

    Args:
        episodes: All episodes of the search; they are split by episode into training and
            validation (``config.val_fraction``, ``config.split_seed``). Hold test
            episodes out before calling.
        n_trials: Total finished (complete or pruned) trials the *study* should reach,
            counting those of earlier runs and of other workers.
        storage: Database URL or journal file path (see :func:`open_storage`); None:
            :data:`DEFAULT_STORAGE` in the working directory.
        study_name: Name of the study to create or join.
        timeout: Seconds after which this worker starts no new trial (a running trial is
            finished first); None: no limit.
        base_preset: Preset name or TOML file giving every setting that is not searched.
        seed: Seed of the sampler; trial ``n`` draws from ``(seed, n)``.
        config: Search space, split, pruning and heartbeat settings.
        layout: Feature layout (default: :class:`FeatureLayout` with the episodes' dof).
        trainer: Training function (default :func:`phri_intent.training.window.train_model`);
            tests pass a fake one.

    Returns:
        The study (``study.best_trial`` is the best complete trial so far).

    Raises:
        TuneError: Storage unreachable, study mismatch, too few or too short episodes.
        ValueError: Bad ``n_trials``, ``timeout`` or preset.
    """
    if isinstance(n_trials, bool) or not isinstance(n_trials, int) or n_trials < 1:
        raise ValueError(f"n_trials must be an integer >= 1, got {n_trials!r}")
    if timeout is not None and not timeout > 0:
        raise ValueError(f"timeout must be positive (s) or None, got {timeout!r}")
    if not isinstance(study_name, str) or not study_name.strip():
        raise ValueError(f"study_name must be a non-empty string, got {study_name!r}")
    cfg = config if config is not None else TuneConfig()
    train_fn: Trainer = trainer if trainer is not None else train_model
    eps = list(episodes)
    if len(eps) < 2:
        raise TuneError(
            f"tuning needs >= 2 episodes (training and validation are split by episode), "
            f"got {len(eps)}"
        )
    layout = layout or FeatureLayout(dof=eps[0].dof)
    base_model, base_train = load_preset(base_preset)
    train_idx, val_idx, _ = split_by_episode(
        len(eps), val_fraction=cfg.val_fraction, seed=cfg.split_seed
    )
    if val_idx.size == 0:
        raise TuneError(
            f"no validation episode from {len(eps)} episodes at val_fraction={cfg.val_fraction}"
        )
    need = layout.window + layout.horizon
    short = [eps[int(i)].meta.episode_id for i in val_idx if len(eps[int(i)]) < need]
    if short:
        raise TuneError(
            f"validation episode(s) {short} are shorter than k + N = {need} samples; "
            "they would give no validation window"
        )
    train_eps = [eps[int(i)] for i in train_idx]
    val_eps = [eps[int(i)] for i in val_idx]
    space = effective_space(cfg.space, base_train.epochs)
    signature = _signature(space, base_model, base_train, layout, eps, train_idx, val_idx)

    handle = open_handle(storage, cfg.heartbeat_interval, cfg.grace_period, cfg.connect_timeout)
    sampler = TrialSeededTPE(seed, cfg.sampler_startup_trials)
    pruner = optuna.pruners.MedianPruner(
        n_startup_trials=cfg.pruner_startup_trials, n_warmup_steps=cfg.pruner_warmup_epochs
    )
    study = _join_study(handle, study_name, signature, sampler, pruner)
    me = worker_identity()
    own_heartbeat = handle.kind == "journal"

    def objective(trial: Trial) -> float:
        trial.set_user_attr(ATTR_WORKER, me)
        params = suggest(trial, space)
        model_config, train_config = configs_from_params(params, base_model, base_train)
        best = math.inf

        def on_epoch(stats: Any) -> None:
            nonlocal best
            if stats.epoch == 0:
                return  # the untrained model: the same for every trial
            value = float(stats.val_e_rms_mm)
            if not math.isfinite(value):
                trial.set_user_attr("diverged_at_epoch", int(stats.epoch))
                raise optuna.TrialPruned(f"validation e_RMS is {value} at epoch {stats.epoch}")
            best = min(best, value)
            trial.report(best, step=int(stats.epoch))
            if trial.should_prune():
                raise optuna.TrialPruned(
                    f"pruned at epoch {stats.epoch}: best e_RMS so far {best:.4f} mm"
                )

        beat = Heartbeat(trial, cfg.heartbeat_interval) if own_heartbeat else None
        with beat if beat is not None else contextlib.nullcontext():
            result = train_fn(
                train_eps,
                val_eps,
                model_config=model_config,
                train_config=train_config,
                layout=layout,
                on_epoch=on_epoch,
            )
        value, best_epoch = _objective_value(result)
        trial.set_user_attr("best_epoch", best_epoch)
        trial.set_user_attr("train_wall_s", float(getattr(result, "wall_s", 0.0)))
        return value

    deadline = None if timeout is None else time.monotonic() + float(timeout)
    while deadline is None or time.monotonic() < deadline:
        fail_dead_trials(study, grace_period=cfg.grace_period)
        with claim_lock(handle, study_name):
            if not claim_trial(study, n_trials, me):
                break
        study.optimize(objective, n_trials=1)
    return study


def _objective_value(result: TrainResult) -> tuple[float, int]:
    """The validation e_RMS (mm) of the epoch whose weights the trainer returned.

    ``train_model`` keeps the best validation epoch, so this is the minimum over epochs
    (epoch 0, the untrained model, included): exactly the error of the model that
    ``train --config`` with the trial's settings would save.
    """
    by_epoch = {int(s.epoch): float(s.val_e_rms_mm) for s in result.history}
    if result.best_epoch not in by_epoch:
        raise TuneError(
            f"trainer returned best_epoch={result.best_epoch} absent from its history "
            f"(epochs {sorted(by_epoch)})"
        )
    value = by_epoch[result.best_epoch]
    if not math.isfinite(value):
        raise optuna.TrialPruned(f"validation e_RMS of the kept epoch is {value}")
    return value, int(result.best_epoch)


def load_tuned_study(storage: str | None, study_name: str) -> Study:
    """Open an existing study made by :func:`tune`.

    Raises:
        TuneError: Storage unreachable, no such study (the message lists the studies
            there) or a study not made by :func:`tune`.
    """
    handle = open_handle(storage, 30, 120, 10)
    try:
        study = optuna.load_study(study_name=study_name, storage=handle.storage)
    except KeyError:
        names = optuna.get_all_study_names(handle.storage)
        raise TuneError(
            f"no study named {study_name!r} in {handle.where}; studies there: "
            f"{names if names else 'none'}"
        ) from None
    if ATTR_SIGNATURE not in study.user_attrs:
        raise TuneError(
            f"study {study_name!r} in {handle.where} was not made by phri-intent tune "
            "(no search signature)"
        )
    return study
