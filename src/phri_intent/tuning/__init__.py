"""Hyperparameter search for the LSTM+FC predictor with Optuna (the paper, IV).

- :mod:`.space`: what is searched (:class:`SearchSpace`), how (:class:`TuneConfig`),
  the per-trial seeded sampler, and how a trial's parameters become configs.
- :mod:`.study`: the search loop, one worker of a shared study (:func:`tune`), and the
  study signature that keeps two searches from mixing.
- :mod:`.storage`: journal files and databases, claim locks, masked URLs
  (:func:`open_storage`, :class:`TuneError`).
- :mod:`.workers`: worker identity, heartbeats, failing the trials of dead workers.
- :mod:`.best`: the best trial's configs and their TOML preset.
"""

from phri_intent.tuning.best import best_config, config_toml, write_best_config
from phri_intent.tuning.space import SearchSpace, Trainer, TuneConfig, configs_from_params
from phri_intent.tuning.storage import DEFAULT_STORAGE, TuneError, open_storage
from phri_intent.tuning.study import SIGNATURE_VERSION, load_tuned_study, tune
from phri_intent.tuning.workers import fail_dead_trials

__all__ = [
    "DEFAULT_STORAGE",
    "SIGNATURE_VERSION",
    "SearchSpace",
    "Trainer",
    "TuneConfig",
    "TuneError",
    "best_config",
    "config_toml",
    "configs_from_params",
    "fail_dead_trials",
    "load_tuned_study",
    "open_storage",
    "tune",
    "write_best_config",
]
