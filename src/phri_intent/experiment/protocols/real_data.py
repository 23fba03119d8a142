"""The LSTM+FC on real recordings, cross-validated by trial (the paper's M_3 / M_TL analogue).

Leave-one-trial-out over the real trials: for each held-out trial the model is trained on
the other trials only (one of them, the next trial of the list, held back for validation
unless ``val="none"``), the normaliser is fitted on the training trials only, and the
held-out trial is scored at H = 5, 10, 20, 50 (eq. 14) together with every baseline. With
``tl`` the fold's model is also fine-tuned (FC head only, paper II-D) on the first half of
the held-out trial and scored, with the un-tuned model and the baselines, on its second
half: the analogue of the paper's M_TL column.

The folds that look like new data (new path shape, new person) are
:mod:`phri_intent.experiment.protocols.real_cv`; the page is drawn by
:func:`phri_intent.report.real_data.render_real_data` from the record alone.
"""

from __future__ import annotations

import time
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.paper.paper_figures import PAPER_TABLE_II_MEAN_STD
from phri_intent.experiment.protocols.real_cv.protocol import str_keys
from phri_intent.metrics import HORIZONS, mean_std
from phri_intent.predict.baselines import BASELINES, make_baseline
from phri_intent.predict.config import ModelConfig
from phri_intent.predict.evaluate import EvalResult, evaluate
from phri_intent.training.config import TrainConfig, load_preset
from phri_intent.training.transfer import finetune
from phri_intent.training.window import train_model

#: Callback after each fold: (the fold's record, the per-trial scores so far by row).
FoldCallback = Callable[[dict[str, Any], dict[str, list[dict[str, Any]]]], None]


class OverrideError(ValueError):
    """A ``TABLE.KEY=VALUE`` preset override that cannot be read."""


def apply_overrides(
    model_config: ModelConfig, train_config: TrainConfig, items: Sequence[str]
) -> tuple[ModelConfig, TrainConfig]:
    """Apply ``model.KEY=VALUE`` / ``train.KEY=VALUE`` overrides (VALUE in TOML syntax).

    Raises:
        OverrideError: An item not of that form, or a VALUE that is not TOML.
        ValueError: An unknown key or a bad value (from the configs' own checks).
    """
    changes: dict[str, dict[str, Any]] = {"model": {}, "train": {}}
    for item in items:
        key, sep, value = item.partition("=")
        table, dot, name = key.partition(".")
        if not sep or not dot or table not in changes:
            raise OverrideError(f"--set {item!r}: expected model.KEY=VALUE or train.KEY=VALUE")
        try:
            changes[table][name] = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError as exc:
            raise OverrideError(f"--set {item!r}: VALUE is not a TOML value ({exc})") from exc
    model = ModelConfig.from_dict({**model_config.to_dict(), **changes["model"]}, where="--set")
    train = TrainConfig.from_dict({**train_config.to_dict(), **changes["train"]}, where="--set")
    return model, train


def trial_configs(
    preset: str,
    *,
    epochs: int | None = None,
    stride: int | None = None,
    overrides: Sequence[str] = (),
) -> tuple[ModelConfig, TrainConfig]:
    """The preset's configs with ``epochs`` / ``stride`` (where given), then ``overrides``."""
    model_config, train_config = load_preset(preset)
    if epochs is not None:
        train_config = replace(train_config, epochs=epochs)
    if stride is not None:
        train_config = replace(train_config, stride=stride)
    return apply_overrides(model_config, train_config, overrides)


