"""A finished search's result: the best trial's configs and their TOML preset.

:func:`best_config` rebuilds the best complete trial's configs from the study alone (the
base configs are stored with the search); :func:`write_best_config` writes them as a
preset file that ``train --config`` reads (:func:`config_toml`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from optuna.trial import FrozenTrial, TrialState

from phri_intent.data.storage.paths import OutputPathError, atomic_write_text, check_output_file
from phri_intent.predict.config import ModelConfig
from phri_intent.training.config import TrainConfig
from phri_intent.tuning.space import configs_from_params
from phri_intent.tuning.storage import TuneError, check_readable, describe
from phri_intent.tuning.study import ATTR_SIGNATURE, load_tuned_study, trial_counts


def best_config(
    storage: str | None, study_name: str
) -> tuple[ModelConfig, TrainConfig, FrozenTrial]:
    """The configs of the study's best complete trial.

    The base configs are rebuilt from the study itself (stored with the search), so this
    needs neither the data nor the preset file.

    Returns:
        (model config, train config, best trial).

    Raises:
        TuneError: No such study, or no complete trial yet (the message gives the trial
            counts per state).
    """
    check_readable(storage, study_name)  # reading a result creates no storage
    study = load_tuned_study(storage, study_name)
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if not complete:
        counts = {k: v for k, v in trial_counts(study).items() if v}
        raise TuneError(
            f"study {study_name!r} has no complete trial yet (trials by state: "
            f"{counts if counts else 'none'}); run `phri-intent tune` until one finishes"
        )
    best = study.best_trial
    base = study.user_attrs[ATTR_SIGNATURE]["base"]
    model = ModelConfig.from_dict(base["model"], where=f"study {study_name!r} base [model]")
    train = TrainConfig.from_dict(base["train"], where=f"study {study_name!r} base [train]")
    model, train = configs_from_params(dict(best.params), model, train)
    return model, train, best


def _toml_value(v: Any, where: str) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return (
            repr(v)
            if math.isfinite(v)
            else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
        )
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x, where) for x in v) + "]"
    raise TuneError(f"{where}: cannot write {type(v).__name__} value {v!r} to TOML")


def config_toml(model: ModelConfig, train: TrainConfig, *, header: Sequence[str] = ()) -> str:
    """A preset file's text: ``[model]`` and ``[train]`` tables readable by ``load_preset``.

    Args:
        model: Architecture.
        train: Optimisation settings.
        header: Comment lines put at the top.
    """
    lines = [f"# {h}" for h in header]
    for table, d in (("model", model.to_dict()), ("train", train.to_dict())):
        lines += ["", f"[{table}]"]
        for k, v in d.items():
            if v is None:
                continue  # TOML has no null: leave the field at its default
            lines.append(f"{k} = {_toml_value(v, f'[{table}] {k}')}")
    return "\n".join(lines).lstrip("\n") + "\n"


def write_best_config(
    storage: str | None, study_name: str, out: str | Path, *, overwrite: bool = False
) -> Path:
    """Write the best trial's configs as a TOML preset (``train --config OUT`` reads it).

    Args:
        storage: Database URL or journal file path.
        study_name: Study made by :func:`tune`.
        out: File to write (its folder must exist).
        overwrite: Replace an existing file.

    Returns:
        The path written.

    Raises:
        TuneError: No such study (nothing is created: a missing journal or SQLite file
            is refused), no complete trial, ``out`` exists (without ``overwrite``), is not
            a regular file, or its folder is missing.
    """
    try:
        out = check_output_file(out, what="--out")
    except OutputPathError as exc:
        raise TuneError(str(exc)) from None
    if out.exists() and not overwrite:
        raise TuneError(f"--out {out} exists; pass --force (overwrite=True) to replace it")
    if not out.parent.is_dir():
        raise TuneError(f"cannot write --out {out}: folder {out.parent} does not exist")
    model, train, best = best_config(storage, study_name)
    where = describe(storage)
    text = config_toml(
        model,
        train,
        header=(
            f"Best trial of study {study_name!r} in {where}",
            f"trial {best.number}: validation e_RMS {best.value:.4f} mm "
            f"(full horizon, mean over validation episodes), best epoch "
            f"{best.user_attrs.get('best_epoch', '?')}",
            "searched: " + ", ".join(f"{k}={v!r}" for k, v in sorted(best.params.items())),
        ),
    )
    return atomic_write_text(out, text, what="--out")
