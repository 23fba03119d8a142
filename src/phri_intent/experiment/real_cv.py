"""Cross-validation on real recordings with folds that look like new data (beyond the paper).

A user's next trials are rarely more repetitions of the trials a model was trained on:
they are a new path shape, or a new person. Three kinds of fold, each reported:

- ``new-shape``: inside a person, every trial of one path shape is held out and the model
  is trained on the person's other shapes (davide: the straight lines against the S-shapes);
- ``new-person``: every trial of one person is held out, the model is trained on the others;
- ``trial``: leave one trial out inside a person (the protocol of the older benches).

Path shapes are told apart from the nominal reference alone (:func:`path_shapes`), so the
protocol runs on any user's folder of trials.

Every row is a named :class:`Recipe`: the physical baselines (no training), the linear
residual over the impedance rollout, the LSTM trained on the real trials only, and
pre-trained models fine-tuned. A recipe sees only its fold's training trials: their
validation blocks (:func:`~phri_intent.data.windows.split_validation`) pick epochs and
ridge weights, and their scores are recorded beside the test scores, so that defaults are
chosen on validation and never on the trials a figure reports (:func:`choose_on_validation`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout
from phri_intent.data.windows import make_windows, split_validation
from phri_intent.metrics import HORIZONS
from phri_intent.predict.base import Predictor
from phri_intent.predict.baselines import make_baseline
from phri_intent.predict.calibrate import calibrate_residual
from phri_intent.predict.evaluate import evaluate
from phri_intent.predict.model import LSTMPredictor, ModelConfig
from phri_intent.predict.ridge import RidgeConfig, RidgeResidual, fit_ridge
from phri_intent.predict.train import TrainConfig, load_preset, train_model
from phri_intent.predict.transfer import (
    FINETUNE_EPOCHS,
    FINETUNE_LR,
    FINETUNE_STRIDE,
    FINETUNE_VAL_BLOCKS,
    FINETUNE_VAL_FRACTION,
    finetune,
)

#: Fold kinds, in the order they are reported (what new data looks like first).
FOLD_KINDS: tuple[str, ...] = ("new-shape", "new-person", "trial")

#: Fold kinds whose validation scores choose the defaults (and whose figures lead).
HEADLINE_KINDS: tuple[str, ...] = ("new-shape", "new-person")

#: Two references closer than this (RMS over the path, m) are the same path shape.
SHAPE_TOLERANCE_M = 0.03


@dataclass(frozen=True)
class Fold:
    """One split of the real trials.

    Attributes:
        kind: ``new-shape``, ``new-person`` or ``trial``.
        name: Readable name, e.g. ``davide: shape 2 held out``.
        train: Trials a recipe may learn from.
        test: Trials it is scored on (never among ``train``).
    """

    kind: str
    name: str
    train: tuple[Episode, ...]
    test: tuple[Episode, ...]


def _path_points(ep: Episode, n: int = 64) -> np.ndarray:
    """(n, d) the reference path resampled by arc length (where it moves)."""
    ref = ep.x_ref_r
    seg = np.linalg.norm(np.diff(ref, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 1e-9:
        return np.repeat(ref[:1], n, axis=0)
    u = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(u, s, ref[:, i]) for i in range(ref.shape[1])], axis=1)


def path_shapes(trials: Sequence[Episode], tolerance: float = SHAPE_TOLERANCE_M) -> list[int]:
    """A shape label per trial: trials whose nominal paths coincide share one.

    Two paths are the same shape when, resampled by arc length, their RMS distance (either
    direction of travel) is below ``tolerance`` (m). Labels count from 0 in order of first
    appearance.
    """
    points = [_path_points(ep) for ep in trials]
    labels: list[int] = []
    reps: list[np.ndarray] = []
    for p in points:
        for i, r in enumerate(reps):
            d = min(
                float(np.sqrt(np.mean(np.sum((p - r) ** 2, axis=1)))),
                float(np.sqrt(np.mean(np.sum((p[::-1] - r) ** 2, axis=1)))),
            )
            if d < tolerance:
                labels.append(i)
                break
        else:
            labels.append(len(reps))
            reps.append(p)
    return labels


def make_folds(real: Sequence[Episode], kinds: Sequence[str] = FOLD_KINDS) -> list[Fold]:
    """The folds of each kind over real trials (``meta.subject`` names the person).

    Raises:
        ValueError: An unknown kind.
    """
    unknown = sorted(set(kinds) - set(FOLD_KINDS))
    if unknown:
        raise ValueError(f"unknown fold kind(s) {unknown}; allowed: {list(FOLD_KINDS)}")
    people: dict[str, list[Episode]] = {}
    for ep in real:
        people.setdefault(ep.meta.subject, []).append(ep)
    folds: list[Fold] = []
    if "new-shape" in kinds:
        for person, trials in people.items():
            shapes = path_shapes(trials)
            if len(set(shapes)) < 2:
                continue
            for s in sorted(set(shapes)):
                test = tuple(t for t, k in zip(trials, shapes, strict=True) if k == s)
                train = tuple(t for t, k in zip(trials, shapes, strict=True) if k != s)
                ids = ", ".join(t.meta.episode_id.split("/")[-1] for t in test)
                folds.append(Fold("new-shape", f"{person}: shape of {ids} held out", train, test))
    if "new-person" in kinds and len(people) >= 2:
        for person, trials in people.items():
            train = tuple(t for p, ts in people.items() if p != person for t in ts)
            folds.append(Fold("new-person", f"{person} held out", train, tuple(trials)))
    if "trial" in kinds:
        for trials in people.values():
            if len(trials) < 2:
                continue
            for t in trials:
                train = tuple(o for o in trials if o is not t)
                folds.append(Fold("trial", f"{t.meta.episode_id} held out", train, (t,)))
    return folds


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
    real_stride: int = FINETUNE_STRIDE
    scratch_epochs: int = 30
    finetune_epochs: int = FINETUNE_EPOCHS
    finetune_lr_fc: float = FINETUNE_LR["lstm"]
    finetune_lr_all: float = FINETUNE_LR["none"]
    val_fraction: float = FINETUNE_VAL_FRACTION
    val_blocks: int = FINETUNE_VAL_BLOCKS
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


class Recipe(Protocol):
    """A way to get a predictor from a fold's training trials."""

    @property
    def name(self) -> str:
        """Row name in tables (``impedance``, ``ridge``, ``sim+ft-all``, ...)."""
        ...

    @property
    def learned(self) -> bool:
        """Whether it learns anything from the trials."""
        ...

    def fit(
        self, train: Sequence[Episode], val: Sequence[Episode], layout: FeatureLayout
    ) -> Predictor:
        """The predictor for a fold: ``train`` pieces to learn from, ``val`` blocks to select."""
        ...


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
        fit = fit_ridge(
            train,
            val or None,
            config=self.config,
            layout=layout,
            alphas=self.alphas,
            stride=self.stride,
            name=self.name,
        )
        return fit.predictor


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
        res = train_model(
            train,
            val,
            model_config=self.model_config,
            train_config=self.train_config,
            layout=layout,
        )
        return res.predictor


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
        res = finetune(self.base, train, val, train_config=self.train_config, freeze=self.freeze)
        return res.predictor


