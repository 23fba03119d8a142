"""Sim-to-real settings: validated per concern, and the record's flat keys unchanged."""

from __future__ import annotations

import pytest

from phri_intent.experiment.protocols.sim_to_real import (
    FLAT_KEYS,
    FoldConfig,
    PretrainConfig,
    SimDataConfig,
    SimToRealConfig,
    TwinConfig,
)
from phri_intent.sim.robots import SimRobot

#: The record's config keys before the config was split by concern, in their order.
RECORD_KEYS = [
    "trajectories", "subjects", "scales", "intermittent_fraction", "intermittency",
    "burst_s", "wide_fraction", "wide_obstacle", "pace_fraction", "pace",
    "round_trip_fraction", "sensor_lowpass_hz", "motor_noise_hz_scale", "sensor_rate_hz",
    "episodes",
    "sim_val_fraction", "preset", "pretrain_epochs", "pretrain_stride",
    "pretrain_val_stride", "pretrain_lr_decay_fraction", "finetune_epochs",
    "finetune_lr", "finetune_all_lr", "scratch_epochs", "real_stride", "val_fraction",
    "val_blocks", "eval_stride", "memory_k", "memory_tau", "memory_radii", "memory_stride",
    "twins", "twin_lead_s", "twin_force_ratio", "twin_epochs", "twin_lr", "seed", "robots",
]  # fmt: skip


def test_config_rejects_bad_values_naming_them() -> None:
    with pytest.raises(ValueError, match="eval"):
        SimDataConfig(trajectories=("eval",))
    with pytest.raises(ValueError, match="val_fraction"):
        FoldConfig(val_fraction=0.7)
    with pytest.raises(ValueError, match="nobody"):
        SimDataConfig(subjects=("nobody",))
    with pytest.raises(ValueError, match="controller"):
        SimRobot("x", controller="imp")
    with pytest.raises(ValueError, match="duplicate"):
        SimDataConfig(robots=(SimRobot("x"), SimRobot("x")))
    with pytest.raises(ValueError, match="wide_fraction"):
        SimDataConfig(wide_fraction=1.5)
    with pytest.raises(ValueError, match="wide_obstacle"):
        SimDataConfig(wide_obstacle=(0.3, 0.1))
    with pytest.raises(
        ValueError, match=r"PretrainConfig.val_fraction must be in \(0, 0.5\), got 0.5"
    ):
        PretrainConfig(val_fraction=0.5)
    with pytest.raises(ValueError, match=r"PretrainConfig.lr_decay_fraction must be in \(0, 1\]"):
        PretrainConfig(lr_decay_fraction=0.0)
    with pytest.raises(ValueError, match="SimToRealConfig.twins must be a TwinConfig"):
        SimToRealConfig(twins=3)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="SimToRealConfig.seed"):
        SimToRealConfig(seed=-1)


def test_pretrain_decay_keeps_its_share_of_the_epochs() -> None:
    # 0.75 of 40 epochs is the quick preset's 30 decay epochs; of 30 epochs, 22.
    assert PretrainConfig(epochs=40).lr_decay_epochs == 30
    assert PretrainConfig().lr_decay_epochs == 22
    assert PretrainConfig(epochs=1, lr_decay_fraction=0.1).lr_decay_epochs == 1


def test_record_keeps_its_flat_keys_and_round_trips() -> None:
    cfg = SimToRealConfig(
        sim=SimDataConfig(subjects=("base",), robots=(SimRobot("p"),)),
        twins=TwinConfig(count=3, lr=2e-3),
        seed=4,
    )
    d = cfg.to_dict()
    assert list(d) == RECORD_KEYS == [k for k, _, _ in FLAT_KEYS]
    assert d["twins"] == 3 and d["twin_lr"] == 2e-3 and d["seed"] == 4
    assert d["robots"] == [vars(SimRobot("p"))]
    assert SimToRealConfig.from_dict(d) == cfg
    assert SimToRealConfig.from_dict({"twin_epochs": 2}).twins.epochs == 2
    with pytest.raises(ValueError, match="unknown keys"):
        SimToRealConfig.from_dict({"twin_count": 2})
