"""Transfer learning (paper II-D): freeze the LSTM, fine-tune only the FC layers.

The LSTM is taken to have learned the features of the interaction (a force in a
direction means the person wants to go there); the FC head, how a given person or object
maps them to motion. Fine-tuning keeps the base model's normaliser, so the new data are
seen through the statistics the LSTM was trained with.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence

from phri_intent.data.episode import Episode
from phri_intent.data.windows import make_windows
from phri_intent.predict.model import LSTMPredictor
from phri_intent.predict.train import (
    EpochStats,
    TrainConfig,
    TrainResult,
    check_disjoint,
    run_training,
)

#: What :func:`finetune` can freeze: the LSTM (the paper) or nothing (full fine-tuning).
FREEZE = ("lstm", "none")

#: The fine-tuning recipe measured on the real recordings (``bench/sim_to_real.py``,
#: docs/results-sim-to-real.md): learning rate per ``freeze``, epochs, window stride, and
#: validation blocks cut from every trial (their number and their share of each trial).
#: What is frozen by default, chosen on the validation blocks of the new-shape and
#: new-person folds of ``bench/unseen_trials.py`` (docs/results-unseen.md): every layer
#: fine-tuned, then the residual calibrated per step
#: (:func:`phri_intent.predict.calibrate.calibrate_residual`).
FINETUNE_FREEZE = "none"
FINETUNE_LR = {"lstm": 2e-3, "none": 3e-4}
FINETUNE_EPOCHS = 20
FINETUNE_STRIDE = 8
FINETUNE_VAL_BLOCKS = 2
FINETUNE_VAL_FRACTION = 0.25


def finetune(
    predictor: LSTMPredictor,
    train_episodes: Sequence[Episode],
    val_episodes: Sequence[Episode],
    *,
    train_config: TrainConfig,
    freeze: str = "lstm",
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
        on_epoch: Called with each epoch's stats; may raise to stop.
        progress: tqdm progress bar on stderr.

    Returns:
        :class:`~phri_intent.predict.train.TrainResult` holding a new predictor
        (``name`` + ``-tl``) with the best validation weights.

    Raises:
        ValueError: Not an LSTM window model, unknown ``freeze``, or the data's DoF does
            not match the model's feature layout.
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
    tuned = LSTMPredictor(
        predictor.config,
        layout,
        predictor.normalizer,  # kept: never refitted on the new data
        module=copy.deepcopy(predictor.module),
        name=predictor.name if predictor.name.endswith("-tl") else f"{predictor.name}-tl",
    )
    if freeze == "lstm":
        for p in tuned.module.lstm.parameters():
            p.requires_grad_(False)
    train_w = make_windows(train_episodes, layout, stride=train_config.stride)
    if len(train_w) == 0:
        raise ValueError(
            f"no fine-tuning windows: each episode needs >= {layout.window + layout.horizon} "
            "samples"
        )
    val_w = make_windows(val_episodes, layout, stride=train_config.val_stride)
    provenance = {
        "mode": "finetune",
        "freeze": freeze,
        "base_provenance": predictor.provenance,
        "train_episodes": [e.meta.episode_id for e in train_episodes],
        "val_episodes": [e.meta.episode_id for e in val_episodes],
    }
    result = run_training(
        tuned,
        train_w,
        val_w,
        train_config=train_config,
        on_epoch=on_epoch,
        progress=progress,
        provenance=provenance,
    )
    # The frozen flags are a training-time device; the saved model is an ordinary one.
    for p in tuned.module.parameters():
        p.requires_grad_(True)
    return result