@dataclass(frozen=True)
class TrialCVConfig:
    """How the trials are split and scored.

    Attributes:
        val: ``next`` (the next trial of the list validates each fold) or ``none``.
        folds: Indices of the held-out trials to run (None: every trial).
        eval_stride: Step between scored windows (samples).
        tl: Also fine-tune on the first half of the held-out trial, score the second.
        tl_epochs: Fine-tuning epochs of ``tl``.
    """

    val: str = "next"
    folds: tuple[int, ...] | None = None
    eval_stride: int = 1
    tl: bool = False
    tl_epochs: int = 5

    def __post_init__(self) -> None:
        if self.val not in ("next", "none"):
            raise ValueError(f"TrialCVConfig.val must be 'next' or 'none', got {self.val!r}")
        for name in ("eval_stride", "tl_epochs"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"TrialCVConfig.{name} must be an integer >= 1, got {v!r}")

    @property
    def cv_name(self) -> str:
        """The protocol's name in the record."""
        return "leave-one-trial-out" + ("" if self.val == "none" else ", validation = next trial")


@dataclass
class TrialCVResult:
    """What the folds produced.

    Attributes:
        folds: Per fold: test / val / train trial ids, best epoch, wall times, history.
        per_trial: Per row (``lstm`` and every baseline): per held-out trial scores (mm).
        tl_trial: The same on the second halves (rows ``lstm``, ``lstm-tl``, baselines);
            empty without ``tl``.
        wall_s: Wall time of all folds (s).
    """

    folds: list[dict[str, Any]] = field(default_factory=list)
    per_trial: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    tl_trial: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    wall_s: float = 0.0


def trial_scores(res: EvalResult) -> list[dict[str, Any]]:
    """JSON-ready per-trial e_RMS / e_MAX (mm, string horizon keys) of one evaluation."""
    return [
        {
            "episode_id": t.episode_id,
            "n_windows": t.n_windows,
            "e_rms_mm": str_keys(t.e_rms_mm),
            "e_max_mm": str_keys(t.e_max_mm),
        }
        for t in res.trials
    ]


