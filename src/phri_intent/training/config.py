"""How to train: :class:`TrainConfig` and the presets (TOML files, the one preset form).

A preset (``presets/<name>.toml`` inside this package, or any TOML file) has a ``[model]``
table (:class:`~phri_intent.predict.config.ModelConfig` fields) and a ``[train]`` table
(:class:`TrainConfig` fields). The learning rate follows the authors' configuration: a
factor going geometrically from 1 to ``lr_final_factor`` (0.05) over ``lr_decay_epochs``
(30) epochs, then flat.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import ClassVar

from phri_intent.predict.config import ConfigDict, ModelConfig
from phri_intent.validation import integer_in

OPTIMIZERS = ("adam", "adamw", "sgd")

#: Built-in presets (``src/phri_intent/training/presets/<name>.toml``).
PRESETS = ("paper", "quick")

#: Upper bounds of the sizes a config may ask for: far above any real run, low enough that
#: a typo cannot start days of work or exhaust the memory (the refusal states the limit).
MAX_EPOCHS = 10_000
MAX_BATCH = 65_536
MAX_STRIDE = 1_000  # samples (8 s at 125 Hz)
MAX_HIDDEN = 4_096
MAX_LAYERS = 16


@dataclass(frozen=True)
class TrainConfig(ConfigDict):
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

    _where: ClassVar[str] = "train config"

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
            ("epochs", 1, MAX_EPOCHS),
            ("batch_size", 1, MAX_BATCH),
            ("lr_decay_epochs", 1, MAX_EPOCHS),
            ("stride", 1, MAX_STRIDE),
            ("val_stride", 1, MAX_STRIDE),
            ("val_horizon", 0, MAX_STRIDE),
        )
        for name, low, high in ints:
            integer_in(f"train.{name}", getattr(self, name), low, high)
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
        res = resources.files("phri_intent.training") / "presets" / f"{name_or_path}.toml"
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
    check_model_size(model, where=f"{where} [model]")
    train = TrainConfig.from_dict(data.get("train", {}), where=f"{where} [train]")
    return model, train


def check_model_size(model: ModelConfig, *, where: str) -> None:
    """Refuse an architecture beyond :data:`MAX_HIDDEN` units or :data:`MAX_LAYERS` layers.

    Raises:
        ValueError: ``hidden``, ``layers`` or an ``fc`` width (or their count) is over the
            limit; the message names ``where`` and the key.
    """
    if model.hidden > MAX_HIDDEN:
        raise ValueError(
            f"{where}: hidden must be at most {MAX_HIDDEN:,} units, got {model.hidden}"
        )
    if model.layers > MAX_LAYERS:
        raise ValueError(f"{where}: layers must be at most {MAX_LAYERS}, got {model.layers}")
    if len(model.fc) > MAX_LAYERS or any(w > MAX_HIDDEN for w in model.fc):
        raise ValueError(
            f"{where}: fc must hold at most {MAX_LAYERS} widths of at most {MAX_HIDDEN:,} "
            f"units, got {list(model.fc)}"
        )
