"""Training the LSTM+FC predictor: one explicit loop, validation by episode, presets.

``train_model`` cuts the training episodes into windows, fits the normaliser on them (and
on nothing else), and runs :func:`run_training`, the one training loop, which
:func:`phri_intent.predict.transfer.finetune` also uses with the LSTM frozen. Validation
windows come from whole held-out episodes, never from windows of a training episode.

The learning rate follows the authors' configuration: a factor going geometrically from 1
to ``lr_final_factor`` (0.05) over ``lr_decay_epochs`` (30) epochs, then flat.
"""

from __future__ import annotations

import copy
import datetime as dt
import math
import sys
import time
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from phri_intent import __version__
from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout, Windows
from phri_intent.data.windows import make_windows
from phri_intent.metrics import MM, window_rms
from phri_intent.predict.model import LSTMPredictor, ModelConfig, fit_normalizer

OPTIMIZERS = ("adam", "adamw", "sgd")

#: Built-in presets (``src/phri_intent/presets/<name>.toml``).
PRESETS = ("paper", "quick")


@dataclass(frozen=True)
class TrainConfig:
    """How to train (or fine-tune) the predictor.

    Attributes:
        epochs: Passes over the training windows (the paper: 25).
        batch_size: Windows per gradient step.
        lr: Initial learning rate.
        optimizer: ``adam``, ``adamw`` or ``sgd`` (with ``momentum``).
        momentum: SGD momentum (only read for ``sgd``).
        weight_decay: L2 penalty (decoupled for ``adamw``).
        lr_final_factor: The learning-rate factor reached after ``lr_decay_epochs``, in
            (0, 1]; 1 keeps the rate constant.
        lr_decay_epochs: Epochs over which the factor decays geometrically from 1 to
            ``lr_final_factor``; flat afterwards.
        grad_clip: Largest gradient norm (0 disables clipping).
        stride: Step between training window ends (samples); 1 uses every window.
        val_stride: Step between validation window ends (samples).
        val_horizon: Horizon H (samples) of the validation e_RMS used to pick the best
            epoch; 0 means the full horizon N.
        augment_rotation: Rotate each training window (inputs and target together) by a
            random angle about the vertical axis (x-y plane); only for 2 or 3 DoF.
        augment_translation_m: Shift each training window's positions (x, x_ref_r and the
            target) by a random offset, uniform in +-this many metres per axis (only
            matters for absolute inputs).
        seed: Seed of the weight initialisation, the shuffling, dropout and augmentation.
    """

    epochs: int = 25
    batch_size: int = 64
    lr: float = 1e-3
    optimizer: str = "adam"
    momentum: float = 0.9
    weight_decay: float = 0.0
    lr_final_factor: float = 0.05
    lr_decay_epochs: int = 30
    grad_clip: float = 1.0
    stride: int = 1
    val_stride: int = 1
    val_horizon: int = 0
    augment_rotation: bool = False
    augment_translation_m: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        ints = (
            ("epochs", 1),
            ("batch_size", 1),
            ("lr_decay_epochs", 1),
            ("stride", 1),
            ("val_stride", 1),
            ("val_horizon", 0),
        )
        for name, low in ints:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"train.{name} must be an integer >= {low}, got {v!r}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool):
            raise ValueError(f"train.seed must be an integer, got {self.seed!r}")
        if not (isinstance(self.lr, int | float) and self.lr > 0 and math.isfinite(self.lr)):
            raise ValueError(f"train.lr must be a positive number, got {self.lr!r}")
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(
                f"train.optimizer must be one of {list(OPTIMIZERS)}, got {self.optimizer!r}"
            )
        if not 0.0 <= self.momentum < 1.0:
            raise ValueError(f"train.momentum must be in [0, 1), got {self.momentum!r}")
        if not self.weight_decay >= 0.0:
            raise ValueError(f"train.weight_decay must be >= 0, got {self.weight_decay!r}")
        if not 0.0 < self.lr_final_factor <= 1.0:
            raise ValueError(
                f"train.lr_final_factor must be in (0, 1], got {self.lr_final_factor!r}"
            )
        if not self.grad_clip >= 0.0:
            raise ValueError(f"train.grad_clip must be >= 0 (0: off), got {self.grad_clip!r}")
        if not isinstance(self.augment_rotation, bool):
            raise ValueError(
                f"train.augment_rotation must be true or false, got {self.augment_rotation!r}"
            )
        if not self.augment_translation_m >= 0.0:
            raise ValueError(
                f"train.augment_translation_m must be >= 0, got {self.augment_translation_m!r}"
            )

    def lr_factor(self, epoch: int) -> float:
        """Learning-rate factor of (1-based) ``epoch``: 1 at epoch 1, geometric, then flat."""
        e = min(max(epoch - 1, 0), self.lr_decay_epochs)
        return float(self.lr_final_factor ** (e / self.lr_decay_epochs))

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (for checkpoints' provenance and TOML presets)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, where: str = "train config") -> TrainConfig:
        """Build from a dict, rejecting unknown keys (naming them and ``where``)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(known)}")
        try:
            return cls(**d)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: {exc}") from exc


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


@dataclass
class TrainResult:
    """What training returns.

    Attributes:
        predictor: The model with the weights of the best validation epoch (the last epoch
            without validation episodes).
        history: One :class:`EpochStats` per epoch, starting with epoch 0.
        best_epoch: Epoch whose weights ``predictor`` holds.
        wall_s: Total training time (s).
    """

    predictor: LSTMPredictor
    history: list[EpochStats] = field(default_factory=list)
    best_epoch: int = 0
    wall_s: float = 0.0


def load_preset(name_or_path: str | Path) -> tuple[ModelConfig, TrainConfig]:
    """Read a preset: a built-in name (``paper``, ``quick``) or a TOML file.

    The file has a ``[model]`` table (:class:`ModelConfig` fields) and a ``[train]`` table
    (:class:`TrainConfig` fields); either may be omitted (defaults). Unknown tables or keys
    are rejected, naming them and the file.

    Raises:
        ValueError: Unknown preset name, unreadable file, unknown key or bad value.
    """
    text: str
    where: str
    if isinstance(name_or_path, str) and name_or_path in PRESETS:
        res = resources.files("phri_intent") / "presets" / f"{name_or_path}.toml"
        text = res.read_text(encoding="utf-8")
        where = f"preset {name_or_path!r}"
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise ValueError(
                f"preset {str(name_or_path)!r}: neither a built-in preset {list(PRESETS)} nor "
                "an existing TOML file"
            )
        text = path.read_text(encoding="utf-8")
        where = str(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{where}: not valid TOML: {exc}") from exc
    unknown = sorted(set(data) - {"model", "train"})
    if unknown:
        raise ValueError(f"{where}: unknown table(s) {unknown}; allowed: ['model', 'train']")
    for table in ("model", "train"):
        if table in data and not isinstance(data[table], dict):
            raise ValueError(f"{where}: {table!r} must be a table")
    model = ModelConfig.from_dict(data.get("model", {}), where=f"{where} [model]")
    train = TrainConfig.from_dict(data.get("train", {}), where=f"{where} [train]")
    return model, train


def train_model(
    train_episodes: Sequence[Episode],
    val_episodes: Sequence[Episode],
    *,
    model_config: ModelConfig | None = None,
    train_config: TrainConfig,
    layout: FeatureLayout | None = None,
    init: Path | str | LSTMPredictor | None = None,
    on_epoch: Callable[[EpochStats], None] | None = None,
    progress: bool = False,
) -> TrainResult:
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
        init: A checkpoint path or a predictor to continue from: its weights are the
            starting point and its normaliser is kept (not refitted). The object passed is
            not modified.
        on_epoch: Called with each epoch's stats (epoch 0 included); an exception it raises
            (e.g. ``optuna.TrialPruned``) stops training and propagates.
        progress: Show a tqdm progress bar on stderr.

    Returns:
        The best-validation predictor, the history, the best epoch and the wall time.

    Raises:
        ValueError: Inconsistent config / layout / init, or no training windows.
    """
    start_pred = _resolve_init(init)
    if start_pred is not None:
        if model_config is not None and model_config != start_pred.config:
            raise ValueError(
                f"model_config {model_config} differs from the initial model's config "
                f"{start_pred.config}; pass model_config=None to continue training"
            )
        if layout is not None and layout != start_pred.layout:
            raise ValueError(
                f"layout {layout} differs from the initial model's layout {start_pred.layout}"
            )
        layout = start_pred.layout
        model_config = start_pred.config
    if model_config is None:
        raise ValueError("model_config is required when training from scratch (init=None)")
    layout = layout or FeatureLayout()
    check_disjoint(train_episodes, val_episodes)
    train_w = make_windows(train_episodes, layout, stride=train_config.stride)
    if len(train_w) == 0:
        raise ValueError(
            f"no training windows: {len(train_episodes)} episode(s), each must hold at least "
            f"k + N = {layout.window + layout.horizon} samples"
        )
    val_w = make_windows(val_episodes, layout, stride=train_config.val_stride)
    torch.manual_seed(train_config.seed)
    if start_pred is None:
        normalizer = fit_normalizer(train_w.features, train_w.target, layout, model_config)
        predictor = LSTMPredictor(model_config, layout, normalizer)
        init_desc: str | None = None
    else:
        predictor = LSTMPredictor(
            start_pred.config,
            start_pred.layout,
            start_pred.normalizer,
            module=copy.deepcopy(start_pred.module),
            name=start_pred.name,
        )
        init_desc = str(init) if not isinstance(init, LSTMPredictor) else f"<{init.name}>"
    provenance = {
        "mode": "train" if start_pred is None else "continue",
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


def _resolve_init(init: Path | str | LSTMPredictor | None) -> LSTMPredictor | None:
    if init is None or isinstance(init, LSTMPredictor):
        return init
    from phri_intent.predict.checkpoint import load_predictor

    pred = load_predictor(init)
    if not isinstance(pred, LSTMPredictor):
        raise ValueError(
            f"init {init}: holds a {type(pred).__name__}, train_model continues only window "
            "(LSTMPredictor) checkpoints"
        )
    return pred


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
        for i in range(0, feats.shape[0], 4096):
            f, t = feats[i : i + 4096], target[i : i + 4096]
            y = module.core(module.encode_inputs(f))  # type: ignore[operator]
            total += float(((y - module.encode_target(f, t)) ** 2).mean()) * f.shape[0]  # type: ignore[operator]
    module.train(was)
    return total / feats.shape[0]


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


def run_training(
    predictor: LSTMPredictor,
    train_windows: Windows,
    val_windows: Windows,
    *,
    train_config: TrainConfig,
    on_epoch: Callable[[EpochStats], None] | None = None,
    progress: bool = False,
    provenance: dict[str, Any] | None = None,
) -> TrainResult:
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
            if cfg.augment_rotation:
                f, t = rotate_augment(f, t, layout, gen)
            if cfg.augment_translation_m > 0:
                f, t = translate_augment(f, t, layout, cfg.augment_translation_m, gen)
            y = module.core(module.encode_inputs(f))  # (B, N, d) normalised
            loss = torch.mean((y - module.encode_target(f, t)) ** 2)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
            opt.step()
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
    history, best_epoch, best_val, wall = loop.history, loop.best_epoch, loop.best_val, loop.wall_s
    predictor.provenance = {
        **(provenance or {}),
        "train_config": cfg.to_dict(),
        "n_train_windows": int(m),
        "n_val_windows": int(len(val_windows)),
        "best_epoch": int(best_epoch),
        "best_val_e_rms_mm": float(best_val),
        "val_horizon": int(val_h),
        "epochs_run": int(len(history) - 1),
        "wall_s": float(wall),
        "library_version": __version__,
        "created_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    }
    return TrainResult(predictor=predictor, history=history, best_epoch=best_epoch, wall_s=wall)
