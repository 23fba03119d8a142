"""Upper bounds of the training sizes, stated in the refusal (issue 22)."""

from __future__ import annotations

from pathlib import Path

import pytest

from phri_intent.training.config import MAX_EPOCHS, MAX_STRIDE, TrainConfig, load_preset


@pytest.mark.parametrize(
    ("field", "value", "limit"),
    [("epochs", MAX_EPOCHS + 1, "10,000"), ("stride", MAX_STRIDE + 1, "1,000"),
     ("batch_size", 10**6, "65,536"), ("epochs", 0, "10,000")],
)  # fmt: skip
def test_train_config_refuses_sizes_beyond_the_limit(field: str, value: int, limit: str) -> None:
    with pytest.raises(ValueError, match=f"train.{field} must be an integer from .* to {limit}"):
        TrainConfig(**{field: value})
    assert getattr(TrainConfig(**{field: 1}), field) == 1


def test_a_preset_file_with_a_huge_model_names_file_and_key(tmp_path: Path) -> None:
    p = tmp_path / "big.toml"
    p.write_text("[model]\nhidden = 100000\n")
    with pytest.raises(ValueError, match=r"big.toml \[model\]: hidden must be at most 4,096"):
        load_preset(p)
    p.write_text("[model]\nfc = [64, 100000]\n")
    with pytest.raises(ValueError, match="fc must hold"):
        load_preset(p)
    p.write_text("[train]\nepochs = 1000000\n")
    with pytest.raises(ValueError, match=r"big.toml \[train\]: train.epochs .* 10,000"):
        load_preset(p)