def summarize_trials(per_trial: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Mean and std across held-out trials of per-trial e_RMS / e_MAX (mm)."""
    out: dict[str, Any] = {"n_trials": len(per_trial), "horizons": {}}
    for h in HORIZONS:
        rm, rs = mean_std([t["e_rms_mm"][str(h)] for t in per_trial])
        xm, xs = mean_std([t["e_max_mm"][str(h)] for t in per_trial])
        out["horizons"][str(h)] = {
            "e_rms_mm": rm,
            "e_rms_std_mm": rs,
            "e_max_mm": xm,
            "e_max_std_mm": xs,
        }
    return out


def wins(a: Sequence[Mapping[str, Any]], b: Sequence[Mapping[str, Any]], h: int) -> int:
    """On how many trials row ``a``'s e_RMS at ``h`` is below row ``b``'s."""
    return sum(x["e_rms_mm"][str(h)] < y["e_rms_mm"][str(h)] for x, y in zip(a, b, strict=True))


def _halves(ep: Episode) -> tuple[Episode, Episode]:
    half = len(ep) // 2
    first = ep.slice(0, half).with_meta(episode_id=f"{ep.meta.episode_id}[:half]")
    second = ep.slice(half, len(ep)).with_meta(episode_id=f"{ep.meta.episode_id}[half:]")
    return first, second


def run_trial_cv(
    episodes: Sequence[Episode],
    model_config: ModelConfig,
    train_config: TrainConfig,
    config: TrialCVConfig,
    *,
    layout: FeatureLayout | None = None,
    progress: bool = False,
    on_fold: FoldCallback | None = None,
) -> TrialCVResult:
    """Cross-validate the LSTM+FC by trial and score it beside every baseline."""
    layout = layout or FeatureLayout()
    n = len(episodes)
    ids = [e.meta.episode_id for e in episodes]
    folds_run = range(n) if config.folds is None else list(config.folds)
    names = ["lstm", *BASELINES]
    out = TrialCVResult(
        per_trial={k: [] for k in names},
        tl_trial={k: [] for k in ["lstm", "lstm-tl", *BASELINES]},
    )
    t_start = time.perf_counter()
    for i in folds_run:
        val_idx = [] if config.val == "none" else [(i + 1) % n]
        train_idx = [j for j in range(n) if j != i and j not in val_idx]
        t0 = time.perf_counter()
        result = train_model(
            [episodes[j] for j in train_idx],
            [episodes[j] for j in val_idx],
            model_config=model_config,
            train_config=train_config,
            layout=layout,
            progress=progress,
        )
        train_s = time.perf_counter() - t0
        test = [episodes[i]]
        model = result.predictor
        scores = {"lstm": evaluate(model, test, stride=config.eval_stride)}
        for b in BASELINES:
            scores[b] = evaluate(make_baseline(b, layout), test, stride=config.eval_stride)
        for k in names:
            out.per_trial[k].extend(trial_scores(scores[k]))
        fold = {
            "test": ids[i],
            "val": [ids[j] for j in val_idx],
            "train": [ids[j] for j in train_idx],
            "best_epoch": result.best_epoch,
            "train_wall_s": train_s,
            "history": [vars(h) for h in result.history],
        }
        if config.tl:
            first, second = _halves(episodes[i])
            t1 = time.perf_counter()
            tl = finetune(
                model,
                [first],
                [],
                train_config=replace(train_config, epochs=config.tl_epochs, stride=1),
            )
            fold["tl_wall_s"] = time.perf_counter() - t1
            tl_scores = {
                "lstm": evaluate(model, [second], stride=config.eval_stride),
                "lstm-tl": evaluate(tl.predictor, [second], stride=config.eval_stride),
            }
            for b in BASELINES:
                tl_scores[b] = evaluate(
                    make_baseline(b, layout), [second], stride=config.eval_stride
                )
            for k, v in tl_scores.items():
                out.tl_trial[k].extend(trial_scores(v))
        out.folds.append(fold)
        if on_fold is not None:
            on_fold(fold, out.per_trial)
    out.wall_s = time.perf_counter() - t_start
    return out


def trial_cv_record(
    result: TrialCVResult,
    episodes: Sequence[Episode],
    model_config: ModelConfig,
    train_config: TrainConfig,
    config: TrialCVConfig,
    *,
    head: Mapping[str, Any],
    threads: int,
) -> dict[str, Any]:
    """The JSON record: ``head`` (who ran it, when, on which folder) first, then the figures.

    Args:
        result: The folds' output.
        episodes: The trials that were cross-validated.
        model_config: The model's configuration.
        train_config: The training configuration.
        config: The split and scoring settings.
        head: Leading keys of the record (the bench's name, command, date, data folder).
        threads: torch threads the run used.
    """
    per_trial, tl_trial = result.per_trial, result.tl_trial
    record: dict[str, Any] = {
        **head,
        "subjects": {
            name: sum(e.meta.subject == name for e in episodes)
            for name in sorted({e.meta.subject for e in episodes})
        },
        "cv": config.cv_name,
        "threads": threads,
        "eval_stride": config.eval_stride,
        "model_config": model_config.to_dict(),
        "train_config": train_config.to_dict(),
        "wall_s": result.wall_s,
        "folds": result.folds,
        "per_trial": per_trial,
        "summary": {k: summarize_trials(v) for k, v in per_trial.items()},
        "wins_vs_constant_velocity": {
            str(h): wins(per_trial["lstm"], per_trial["constant-velocity"], h) for h in HORIZONS
        },
        "paper_table_ii": {
            m: {k: {str(h): list(v) for h, v in d.items()} for k, d in t.items()}
            for m, t in PAPER_TABLE_II_MEAN_STD.items()
        },
    }
    if config.tl:
        record["tl"] = {
            "protocol": "fine-tune the FC head on the first half of the held-out trial, score "
            "the second half",
            "epochs": config.tl_epochs,
            "per_trial": tl_trial,
            "summary": {k: summarize_trials(v) for k, v in tl_trial.items()},
        }
    return record
