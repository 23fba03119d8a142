"""Transfer learning (paper II-D): freeze the LSTM, fine-tune only the FC layers.

The LSTM is taken to have learned the features of the interaction (a force in a
direction means the person wants to go there); the FC head, how a given person or object
maps them to motion. Fine-tuning keeps the base model's normaliser, so the new data are
seen through the statistics the LSTM was trained with.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout
from phri_intent.data.windows import split_by_episode, split_validation
from phri_intent.predict.window import LSTMPredictor
from phri_intent.training.config import TrainConfig
from phri_intent.training.loop import EpochStats, check_disjoint
from phri_intent.training.window import TrainResult, run_training, target_windows
from phri_intent.validation import integer_in, positive_number

#: What :func:`finetune` can freeze: the LSTM (the paper) or nothing (full fine-tuning).
FREEZE = ("lstm", "none")


@dataclass(frozen=True)
class FinetuneConfig:
    """The fine-tuning recipe measured on the real recordings (the defaults).

    Measured by ``bench/sim_to_real.py`` (docs/results-sim-to-real.md). What is frozen by
    default was chosen on the validation blocks of the new-shape and new-person folds of
    ``bench/unseen_trials.py`` (docs/results-unseen.md): every layer fine-tuned, then the
    residual calibrated per step (:func:`phri_intent.predict.calibrate.calibrate_residual`).

    Attributes:
        freeze: What is frozen (one of :data:`FREEZE`).
        lr_lstm: Learning rate when the LSTM is frozen (``freeze="lstm"``).
        lr_none: Learning rate when every layer is fine-tuned (``freeze="none"``).
        epochs: Fine-tuning epochs.
        stride: Step between training window ends (samples).
        val_blocks: Validation blocks cut from every trial.
        val_fraction: Share of each trial those blocks take, in (0, 1).
    """

    freeze: str = "none"
    lr_lstm: float = 2e-3
    lr_none: float = 3e-4
    epochs: int = 20
    stride: int = 8
    val_blocks: int = 2
    val_fraction: float = 0.25

    def __post_init__(self) -> None:
        if self.freeze not in FREEZE:
            raise ValueError(f"finetune.freeze must be one of {list(FREEZE)}, got {self.freeze!r}")
        for name in ("lr_lstm", "lr_none"):
            positive_number(f"finetune.{name}", getattr(self, name))
        for name in ("epochs", "stride", "val_blocks"):
            integer_in(f"finetune.{name}", getattr(self, name), 1)
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"finetune.val_fraction must be in (0, 1), got {self.val_fraction!r}")

    def lr(self, freeze: str | None = None) -> float:
        """The learning rate for ``freeze`` (default: this recipe's own)."""
        freeze = self.freeze if freeze is None else freeze
        if freeze not in FREEZE:
            raise ValueError(f"freeze must be one of {list(FREEZE)}, got {freeze!r}")
        return self.lr_lstm if freeze == "lstm" else self.lr_none

    @property
    def lr_by_freeze(self) -> dict[str, float]:
        """``{freeze: learning rate}`` for every entry of :data:`FREEZE`."""
        return {f: self.lr(f) for f in FREEZE}


#: The measured recipe (every default of :class:`FinetuneConfig`).
FINETUNE = FinetuneConfig()


def finetune(
    predictor: LSTMPredictor,
    train_episodes: Sequence[Episode],
    val_episodes: Sequence[Episode],
    *,
    train_config: TrainConfig,
    freeze: str = "lstm",
    target: str | None = None,
    on_epoch: Callable[[EpochStats], None] | None = None,
    progress: bool = False,
) -> TrainResult:
    """Adapt a trained model to a new person, object or trajectory (M_TL).

    Args:
        predictor: The base model (M_K); it is not modified.
        train_episodes: The new data (D_TL) to fine-tune on.
        val_episodes: Held-out episodes of the new data (may be empty: last epoch kept).
        train_config: Optimisation settings (typically fewer epochs than from scratch).
        freeze: ``lstm`` (the paper: only the FC head is trained) or ``none``.
        target: What the fine-tuned model forecasts, ``path`` or ``intention`` (None: the
            base model's own target). An intention model fine-tuned on the ``path`` becomes
            a path model (its config says so): on data without the intention (a real
            person) that is the only choice, see docs/intention.md for what it keeps.
        on_epoch: Called with each epoch's stats; may raise to stop.
        progress: tqdm progress bar on stderr.

    Returns:
        :class:`~phri_intent.training.window.TrainResult` holding a new predictor
        (``name`` + ``-tl``) with the best validation weights.

    Raises:
        ValueError: Not an LSTM window model, unknown ``freeze``, or the data's DoF does
            not match the model's feature layout.
        EpisodeError: ``target="intention"`` on an episode that does not hold it (named).
    """
    if not isinstance(predictor, LSTMPredictor):
        raise ValueError(
            f"finetune needs a window LSTM model (LSTMPredictor), got {type(predictor).__name__}"
        )
    if freeze not in FREEZE:
        raise ValueError(f"freeze must be one of {list(FREEZE)}, got {freeze!r}")
    layout = predictor.layout
    for ep in (*train_episodes, *val_episodes):
        if ep.dof != layout.dof:
            raise ValueError(
                f"episode {ep.meta.episode_id!r} has {ep.dof} DoF but model "
                f"{predictor.name!r} expects {layout.dof} (features {list(layout.names)})"
            )
    check_disjoint(train_episodes, val_episodes)
    config = predictor.config if target is None else replace(predictor.config, target=target)
    train_w, val_w = target_windows(
        config.target, train_episodes, val_episodes, layout, train_config
    )
    tuned = LSTMPredictor(
        config,
        layout,
        predictor.normalizer,  # kept: never refitted on the new data
        module=copy.deepcopy(predictor.module),
        name=predictor.name if predictor.name.endswith("-tl") else f"{predictor.name}-tl",
    )
    if freeze == "lstm":
        for p in tuned.module.lstm.parameters():
            p.requires_grad_(False)
    provenance = {
        "mode": "finetune",
        "freeze": freeze,
        "target": config.target,
        "base_target": predictor.config.target,
        "base_provenance": predictor.provenance,
        "train_episodes": [e.meta.episode_id for e in train_episodes],
        "val_episodes": [e.meta.episode_id for e in val_episodes],
    }
    result = run_training(
        tuned,
        train_w,
        val_w,
        provenance=provenance,
        train_config=train_config,
        on_epoch=on_epoch,
        progress=progress,
    )
    # The frozen flags are a training-time device; the saved model is an ordinary one.
    for p in tuned.module.parameters():
        p.requires_grad_(True)
    return result


def finetune_validation(
    n_episodes: int, validation: str = "auto", val_fraction: float | None = None
) -> tuple[str, float]:
    """How ``finetune`` validates: ``(mode, fraction)``.

    Args:
        n_episodes: Episodes (trials) of the new data.
        validation: ``blocks`` (validation blocks cut out of every trial, so every trial
            trains), ``episodes`` (whole episodes held out) or ``auto`` (blocks below 5
            episodes, episodes from 5).
        val_fraction: Share of each trial in its blocks (default
            ``FINETUNE.val_fraction``), or of the episodes held out (default 0.2).

    Raises:
        ValueError: An unknown ``validation``.
    """
    if validation not in ("auto", "blocks", "episodes"):
        raise ValueError(f"validation must be auto, blocks or episodes, got {validation!r}")
    mode = validation
    if mode == "auto":
        mode = "blocks" if n_episodes < 5 else "episodes"
    if mode == "blocks":
        return mode, FINETUNE.val_fraction if val_fraction is None else val_fraction
    return mode, 0.2 if val_fraction is None else val_fraction


def finetune_split(
    episodes: Sequence[Episode],
    layout: FeatureLayout,
    mode: str,
    fraction: float,
    *,
    val_blocks: int = FINETUNE.val_blocks,
    split_seed: int = 0,
) -> tuple[list[Episode], list[Episode]]:
    """``(train, validation)`` episodes of a :func:`finetune_validation` choice.

    Raises:
        ValueError: The trials are too short to cut the blocks from (``blocks``).
    """
    if mode == "blocks":
        return split_validation(episodes, fraction, layout, val_blocks)
    tr, va, _ = split_by_episode(len(episodes), val_fraction=fraction, seed=split_seed)
    return [episodes[i] for i in tr], [episodes[i] for i in va]


def finetune_train_config(
    train_config: TrainConfig,
    *,
    freeze: str | None = None,
    epochs: int | None = None,
    lr: float | None = None,
    stride: int | None = None,
) -> tuple[TrainConfig, str]:
    """``(train_config, freeze)`` with the :data:`FINETUNE` recipe for every setting not given.

    The optimiser and the rest of ``train_config`` (a preset's) are kept; ``stride`` sets
    the validation stride too.
    """
    freeze = FINETUNE.freeze if freeze is None else freeze
    step = FINETUNE.stride if stride is None else stride
    train_config = replace(
        train_config,
        epochs=FINETUNE.epochs if epochs is None else epochs,
        lr=FINETUNE.lr(freeze) if lr is None else lr,
        stride=step,
        val_stride=step,
    )
    return train_config, freeze


def finetune_blocks(episodes: Sequence[Episode], layout: FeatureLayout) -> list[Episode] | None:
    """The validation blocks ``finetune`` cuts by default (:data:`FINETUNE`), or None.

    Also what ``memory --radius auto`` cross-fits its radius on (blocks the model has not
    seen either). None for fewer than two episodes: nothing to cross-fit.

    Raises:
        ValueError: The trials are too short to cut the blocks from.
    """
    if len(episodes) < 2:
        return None
    _, blocks = split_validation(episodes, FINETUNE.val_fraction, layout, FINETUNE.val_blocks)
    return blocks