def _calibration_blocks(val: Sequence[Episode]) -> list[Episode]:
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
    the first validation block of each training trial (:func:`_calibration_blocks`).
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
        windows = make_windows(_calibration_blocks(val), layout, stride=self.stride)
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


@dataclass(frozen=True)
class RowScores:
    """One recipe's scores on one fold, in mm.

    Attributes:
        e_rms_mm: ``{H: e_RMS}`` over the test trials' windows pooled.
        e_max_mm: ``{H: e_MAX}`` over the same windows.
        val_e_rms_mm: ``{H: e_RMS}`` on the fold's validation blocks (pooled); what
            defaults are chosen on.
        fit_s: Wall time of the fit (s).
    """

    e_rms_mm: dict[int, float]
    e_max_mm: dict[int, float]
    val_e_rms_mm: dict[int, float]
    fit_s: float


@dataclass(frozen=True)
class FoldScores:
    """All rows on one fold."""

    fold: Fold
    rows: dict[str, RowScores]


def run_fold(
    fold: Fold,
    recipes: Sequence[Recipe],
    config: CVConfig,
    layout: FeatureLayout | None = None,
) -> FoldScores:
    """Fit every recipe on the fold's training trials and score it on validation and test.

    The training trials are cut into training pieces and validation blocks
    (``config.val_fraction`` in ``config.val_blocks`` blocks of each); every recipe learns
    from the pieces and selects (epochs, ridge weight, calibration) on the blocks. The
    validation score is taken on the second and later blocks of each trial, which no
    calibration fitted on.
    """
    layout = layout or FeatureLayout()
    pieces, blocks = split_validation(fold.train, config.val_fraction, layout, config.val_blocks)
    # Validation is scored on the blocks a calibration does not fit on (all with one block).
    calib = {b.meta.episode_id for b in _calibration_blocks(blocks)}
    scored = [b for b in blocks if b.meta.episode_id not in calib] or blocks
    rows: dict[str, RowScores] = {}
    for recipe in recipes:
        t0 = time.perf_counter()
        pred = recipe.fit(pieces, blocks, layout)
        fit_s = time.perf_counter() - t0
        test = evaluate(pred, list(fold.test), horizons=HORIZONS, stride=config.eval_stride)
        val = evaluate(pred, scored, horizons=HORIZONS, stride=config.eval_stride)
        rows[recipe.name] = RowScores(
            dict(test.pooled_e_rms_mm), dict(test.pooled_e_max_mm), dict(val.pooled_e_rms_mm), fit_s
        )
    return FoldScores(fold, rows)


