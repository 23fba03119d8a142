"""What a search samples: the search space, the search settings and the sampler.

:class:`SearchSpace` lists the hyperparameters searched (the paper, IV: "the learning
rate, decay function and optimizer", plus the LSTM's size); :class:`TuneConfig` the
split, pruning and heartbeat settings of a search; :func:`configs_from_params` applies a
trial's parameters to the base preset's configs. The sampler is TPE seeded per trial
(:class:`TrialSeededTPE`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from optuna.distributions import BaseDistribution
from optuna.samplers import BaseSampler, TPESampler
from optuna.study import Study
from optuna.trial import FrozenTrial, Trial, TrialState

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout
from phri_intent.predict.config import ModelConfig
from phri_intent.training.config import OPTIMIZERS, TrainConfig
from phri_intent.training.window import TrainResult

# --------------------------------------------------------------------------------------
# Configuration


@dataclass(frozen=True)
class SearchSpace:
    """The hyperparameters searched and their ranges.

    Everything else comes from the base preset.

    Attributes:
        lr: (low, high) initial learning rate, sampled log-uniformly.
        lr_final_factor: (low, high) learning rate at the end of the decay as a fraction
            of the initial one, sampled log-uniformly (1 = no decay).
        decay_epochs: (low, high) epochs over which the learning rate decays to its final
            value (integers; clipped by the preset's epoch count).
        optimizers: Optimizer names to choose from (subset of :data:`OPTIMIZERS`).
        hidden: LSTM hidden sizes to choose from (units per layer).
        layers: (low, high) number of stacked LSTM layers (integers).
    """

    lr: tuple[float, float] = (1e-4, 1e-2)
    lr_final_factor: tuple[float, float] = (0.01, 1.0)
    decay_epochs: tuple[int, int] = (1, 25)
    optimizers: tuple[str, ...] = OPTIMIZERS
    hidden: tuple[int, ...] = (32, 64, 128, 250)
    layers: tuple[int, int] = (1, 3)

    def __post_init__(self) -> None:
        for name in ("lr", "lr_final_factor", "decay_epochs", "layers", "hidden", "optimizers"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        for name in ("lr", "lr_final_factor"):
            lo, hi = _pair(self, name)
            if not 0 < lo <= hi:
                raise ValueError(
                    f"search.{name} must be (low, high) with 0 < low <= high, "
                    f"got {getattr(self, name)!r}"
                )
        if self.lr_final_factor[1] > 1.0:
            raise ValueError(
                f"search.lr_final_factor must stay <= 1 (a decay), got {self.lr_final_factor!r}"
            )
        for name in ("decay_epochs", "layers"):
            lo, hi = _pair(self, name)
            if not (float(lo).is_integer() and float(hi).is_integer() and 1 <= lo <= hi):
                raise ValueError(
                    f"search.{name} must be integers (low, high) with "
                    f"1 <= low <= high, got {getattr(self, name)!r}"
                )
        if not self.optimizers or any(o not in OPTIMIZERS for o in self.optimizers):
            raise ValueError(
                f"search.optimizers must be a non-empty subset of {list(OPTIMIZERS)}, "
                f"got {list(self.optimizers)!r}"
            )
        if not self.hidden or any(not isinstance(h, int) or h < 1 for h in self.hidden):
            raise ValueError(
                f"search.hidden must be a non-empty list of integers >= 1, got {self.hidden!r}"
            )
        if len(set(self.hidden)) != len(self.hidden) or len(set(self.optimizers)) != len(
            self.optimizers
        ):
            raise ValueError("search.hidden and search.optimizers must not repeat a value")

    def to_dict(self) -> dict[str, list[Any]]:
        """Plain-python form (lists), stored in the study signature."""
        return {f.name: list(getattr(self, f.name)) for f in dataclasses.fields(self)}


def _pair(space: SearchSpace, name: str) -> tuple[float, float]:
    value = getattr(space, name)
    if len(value) != 2:
        raise ValueError(f"search.{name} must be a (low, high) pair, got {value!r}")
    return float(value[0]), float(value[1])


@dataclass(frozen=True)
class TuneConfig:
    """How a search runs, apart from the trial budget and the storage.

    Attributes:
        space: Searched hyperparameters.
        val_fraction: Fraction of the episodes held out for validation (by episode).
        split_seed: Seed of the train / validation episode split.
        sampler_startup_trials: Trials sampled at random before TPE models the results
            (Optuna's default, 10).
        pruner_startup_trials: Finished trials before the median pruner starts pruning.
        pruner_warmup_epochs: Epochs a trial always runs before it may be pruned.
        heartbeat_interval: Seconds between a running trial's heartbeats.
        grace_period: Seconds without heartbeat after which a RUNNING trial counts as
            dead and is failed (must exceed ``heartbeat_interval``); a dead process on the
            same host is detected at once, without waiting.
        connect_timeout: Seconds to wait for a database server before giving up.
    """

    space: SearchSpace = field(default_factory=SearchSpace)
    val_fraction: float = 0.25
    split_seed: int = 0
    sampler_startup_trials: int = 10
    pruner_startup_trials: int = 3
    pruner_warmup_epochs: int = 1
    heartbeat_interval: int = 30
    grace_period: int = 120
    connect_timeout: int = 10

    def __post_init__(self) -> None:
        if not isinstance(self.space, SearchSpace):
            raise ValueError(f"tune.space must be a SearchSpace, got {type(self.space)!r}")
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"tune.val_fraction must be in (0, 1), got {self.val_fraction!r}")
        for name in ("sampler_startup_trials", "pruner_startup_trials", "pruner_warmup_epochs"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 0:
                raise ValueError(
                    f"tune.{name} must be an integer >= 0, got {getattr(self, name)!r}"
                )
        for name in ("heartbeat_interval", "grace_period", "connect_timeout"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ValueError(
                    f"tune.{name} must be an integer >= 1 (s), got {getattr(self, name)!r}"
                )
        if self.grace_period <= self.heartbeat_interval:
            raise ValueError(
                f"tune.grace_period ({self.grace_period} s) must exceed "
                f"tune.heartbeat_interval ({self.heartbeat_interval} s)"
            )


# --------------------------------------------------------------------------------------
# Sampler


class TrialSeededTPE(BaseSampler):
    """TPE whose random stream is seeded by (seed, trial number).

    A single worker is reproducible for a given seed, and workers that start with the same
    seed still draw different start-up configurations (each trial has its own number).
    """

    def __init__(self, seed: int, n_startup_trials: int = 10):
        self._seed = seed
        self._n_startup = n_startup_trials
        self._cache: dict[int, TPESampler] = {}

    def _for(self, trial: FrozenTrial) -> TPESampler:
        s = self._cache.get(trial.number)
        if s is None:
            s = TPESampler(
                seed=(self._seed * 1_000_003 + trial.number) % 2**32,
                n_startup_trials=self._n_startup,
                multivariate=False,
            )
            self._cache = {trial.number: s}  # keep only the current trial's sampler
        return s

    def infer_relative_search_space(
        self, study: Study, trial: FrozenTrial
    ) -> dict[str, BaseDistribution]:
        """See :meth:`optuna.samplers.BaseSampler.infer_relative_search_space`."""
        return self._for(trial).infer_relative_search_space(study, trial)

    def sample_relative(
        self, study: Study, trial: FrozenTrial, search_space: dict[str, BaseDistribution]
    ) -> dict[str, Any]:
        """See :meth:`optuna.samplers.BaseSampler.sample_relative`."""
        return self._for(trial).sample_relative(study, trial, search_space)

    def sample_independent(
        self,
        study: Study,
        trial: FrozenTrial,
        param_name: str,
        param_distribution: BaseDistribution,
    ) -> Any:
        """See :meth:`optuna.samplers.BaseSampler.sample_independent`."""
        return self._for(trial).sample_independent(study, trial, param_name, param_distribution)

    def before_trial(self, study: Study, trial: FrozenTrial) -> None:
        """See :meth:`optuna.samplers.BaseSampler.before_trial`."""
        self._for(trial).before_trial(study, trial)

    def after_trial(
        self,
        study: Study,
        trial: FrozenTrial,
        state: TrialState,
        values: Sequence[float] | None,
    ) -> None:
        """See :meth:`optuna.samplers.BaseSampler.after_trial`."""
        self._for(trial).after_trial(study, trial, state, values)


# --------------------------------------------------------------------------------------
# Search space <-> configs


class Trainer(Protocol):
    """What :func:`tune` calls to train one trial (``train_model`` by default)."""

    def __call__(
        self,
        train_episodes: Sequence[Episode],
        val_episodes: Sequence[Episode],
        *,
        model_config: ModelConfig,
        train_config: TrainConfig,
        layout: FeatureLayout,
        on_epoch: Callable[[Any], None] | None = None,
    ) -> TrainResult:
        """Train and return the best-validation model with its per-epoch history."""
        ...


#: Config fields the search overrides: trial parameter -> (table, field).
TUNED: dict[str, tuple[str, str]] = {
    "lr": ("train", "lr"),
    "lr_final_factor": ("train", "lr_final_factor"),
    "lr_decay_epochs": ("train", "lr_decay_epochs"),
    "optimizer": ("train", "optimizer"),
    "hidden": ("model", "hidden"),
    "layers": ("model", "layers"),
}


def effective_space(space: SearchSpace, epochs: int) -> dict[str, list[Any]]:
    """The ranges actually sampled: decay epochs are clipped to the preset's epochs."""
    d = space.to_dict()
    lo, hi = (int(v) for v in space.decay_epochs)
    d["decay_epochs"] = [min(lo, epochs), min(hi, epochs)]
    d["layers"] = [int(v) for v in space.layers]
    return d


def suggest(trial: Trial, space: dict[str, list[Any]]) -> dict[str, Any]:
    """Draw one trial's parameters from the effective space (:func:`effective_space`)."""
    return {
        "lr": trial.suggest_float("lr", space["lr"][0], space["lr"][1], log=True),
        "lr_final_factor": trial.suggest_float(
            "lr_final_factor", space["lr_final_factor"][0], space["lr_final_factor"][1], log=True
        ),
        "lr_decay_epochs": trial.suggest_int(
            "lr_decay_epochs", space["decay_epochs"][0], space["decay_epochs"][1]
        ),
        "optimizer": trial.suggest_categorical("optimizer", list(space["optimizers"])),
        "hidden": trial.suggest_categorical("hidden", [int(h) for h in space["hidden"]]),
        "layers": trial.suggest_int("layers", space["layers"][0], space["layers"][1]),
    }


def configs_from_params(
    params: dict[str, Any], model_config: ModelConfig, train_config: TrainConfig
) -> tuple[ModelConfig, TrainConfig]:
    """Apply a trial's parameters to the base configs.

    Args:
        params: Trial parameters (``lr``, ``lr_final_factor``, ``lr_decay_epochs``,
            ``optimizer``, ``hidden``, ``layers``); missing ones keep the base value.
        model_config: Base architecture.
        train_config: Base optimisation settings.

    Returns:
        The (model, train) configs the trial trains with.

    Raises:
        ValueError: An unknown parameter name or a value the configs reject.
    """
    unknown = sorted(set(params) - set(TUNED))
    if unknown:
        raise ValueError(f"unknown trial parameter(s) {unknown}; known: {sorted(TUNED)}")
    changes: dict[str, dict[str, Any]] = {"model": {}, "train": {}}
    for name, value in params.items():
        table, key = TUNED[name]
        changes[table][key] = value
    return (
        dataclasses.replace(model_config, **changes["model"]),
        dataclasses.replace(train_config, **changes["train"]),
    )
