"""The rows of the comparison: how each learned row is trained, and the task memory.

A learned row is a :class:`Recipe` (a named object: where it starts, what stays frozen,
what it trains on, its schedule); :func:`recipes` gives the four of a config in the order
they are trained, :func:`fit_learned_rows` trains them. The ``+mem`` rows add a task memory
(:func:`fit_task_memory`, beyond the paper) to the fine-tuned model, to the real-only model
and to constant velocity, so that the memory is compared on equal terms.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

from phri_intent.data.episode import Episode
from phri_intent.experiment.protocols.sim_to_real.config import SimToRealConfig
from phri_intent.predict.memory import MemoryPredictor, cross_fit
from phri_intent.predict.window import LSTMPredictor
from phri_intent.training.config import TrainConfig
from phri_intent.training.transfer import finetune
from phri_intent.training.window import TrainResult, train_model

#: Rows of the comparison, in table order (the record's keys). ``+mem`` rows add a task
#: memory (:class:`~phri_intent.predict.memory.TaskMemory`) fitted on the same trials.
ROWS: tuple[str, ...] = (
    "sim+ft-fc",
    "sim+ft-all",
    "sim+twin",
    "real-only",
    "sim-only",
    "constant-velocity",
    "constant-acceleration",
    "impedance",
    "sim+ft-fc+mem",
    "real-only+mem",
    "constant-velocity+mem",
)

#: The rows a task memory is added to (each gets a ``+mem`` row).
MEMORY_ROWS: tuple[str, ...] = ("sim+ft-fc", "real-only", "constant-velocity")

#: The physical baselines scored beside the learned rows (no learned parameter).
BASELINE_ROWS: tuple[str, ...] = ("constant-velocity", "constant-acceleration", "impedance")


@dataclass(frozen=True)
class Recipe:
    """How one learned row is trained on a fold's training trials.

    Attributes:
        row: The row's key in the record (:data:`ROWS`).
        start: ``pretrained`` (fine-tune the sim-pretrained model, keeping its normaliser)
            or ``scratch`` (its architecture, new weights, normaliser fitted on the data).
        epochs: Training epochs.
        lr: Learning rate (None: the preset's).
        freeze: What stays frozen when fine-tuning (``lstm``: the paper's transfer, FC head
            only; ``none``: every layer).
        with_twins: Train on the trials plus their simulated twins, keeping the last epoch
            (the twins run the validation blocks' paths, so those cannot pick it).
    """

    row: str
    start: Literal["pretrained", "scratch"]
    epochs: int
    lr: float | None = None
    freeze: Literal["lstm", "none"] = "none"
    with_twins: bool = False


def recipes(config: SimToRealConfig) -> tuple[Recipe, ...]:
    """The learned rows of ``config``, in the order they are trained."""
    ft, tw = config.schedule, config.twins
    return (
        Recipe("sim+ft-fc", "pretrained", ft.epochs, ft.fc_lr, freeze="lstm"),
        Recipe("sim+ft-all", "pretrained", ft.epochs, ft.all_lr),
        Recipe("sim+twin", "pretrained", tw.epochs, tw.lr, with_twins=True),
        Recipe("real-only", "scratch", ft.scratch_epochs),
    )


def fit_recipe(
    recipe: Recipe,
    base: LSTMPredictor,
    train: Sequence[Episode],
    val: Sequence[Episode],
    train_config: TrainConfig,
    twins: Sequence[Episode] = (),
) -> TrainResult:
    """Train one row.

    Args:
        recipe: The row.
        base: The sim-pretrained model (not modified; a ``scratch`` row takes its
            architecture and layout).
        train: Episodes to train on.
        val: Episodes that pick the epoch (ignored with twins: the last epoch is kept).
        train_config: Training settings on real trials (window stride, seed); the recipe's
            epochs and learning rate replace the given ones.
        twins: Simulated twins of ``train`` (read by a ``with_twins`` recipe only).
    """
    cfg = replace(train_config, epochs=recipe.epochs)
    if recipe.lr is not None:
        cfg = replace(cfg, lr=recipe.lr)
    if recipe.start == "scratch":
        return train_model(
            train,
            val,
            model_config=base.config,  # the same architecture as the pre-trained model
            train_config=cfg,
            layout=base.layout,
        )
    if recipe.with_twins:
        return finetune(base, [*train, *twins], [], train_config=cfg, freeze=recipe.freeze)
    return finetune(base, train, val, train_config=cfg, freeze=recipe.freeze)


def fit_learned_rows(
    base: LSTMPredictor,
    train: Sequence[Episode],
    val: Sequence[Episode],
    config: SimToRealConfig,
    twins: Sequence[Episode] = (),
) -> tuple[dict[str, LSTMPredictor], dict[str, int], dict[str, float]]:
    """Train every learned row of :func:`recipes` (the twin row only with twins).

    Args:
        base: The sim-pretrained model (not modified).
        train: Episodes to train on.
        val: Episodes that pick the epoch (may be empty: the last epoch is kept).
        config: Settings (epochs, learning rates, window stride).
        twins: Simulated twins of the training trials
            (:func:`~phri_intent.experiment.protocols.sim_to_real.twins.simulate_twins`); with any,
            the ``sim+twin`` row is fine-tuned (every layer) on ``train`` plus them.

    Returns:
        ``(models, best_epoch, wall_s)``, each keyed ``sim+ft-fc``, ``sim+ft-all``,
        ``real-only`` and, with twins, ``sim+twin``.
    """
    _, train_config = config.configs()
    stride = config.folds.stride
    real_cfg = replace(train_config, stride=stride, val_stride=stride)
    models: dict[str, LSTMPredictor] = {}
    best: dict[str, int] = {}
    wall: dict[str, float] = {}
    for recipe in recipes(config):
        if recipe.with_twins and not twins:
            continue
        t0 = time.perf_counter()
        res = fit_recipe(recipe, base, train, val, real_cfg, twins)
        models[recipe.row], best[recipe.row] = res.predictor, res.best_epoch
        wall[recipe.row] = time.perf_counter() - t0
    return models, best, wall


def fit_task_memory(
    model: Any,
    train_trials: Sequence[Episode],
    val_blocks: Sequence[Episode],
    config: SimToRealConfig,
) -> tuple[MemoryPredictor, float, float]:
    """A task memory of ``model`` over the whole training trials, radius cross-fitted.

    The radius is chosen among ``config.memory.radii`` by
    :func:`phri_intent.predict.memory.cross_fit`.

    Returns:
        ``(model + memory, radius (m), cross-fitted validation e_RMS at H50 (mm))``.
    """
    mc = config.memory
    memory, score = cross_fit(
        model,
        train_trials,
        val_blocks,
        radii=mc.radii,
        k=mc.k,
        tau=mc.tau,
        stride=mc.stride,
        val_stride=config.folds.stride,
    )
    return MemoryPredictor(model, memory), memory.radius, score