def run_protocol(
    real: Sequence[Episode],
    recipes: Sequence[Recipe],
    config: CVConfig,
    *,
    kinds: Sequence[str] = FOLD_KINDS,
    progress: Callable[[int, int, Fold], None] | None = None,
) -> list[FoldScores]:
    """Every fold of ``kinds`` over the real trials, every recipe on each."""
    folds = make_folds(real, kinds)
    out = []
    for i, fold in enumerate(folds):
        if progress is not None:
            progress(i, len(folds), fold)
        out.append(run_fold(fold, recipes, config))
    return out


def summarize(results: Sequence[FoldScores]) -> dict[str, Any]:
    """Per fold kind and row: mean over folds of the pooled e_RMS / e_MAX, and gains.

    Returns:
        ``{kind: {"folds": n, "rows": {row: {"e_rms_mm": {H: ..}, "e_max_mm": {H: ..},
        "val_e_rms_mm": {H: ..}, "vs_impedance": {H: gain}, "vs_ridge": {H: gain}}}}}``;
        a gain is ``1 - row / reference`` of the mean e_RMS (positive: the row is better).
    """
    out: dict[str, Any] = {}
    for kind in FOLD_KINDS:
        mine = [r for r in results if r.fold.kind == kind]
        if not mine:
            continue
        names = list(mine[0].rows)
        rows: dict[str, Any] = {}
        for name in names:
            rows[name] = {
                key: {
                    h: float(np.mean([getattr(r.rows[name], key)[h] for r in mine]))
                    for h in HORIZONS
                }
                for key in ("e_rms_mm", "e_max_mm", "val_e_rms_mm")
            }
        for name in names:
            for ref, key in (("impedance", "vs_impedance"), ("ridge", "vs_ridge")):
                if ref in rows:
                    rows[name][key] = {
                        h: 1.0 - rows[name]["e_rms_mm"][h] / rows[ref]["e_rms_mm"][h]
                        for h in HORIZONS
                    }
        out[kind] = {"folds": len(mine), "rows": rows}
    return out


def choose_on_validation(
    results: Sequence[FoldScores],
    candidates: Sequence[str] | None = None,
    *,
    kinds: Sequence[str] = HEADLINE_KINDS,
    horizon: int = HORIZONS[-1],
) -> tuple[str, dict[str, float]]:
    """The row with the lowest mean validation e_RMS at ``horizon`` over folds of ``kinds``.

    Only validation blocks (cut from the folds' training trials) are read: the test trials
    of the figures never choose anything.

    Returns:
        ``(row, {row: mean validation e_RMS (mm)})``.
    """
    mine = [r for r in results if r.fold.kind in kinds]
    if not mine:
        raise ValueError(f"no fold of kinds {list(kinds)} to choose on")
    names = candidates or list(mine[0].rows)
    scores = {n: float(np.mean([r.rows[n].val_e_rms_mm[horizon] for r in mine])) for n in names}
    return min(scores, key=lambda n: scores[n]), scores


def fold_record(r: FoldScores) -> dict[str, Any]:
    """JSON-ready record of one fold."""
    return {
        "kind": r.fold.kind,
        "name": r.fold.name,
        "train": [e.meta.episode_id for e in r.fold.train],
        "test": [e.meta.episode_id for e in r.fold.test],
        "rows": {
            n: {
                "e_rms_mm": {str(h): v for h, v in s.e_rms_mm.items()},
                "e_max_mm": {str(h): v for h, v in s.e_max_mm.items()},
                "val_e_rms_mm": {str(h): v for h, v in s.val_e_rms_mm.items()},
                "fit_s": s.fit_s,
            }
            for n, s in r.rows.items()
        },
    }
