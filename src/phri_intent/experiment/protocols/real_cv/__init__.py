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

from phri_intent.experiment.protocols.real_cv.config import CVConfig
from phri_intent.experiment.protocols.real_cv.folds import (
    FOLD_KINDS,
    HEADLINE_KINDS,
    SHAPE_TOLERANCE_M,
    Fold,
    make_folds,
    path_shapes,
)
from phri_intent.experiment.protocols.real_cv.protocol import (
    FoldScores,
    RowScores,
    choose_on_validation,
    fold_record,
    protocol_record,
    run_fold,
    run_protocol,
    str_keys,
    summarize,
)
from phri_intent.experiment.protocols.real_cv.recipes import (
    BaselineRecipe,
    CalibratedRecipe,
    FinetuneRecipe,
    Recipe,
    RidgeRecipe,
    ScratchRecipe,
    default_recipes,
)

__all__ = [
    "FOLD_KINDS",
    "HEADLINE_KINDS",
    "SHAPE_TOLERANCE_M",
    "BaselineRecipe",
    "CVConfig",
    "CalibratedRecipe",
    "FinetuneRecipe",
    "Fold",
    "FoldScores",
    "Recipe",
    "RidgeRecipe",
    "RowScores",
    "ScratchRecipe",
    "choose_on_validation",
    "default_recipes",
    "fold_record",
    "make_folds",
    "path_shapes",
    "protocol_record",
    "run_fold",
    "run_protocol",
    "str_keys",
    "summarize",
]
