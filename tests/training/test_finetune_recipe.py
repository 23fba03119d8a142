"""The fine-tuning recipe's defaults and choices (FINETUNE, the validation, the config)."""

from __future__ import annotations

import pytest

from phri_intent.data.layout import FeatureLayout
from phri_intent.training.config import load_preset
from phri_intent.training.transfer import (
    FINETUNE,
    finetune_blocks,
    finetune_train_config,
    finetune_validation,
)


def test_finetune_validation_blocks_below_five_episodes() -> None:
    assert finetune_validation(4, "auto", None) == ("blocks", FINETUNE.val_fraction)
    assert finetune_validation(5, "auto", None) == ("episodes", 0.2)
    assert finetune_validation(1, "episodes", None) == ("episodes", 0.2)
    assert finetune_validation(9, "blocks", 0.3) == ("blocks", 0.3)
    assert finetune_validation(2, "auto", 0.4) == ("blocks", 0.4)
    with pytest.raises(ValueError, match="validation must be"):
        finetune_validation(2, "folds", None)


def test_finetune_train_config_fills_only_what_is_not_given() -> None:
    _, base = load_preset("quick")
    cfg, freeze = finetune_train_config(base, freeze=None, epochs=None, lr=None, stride=None)
    assert freeze == FINETUNE.freeze and cfg.lr == FINETUNE.lr(FINETUNE.freeze)
    assert (cfg.epochs, cfg.stride, cfg.val_stride) == (FINETUNE.epochs, *(FINETUNE.stride,) * 2)
    cfg, freeze = finetune_train_config(base, freeze="lstm", epochs=3, lr=None, stride=5)
    assert freeze == "lstm" and cfg.lr == FINETUNE.lr_lstm
    assert (cfg.epochs, cfg.stride, cfg.val_stride) == (3, 5, 5)
    cfg, _ = finetune_train_config(base, freeze="none", epochs=None, lr=1e-5, stride=None)
    assert cfg.lr == 1e-5 and cfg.seed == base.seed and cfg.batch_size == base.batch_size


def test_memory_auto_radius_has_nothing_to_cross_fit_on_one_episode() -> None:
    assert finetune_blocks([object()], FeatureLayout()) is None  # type: ignore[list-item]
