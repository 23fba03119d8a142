"""Training the window LSTM+FC predictor: one explicit loop, validation by episode.

``train_model`` cuts the training episodes into windows, fits the normaliser on them (and
on nothing else), and runs :func:`run_training`, which
:func:`phri_intent.training.transfer.finetune` also uses with the LSTM frozen; both go
through the shared epoch loop of :mod:`phri_intent.training.loop`. Validation windows come
from whole held-out episodes, never from windows of a training episode.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout, Windows
from phri_intent.data.windows import make_windows, select_target
from phri_intent.metrics import MM, window_rms
from phri_intent.predict.config import ModelConfig
from phri_intent.predict.window import LSTMPredictor, fit_normalizer
from phri_intent.training.config import TrainConfig
from phri_intent.training.loop import (
    EpochStats,
    TrainResult,
    augment,
    check_disjoint,
    copy_initial,
    epoch_loop,
    loop_provenance,
    make_optimizer,
    optimizer_step,
    resolve_init,
    trainable,
    validation_horizon,
)

#: What :func:`train_model` and :func:`run_training` return.
WindowTrainResult = TrainResult[LSTMPredictor]


def train_model(
    train_episodes: Sequence[Episode],
    val_episodes: Sequence[Episode],
    *,
    model_config: ModelConfig | None = None,
    train_config: TrainConfig,
    layout: FeatureLayout | None = None,
    init: LSTMPredictor | None = None,
    init_source: str | None = None,
    on_epoch: Callable[[EpochStats], None] | None = None,
    progress: bool = False,
) -> WindowTrainResult:
    """Train the LSTM+FC predictor (or continue training one).

    Args:
        train_episodes: Episodes to train on; the normaliser is fitted on their windows.
        val_episodes: Held-out episodes for model selection (may be empty: then the last
            epoch is kept). They must not be training episodes.
        model_config: Architecture; required unless ``init`` is given (then it must equal
            the initial model's config, or be None).
        train_config: Optimisation settings.
        layout: Window length, horizon, dof and dt (default :class:`FeatureLayout` or the
            initial model's layout; must equal the latter if both are given).
        init: A window predictor to continue from: its weights are the starting point and
            its normaliser is kept (not refitted). The object passed is not modified. (A
            checkpoint: :func:`phri_intent.predict.load.load_lstm`.)
        init_source: How ``init`` is named in the provenance (e.g. the checkpoint path
            it was loaded from); default ``<its name>``.
        on_epoch: Called with each epoch's stats (epoch 0 included); an exception it raises
            (e.g. ``optuna.TrialPruned``) stops training and propagates.
        progress: Show a tqdm progress bar on stderr.

    Returns:
        The best-validation predictor, the history, the best epoch and the wall time.

    Raises:
        ValueError: Inconsistent config / layout / init, or no training windows.
        TypeError: ``init`` is not a window LSTM+FC predictor (e.g. a path).
    """
    start_pred = init
    model_config, layout = resolve_init(init, LSTMPredictor, "window LSTM+FC", model_config, layout)
    check_disjoint(train_episodes, val_episodes)
    train_w, val_w = target_windows(
        model_config.target, train_episodes, val_episodes, layout, train_config
    )
    torch.manual_seed(train_config.seed)
    if start_pred is None:
        normalizer = fit_normalizer(train_w.features, train_w.target, layout, model_config)
        predictor = LSTMPredictor(model_config, layout, normalizer)
        init_desc: str | None = None
    else:
        predictor = copy_initial(start_pred)
        init_desc = init_source if init_source is not None else f"<{start_pred.name}>"
    provenance = {
        "mode": "train" if start_pred is None else "continue",
        "target": model_config.target,
        "init": init_desc,
        "init_provenance": start_pred.provenance if start_pred is not None else None,
        "train_episodes": [e.meta.episode_id for e in train_episodes],
        "val_episodes": [e.meta.episode_id for e in val_episodes],
    }
    return run_training(
        predictor,
        train_w,
        val_w,
        train_config=train_config,
        on_epoch=on_epoch,
        progress=progress,
        provenance=provenance,
    )


def target_windows(
    target: str,
    train_episodes: Sequence[Episode],
    val_episodes: Sequence[Episode],
    layout: FeatureLayout,
    train_config: TrainConfig,
) -> tuple[Windows, Windows]:
    """Training and validation windows whose ``target`` is the model's forecast target.

    ``path``: the measured positions; ``intention``: the person's x_ref_h (validation, and
    so the choice of the epoch, is scored against it too).

    Raises:
        ValueError: No training window.
        EpisodeError: ``intention`` asked of an episode that does not hold it (named).
    """
    train_w = make_windows(train_episodes, layout, stride=train_config.stride)
    if len(train_w) == 0:
        raise ValueError(
            f"no training windows: {len(train_episodes)} episode(s), each must hold at least "
            f"k + N = {layout.window + layout.horizon} samples"
        )
    val_w = make_windows(val_episodes, layout, stride=train_config.val_stride)
    return (
        select_target(train_w, target, train_episodes),
        select_target(val_w, target, val_episodes),
    )


def _validation_error_mm(predictor: LSTMPredictor, windows: Windows, horizon: int) -> float:
    """Mean over validation episodes of the per-episode e_RMS at ``horizon`` (mm)."""
    if len(windows) == 0:
        return float("nan")
    pred = predictor.predict(windows.features)
    r = window_rms(pred, windows.target, horizon)  # (M,) m
    per_ep = [float(r[windows.episode == e].mean()) for e in np.unique(windows.episode)]
    return float(np.mean(per_ep)) * MM


def _train_loss(module: torch.nn.Module, feats: torch.Tensor, target: torch.Tensor) -> float:
    """Loss of the current weights over all windows, without updating (eval mode)."""
    was = module.training
    module.eval()
    total = 0.0
    with torch.no_grad():
        for i in range(0, feats.shape[0], 256):  # 256: twice as fast per window as 4096
            f, t = feats[i : i + 256], target[i : i + 256]
            y = module.core(module.encode_inputs(f))  # type: ignore[operator]
            total += float(((y - module.encode_target(f, t)) ** 2).mean()) * f.shape[0]  # type: ignore[operator]
    module.train(was)
    return total / feats.shape[0]


def run_training(
    predictor: LSTMPredictor,
    train_windows: Windows,
    val_windows: Windows,
    *,
    train_config: TrainConfig,
    on_epoch: Callable[[EpochStats], None] | None = None,
    progress: bool = False,
    provenance: dict[str, Any] | None = None,
) -> WindowTrainResult:
    """The training loop, on an already built predictor (its normaliser is not touched).

    Only parameters with ``requires_grad`` are optimised (transfer learning freezes the
    LSTM this way; a fully frozen LSTM is also kept in eval mode, so that its dropout does
    not perturb the features the head learns from). ``predictor`` is trained in place and
    ends holding the best validation epoch's weights.

    Args:
        predictor: Model to train.
        train_windows: Training windows (from training episodes only).
        val_windows: Validation windows (from held-out episodes; may be empty).
        train_config: Optimisation settings.
        on_epoch: Called after each epoch (epoch 0 = before any update); may raise.
        progress: tqdm progress bar on stderr.
        provenance: Extra fields stored in the predictor's provenance.

    Returns:
        :class:`TrainResult`.
    """
    cfg = train_config
    layout = predictor.layout
    val_h = validation_horizon(cfg, layout)
    module = predictor.module
    params = trainable(module)
    opt = make_optimizer(params, cfg)
    torch.manual_seed(cfg.seed)  # dropout
    gen = torch.Generator().manual_seed(cfg.seed)  # shuffling and augmentation
    feats = torch.as_tensor(train_windows.features, dtype=torch.float32)  # (M, k, 4d)
    target = torch.as_tensor(train_windows.target, dtype=torch.float32)  # (M, N, d)
    m = feats.shape[0]

    def train_epoch() -> float:
        order = torch.randperm(m, generator=gen)
        total = 0.0
        for i in range(0, m, cfg.batch_size):
            idx = order[i : i + cfg.batch_size]
            f, t = feats[idx], target[idx]  # (B, k, 4d), (B, N, d)
            f, t = augment(f, t, layout, cfg, gen)
            y = module.core(module.encode_inputs(f))  # (B, N, d) normalised
            loss = torch.mean((y - module.encode_target(f, t)) ** 2)
            optimizer_step(opt, loss, params, cfg.grad_clip)
            total += float(loss.detach()) * idx.numel()
        return total / m

    loop = epoch_loop(
        module,
        opt,
        cfg,
        train_epoch=train_epoch,
        validate=lambda: _validation_error_mm(predictor, val_windows, val_h),
        initial_loss=lambda: _train_loss(module, feats, target),
        on_epoch=on_epoch,
        progress=progress,
        desc="train",
    )
    predictor.provenance = {
        **(provenance or {}),
        "train_config": cfg.to_dict(),
        "n_train_windows": int(m),
        "n_val_windows": int(len(val_windows)),
        **loop_provenance(loop, val_h),
    }
    return TrainResult(
        predictor=predictor, history=loop.history, best_epoch=loop.best_epoch, wall_s=loop.wall_s
    )
