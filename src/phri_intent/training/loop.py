"""The one training loop both learned models share: epochs, optimiser, augmentation.

The window trainer (:mod:`phri_intent.training.window`, also used by fine-tuning) and the
streaming trainer (:mod:`phri_intent.training.streaming`) differ only in how they cut and
score their data; each passes its ``train_epoch`` / ``validate`` into :func:`epoch_loop`,
which owns the learning-rate schedule, model selection and the history, and both take
their optimiser (:func:`make_optimizer`), gradient step (:func:`optimizer_step`) and
augmentation (:func:`augment`) from here.
"""

from __future__ import annotations

import copy
import datetime as dt
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import torch
from tqdm import tqdm

from phri_intent import __version__
from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout
from phri_intent.training.config import TrainConfig


@dataclass(frozen=True)
class EpochStats:
    """One line of the training history.

    Attributes:
        epoch: 0 for the model before any update, then 1..epochs.
        train_loss: Mean training loss of the epoch (normalised MSE); at epoch 0 the loss
            of the initial model on the training windows.
        val_e_rms_mm: Validation e_RMS at ``val_horizon`` (mm), mean over validation
            episodes; NaN without validation episodes.
        lr: Learning rate used in the epoch (at epoch 0: the initial one).
        wall_s: Seconds since training started.
    """

    epoch: int
    train_loss: float
    val_e_rms_mm: float
    lr: float
    wall_s: float


def check_init(init: object, cls: type, what: str) -> None:
    """Refuse an ``init`` that is not a ``cls`` model object (e.g. a checkpoint path).

    Raises:
        TypeError: Naming ``what`` the trainer continues and the loader to use.
    """
    if init is not None and not isinstance(init, cls):
        raise TypeError(
            f"init must be a {what} predictor ({cls.__name__}), got {type(init).__name__}; "
            "load a checkpoint with phri_intent.predict.load (load_lstm for a window model)"
        )


def resolve_init(
    init: Any, cls: type, what: str, model_config: Any, layout: FeatureLayout | None
) -> tuple[Any, FeatureLayout]:
    """The architecture and layout a trainer builds: the initial model's, or those given.

    Args:
        init: The model to continue from (a ``cls``), or None.
        cls: The trainer's predictor class.
        what: How the trainer names it in errors (``window LSTM+FC``, ...).
        model_config: The architecture asked for (None: the initial model's).
        layout: The layout asked for (None: the initial model's, or the default).

    Raises:
        TypeError: ``init`` is not a ``cls`` (see :func:`check_init`).
        ValueError: A config or layout that differs from the initial model's, or neither a
            config nor an initial model.
    """
    check_init(init, cls, what)
    if init is None:
        if model_config is None:
            raise ValueError("model_config is required when training from scratch (init=None)")
        return model_config, layout or FeatureLayout()
    if model_config is not None and model_config != init.config:
        raise ValueError(
            f"model_config {model_config} differs from the initial model's config "
            f"{init.config}; pass model_config=None to continue training"
        )
    if layout is not None and layout != init.layout:
        raise ValueError(f"layout {layout} differs from the initial model's layout {init.layout}")
    return init.config, init.layout


def copy_initial(init: Any) -> Any:
    """A trainable copy of an initial window or streaming model (the object is not touched)."""
    return type(init)(
        init.config, init.layout, init.normalizer, module=copy.deepcopy(init.module), name=init.name
    )


def check_disjoint(train: Sequence[Episode], val: Sequence[Episode]) -> None:
    """Refuse validation episodes that are also training episodes (same object or id)."""
    ids = {id(e) for e in train}
    names = {e.meta.episode_id for e in train}
    for e in val:
        if id(e) in ids or e.meta.episode_id in names:
            raise ValueError(
                f"episode {e.meta.episode_id!r} is both in the training and the validation "
                "episodes; validation must use held-out episodes"
            )


