"""The rows of the unseen-trials protocol: each a named way to get a predictor from a fold.

The physical baselines (no training), the linear residual over the impedance rollout, the
LSTM trained on the real trials only, pre-trained models fine-tuned, and any of the learned
ones calibrated. A recipe sees only its fold's training pieces and validation blocks.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout
from phri_intent.data.windows import make_windows
from phri_intent.experiment.protocols.real_cv.config import CVConfig
from phri_intent.predict.base import Predictor
from phri_intent.predict.baselines import make_baseline
from phri_intent.predict.calibrate import calibrate_residual
from phri_intent.predict.config import ModelConfig
from phri_intent.predict.ridge import RidgeConfig, RidgeResidual
from phri_intent.predict.window import LSTMPredictor
from phri_intent.training.config import TrainConfig
from phri_intent.training.fit import FinetuneFit, Recipe, RidgeFitConfig, WindowFit, fit


@dataclass(frozen=True)
class BaselineRecipe:
    """A physical baseline: nothing is learned (``constant-velocity``, ``impedance``, ...)."""

    name: str
    learned: bool = False

    def fit(
        self, train: Sequence[Episode], val: Sequence[Episode], layout: FeatureLayout
    ) -> Predictor:
        """The baseline itself."""
        return make_baseline(self.name, layout)


@dataclass(frozen=True)
class RidgeRecipe:
    """The linear residual over the rollout, its ridge weight chosen on validation."""

    config: RidgeConfig = field(default_factory=RidgeConfig)
    alphas: tuple[float, ...] = CVConfig.ridge_alphas
    stride: int = 2
    name: str = "ridge"
    learned: bool = True

    def fit(
        self, train: Sequence[Episode], val: Sequence[Episode], layout: FeatureLayout
    ) -> Predictor:
        """Closed-form fit on ``train``; alpha chosen on ``val`` (or the config's without)."""
        config = RidgeFitConfig(self.config, self.alphas, self.stride, self.name)
        return fit("ridge", train, val, config, layout=layout).predictor


@dataclass(frozen=True)
class ScratchRecipe:
    """The LSTM+FC trained on the fold's real trials only (no pre-training)."""

    model_config: ModelConfig
    train_config: TrainConfig
    name: str = "real-only"
    learned: bool = True

    def fit(
        self, train: Sequence[Episode], val: Sequence[Episode], layout: FeatureLayout
    ) -> Predictor:
        """Train from scratch; the epoch with the lowest validation error is kept."""
        config = WindowFit(self.model_config, self.train_config)
        return fit("window", train, val, config, layout=layout).predictor


@dataclass(frozen=True)
class FinetuneRecipe:
    """A pre-trained model fine-tuned on the fold's trials (``freeze``: ``lstm`` or ``none``)."""

    base: LSTMPredictor
    train_config: TrainConfig
    freeze: str
    name: str
    learned: bool = True

    def fit(
        self, train: Sequence[Episode], val: Sequence[Episode], layout: FeatureLayout
    ) -> Predictor:
        """Fine-tune a copy of the base; epoch 0 (the base itself) is a candidate."""
        if layout != self.base.layout:
            raise ValueError(f"{self.name}: base layout {self.base.layout} differs from {layout}")
        config = FinetuneFit(self.base, self.train_config, self.freeze)
        return fit("finetune", train, val, config, layout=layout).predictor


def calibration_blocks(val: Sequence[Episode]) -> list[Episode]:
    """The validation blocks a calibration may fit on: the first of each trial's blocks.

    :func:`run_fold` scores validation on the other blocks only, so a calibrated row's
    validation score is not measured on the windows its weights were fitted on.
    """
    first = [b for b in val if b.meta.episode_id.endswith("[val0]")]
    return first or list(val)


@dataclass(frozen=True)
class CalibratedRecipe:
    """Another recipe, then its residual shrunk per step towards its base.

    The weights (:func:`~phri_intent.predict.calibrate.calibrate_residual`) are fitted on
    the first validation block of each training trial (:func:`calibration_blocks`).
    """

    inner: Recipe
    stride: int = 2

    @property
    def name(self) -> str:
        """``<inner>+cal``."""
        return f"{self.inner.name}+cal"

    @property
    def learned(self) -> bool:
        """Always: the weights are fitted."""
        return True

    def fit(
        self, train: Sequence[Episode], val: Sequence[Episode], layout: FeatureLayout
    ) -> Predictor:
        """Fit the inner recipe, then the per-step weights on the calibration blocks."""
        pred = self.inner.fit(train, val, layout)
        if not isinstance(pred, LSTMPredictor | RidgeResidual):
            raise ValueError(f"{self.name}: {pred.name!r} has no residual to calibrate")
        windows = make_windows(calibration_blocks(val), layout, stride=self.stride)
        model, _ = calibrate_residual(pred, windows)
        return model


def default_recipes(
    config: CVConfig,
    bases: Mapping[str, LSTMPredictor] | None = None,
    *,
    calibrated: bool = True,
    scratch_bases: Sequence[str] = (),
) -> list[Recipe]:
    """The protocol's rows: baselines, ridge, real-only LSTM and, per base, two fine-tunings.

    Args:
        config: Shared settings.
        bases: Pre-trained models by label (e.g. ``{"sim": base}``); each gives the rows
            ``<label>+ft-fc`` (the paper's transfer) and ``<label>+ft-all`` (every layer).
        calibrated: Also a ``+cal`` row (:class:`CalibratedRecipe`) of every learned row
            whose model is a residual over the impedance rollout.
        scratch_bases: Further real-only LSTMs over these bases (rows ``real-only[<base>]``),
            to compare bases with everything else equal.
    """
    tc = config.train_config()
    rows: list[Recipe] = [
        BaselineRecipe("constant-velocity"),
        BaselineRecipe("constant-acceleration"),
        BaselineRecipe("impedance"),
        RidgeRecipe(alphas=config.ridge_alphas),
        ScratchRecipe(config.model_config(), replace(tc, epochs=config.scratch_epochs)),
    ]
    rows += [
        ScratchRecipe(
            replace(config.model_config(), base=b),
            replace(tc, epochs=config.scratch_epochs),
            name=f"real-only[{b}]",
        )
        for b in scratch_bases
    ]
    for label, base in (bases or {}).items():
        for freeze, lr, suffix in (
            ("lstm", config.finetune_lr_fc, "ft-fc"),
            ("none", config.finetune_lr_all, "ft-all"),
        ):
            ft = replace(tc, epochs=config.finetune_epochs, lr=lr)
            rows.append(FinetuneRecipe(base, ft, freeze, f"{label}+{suffix}"))
    if calibrated:
        rows += [
            CalibratedRecipe(r)
            for r in list(rows)
            if isinstance(r, RidgeRecipe)
            or (isinstance(r, ScratchRecipe) and r.model_config.base == "impedance")
            or (isinstance(r, FinetuneRecipe) and r.base.config.base == "impedance")
        ]
    return rows
