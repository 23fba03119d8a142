"""Settings of the unseen-trials protocol shared by its recipes."""

from __future__ import annotations

from dataclasses import dataclass, replace

from phri_intent.predict.config import ModelConfig
from phri_intent.training.config import TrainConfig, load_preset
from phri_intent.training.transfer import FINETUNE


@dataclass(frozen=True)
class CVConfig:
    """Settings shared by the recipes (the fine-tuning ones default to ``phri-intent finetune``'s).

    Attributes:
        preset: Model / training preset of the real-only LSTM (name or TOML path).
        base: Residual base of the real-only LSTM (overrides the preset's).
        real_stride: Step between training windows cut from real trials (samples).
        scratch_epochs: Epochs of the real-only LSTM.
        finetune_epochs: Fine-tuning epochs (FC head only, and every layer).
        finetune_lr_fc: Fine-tuning learning rate, FC head only.
        finetune_lr_all: Fine-tuning learning rate, every layer.
        val_fraction: Fraction of each training trial cut into validation blocks.
        val_blocks: Validation blocks per training trial.
        eval_stride: Step between scored windows of the test trials.
        ridge_alphas: Ridge weights the linear residual chooses among on validation.
        seed: Seed of the weight initialisation and shuffling.
    """

    preset: str = "quick"
    base: str = "impedance"
    real_stride: int = FINETUNE.stride
    scratch_epochs: int = 30
    finetune_epochs: int = FINETUNE.epochs
    finetune_lr_fc: float = FINETUNE.lr_lstm
    finetune_lr_all: float = FINETUNE.lr_none
    val_fraction: float = FINETUNE.val_fraction
    val_blocks: int = FINETUNE.val_blocks
    eval_stride: int = 2
    ridge_alphas: tuple[float, ...] = (1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("real_stride", "scratch_epochs", "finetune_epochs", "val_blocks"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"CVConfig.{name} must be an integer >= 1, got {v!r}")
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"CVConfig.val_fraction must be in (0, 1), got {self.val_fraction!r}")
        if not self.ridge_alphas or any(a <= 0 for a in self.ridge_alphas):
            raise ValueError(f"CVConfig.ridge_alphas must be positive, got {self.ridge_alphas!r}")

    def train_config(self) -> TrainConfig:
        """The preset's training settings at the real-data stride and this seed."""
        _, tc = load_preset(self.preset)
        return replace(tc, stride=self.real_stride, val_stride=self.real_stride, seed=self.seed)

    def model_config(self) -> ModelConfig:
        """The preset's architecture with this config's residual base."""
        mc, _ = load_preset(self.preset)
        return replace(mc, base=self.base)