def rotate_augment(
    feats: torch.Tensor, target: torch.Tensor, layout: FeatureLayout, gen: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """Rotate windows about the vertical axis by random angles (x-y components only)."""
    b = feats.shape[0]
    theta = (torch.rand(b, generator=gen) * 2.0 - 1.0) * math.pi
    c = torch.cos(theta)[:, None]  # (B, 1)
    s = torch.sin(theta)[:, None]
    feats = feats.clone()
    target = target.clone()
    for g in ("x", "xd", "u_h", "x_ref_r"):
        sl = layout.group(g)
        ix, iy = sl.start, sl.start + 1
        fx, fy = feats[:, :, ix].clone(), feats[:, :, iy].clone()  # (B, k)
        feats[:, :, ix] = c * fx - s * fy
        feats[:, :, iy] = s * fx + c * fy
    tx, ty = target[:, :, 0].clone(), target[:, :, 1].clone()  # (B, N)
    target[:, :, 0] = c * tx - s * ty
    target[:, :, 1] = s * tx + c * ty
    return feats, target


def translate_augment(
    feats: torch.Tensor,
    target: torch.Tensor,
    layout: FeatureLayout,
    amplitude: float,
    gen: torch.Generator,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Shift windows and targets by a random planar offset of up to ``amplitude`` (m)."""
    off = (torch.rand(feats.shape[0], 1, layout.dof, generator=gen) * 2.0 - 1.0) * amplitude
    feats = feats.clone()
    for g in ("x", "x_ref_r"):
        feats[:, :, layout.group(g)] += off
    return feats, target + off


def augment(
    feats: torch.Tensor,
    target: torch.Tensor,
    layout: FeatureLayout,
    cfg: TrainConfig,
    gen: torch.Generator,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The training augmentation ``cfg`` asks for: rotation, then translation.

    Args:
        feats: (B, L, 4*dof) windows or segments.
        target: (B, M, dof) their future positions (m), any M.
        layout: Feature layout.
        cfg: ``augment_rotation`` and ``augment_translation_m``.
        gen: The generator the random angles and offsets are drawn from (in this order).
    """
    if cfg.augment_rotation:
        feats, target = rotate_augment(feats, target, layout, gen)
    if cfg.augment_translation_m > 0:
        feats, target = translate_augment(feats, target, layout, cfg.augment_translation_m, gen)
    return feats, target


def validation_horizon(cfg: TrainConfig, layout: FeatureLayout) -> int:
    """The horizon validation scores at; checks the settings that depend on the layout.

    Raises:
        ValueError: Rotation augmentation without 2 or 3 DoF, or a validation horizon
            beyond N.
    """
    if cfg.augment_rotation and layout.dof not in (2, 3):
        raise ValueError(
            f"train.augment_rotation rotates the x-y plane; it needs 2 or 3 DoF, got {layout.dof}"
        )
    val_h = cfg.val_horizon or layout.horizon
    if val_h > layout.horizon:
        raise ValueError(f"train.val_horizon {val_h} exceeds the horizon N = {layout.horizon}")
    return val_h


def make_optimizer(params: Sequence[torch.nn.Parameter], cfg: TrainConfig) -> torch.optim.Optimizer:
    """The optimiser ``cfg.optimizer`` names, over ``params``."""
    if cfg.optimizer == "adam":
        return torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    if cfg.optimizer == "adamw":
        return torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    return torch.optim.SGD(params, lr=cfg.lr, momentum=cfg.momentum, weight_decay=cfg.weight_decay)


def trainable(module: torch.nn.Module) -> list[torch.nn.Parameter]:
    """The parameters with ``requires_grad``.

    Raises:
        ValueError: Everything is frozen.
    """
    params = [p for p in module.parameters() if p.requires_grad]
    if not params:
        raise ValueError("no trainable parameters (everything is frozen)")
    return params


def optimizer_step(
    opt: torch.optim.Optimizer,
    loss: torch.Tensor,
    params: Sequence[torch.nn.Parameter],
    grad_clip: float,
) -> None:
    """One gradient step on ``loss``, the gradient norm clipped at ``grad_clip`` (0: off)."""
    opt.zero_grad(set_to_none=True)
    loss.backward()
    if grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(params, grad_clip)
    opt.step()


#: The kind of predictor a trainer returns.
PredictorT = TypeVar("PredictorT")


@dataclass
class TrainResult(Generic[PredictorT]):
    """What a trainer returns (window, streaming, fine-tuning).

    Attributes:
        predictor: The model with the weights of the best validation epoch (the last epoch
            without validation episodes).
        history: One :class:`EpochStats` per epoch, from epoch 0.
        best_epoch: Epoch whose weights ``predictor`` holds.
        wall_s: Total training time (s).
    """

    predictor: PredictorT
    history: list[EpochStats] = field(default_factory=list)
    best_epoch: int = 0
    wall_s: float = 0.0


@dataclass
class EpochLoopResult:
    """What :func:`epoch_loop` returns (the module already holds the best weights)."""

    history: list[EpochStats]
    best_epoch: int
    best_val: float
    wall_s: float


def epoch_loop(
    module: torch.nn.Module,
    opt: torch.optim.Optimizer,
    cfg: TrainConfig,
    *,
    train_epoch: Callable[[], float],
    validate: Callable[[], float],
    initial_loss: Callable[[], float],
    on_epoch: Callable[[EpochStats], None] | None = None,
    progress: bool = False,
    desc: str = "train",
) -> EpochLoopResult:
    """The epoch loop both training modes share: LR schedule, model selection, history.

    Epoch 0 scores the initial weights (``validate``, then ``initial_loss``); each epoch
    then sets the scheduled learning rate, runs ``train_epoch`` (which returns its mean
    loss) with the module in train mode (a fully frozen LSTM stays in eval mode, so that
    its dropout does not perturb the features the head learns from) and validates. The
    weights of the lowest validation score are restored at the end (without validation,
    NaN, the last epoch's), and the module is left in eval mode.
    """
    lstm = getattr(module, "lstm", None)
    lstm_frozen = lstm is not None and not any(p.requires_grad for p in lstm.parameters())
    t0 = time.perf_counter()
    history: list[EpochStats] = []

    def record(stats: EpochStats) -> None:
        history.append(stats)
        if on_epoch is not None:
            on_epoch(stats)

    best_val = validate()
    best_state = copy.deepcopy(module.state_dict())
    best_epoch = 0
    record(EpochStats(0, initial_loss(), best_val, cfg.lr, time.perf_counter() - t0))
    bar = tqdm(
        range(1, cfg.epochs + 1), desc=desc, unit="epoch", file=sys.stderr, disable=not progress
    )
    for epoch in bar:
        lr = cfg.lr * cfg.lr_factor(epoch)
        for group in opt.param_groups:
            group["lr"] = lr
        module.train()
        if lstm_frozen:
            assert lstm is not None
            lstm.eval()
        loss = train_epoch()
        if not math.isfinite(loss):
            raise ValueError(
                f"training diverged: the mean training loss of epoch {epoch} is {loss!r}; "
                "no model is kept (check the data for implausible values, or lower train.lr)"
            )
        module.eval()
        val = validate()
        if math.isnan(val) or not val >= best_val:
            # Without validation (NaN) the last epoch is kept.
            best_val, best_epoch = val, epoch
            best_state = copy.deepcopy(module.state_dict())
        stats = EpochStats(epoch, loss, val, lr, time.perf_counter() - t0)
        bar.set_postfix(loss=f"{stats.train_loss:.4g}", val_mm=f"{val:.3f}")
        record(stats)
    bar.close()
    module.load_state_dict(best_state)
    module.eval()
    return EpochLoopResult(history, best_epoch, best_val, time.perf_counter() - t0)


def loop_provenance(loop: EpochLoopResult, val_horizon: int) -> dict[str, Any]:
    """The provenance fields every trainer records after its loop (plain python)."""
    return {
        "best_epoch": int(loop.best_epoch),
        "best_val_e_rms_mm": float(loop.best_val),
        "val_horizon": int(val_horizon),
        "epochs_run": int(len(loop.history) - 1),
        "wall_s": float(loop.wall_s),
        "library_version": __version__,
        "created_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    }
