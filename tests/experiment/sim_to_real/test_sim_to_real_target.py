"""``sim-base --target intention``: the base model pre-trained on the simulated intention."""

from __future__ import annotations

import pytest

from phri_intent.experiment.protocols.sim_to_real import (
    PretrainConfig,
    SimDataConfig,
    SimToRealConfig,
    pretrain,
    simulate_base,
)
from phri_intent.sim.robots import SimRobot

torch = pytest.importorskip("torch")


def test_pretrain_for_the_intention_records_it_and_fits_k_h() -> None:
    torch.set_num_threads(1)
    cfg = SimToRealConfig(
        sim=SimDataConfig(
            trajectories=("linear",), subjects=("base", "firm"), robots=(SimRobot("p"),), episodes=2
        ),
        pretrain=PretrainConfig(epochs=1, stride=48, val_fraction=0.4),
    )
    episodes = simulate_base(cfg)
    model = pretrain(episodes, cfg, target="intention").predictor
    assert model.name == "sim-intention"
    assert (model.config.target, model.config.base) == ("intention", "intention")
    # the median of the two people's own fits lies between their stiffnesses (800, 1400 N/m)
    assert 600.0 < model.config.intention_stiffness < 1500.0
    assert model.provenance["target"] == "intention"
    path = pretrain(episodes, cfg).predictor  # the default is unchanged
    assert path.name == "sim" and path.config.target == "path" and path.config.base == "impedance"
