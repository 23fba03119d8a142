"""Training for the person's intention: where the data hold it, and an error where not."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from predict_synth import TINY, TINY_MODEL, TINY_TRAIN, linear_episode

from phri_intent.data.episode import EpisodeError, EpisodeMeta
from phri_intent.training.target import with_target
from phri_intent.training.transfer import finetune
from phri_intent.training.window import train_model

torch.set_num_threads(1)


def _person(seed: int, *, known: bool = True, k: float = 500.0):
    """A person pulling 5-15 mm ahead of a tip at constant velocity, stiffness ``k`` (eq. 12)."""
    rng = np.random.default_rng(seed)
    ep = linear_episode(tuple(rng.uniform(-0.1, 0.1, 2)), n=160, intention=True)
    lead = 0.005 * np.stack([np.sin(ep.t * 3 + seed), np.cos(ep.t * 2)], axis=1)
    x_ref_h = ep.x + lead + 0.01
    return replace(
        ep,
        u_h=k * (x_ref_h - ep.x),
        x_ref_h=x_ref_h if known else np.full_like(ep.x, np.nan),
        meta=EpisodeMeta(f"p{seed}", subject="p", path=None if known else f"/real/p{seed}.csv"),
    )


def test_with_target_sets_the_intention_base_with_the_fitted_stiffness() -> None:
    cfg = with_target(TINY_MODEL, "intention", [_person(0), _person(1)])
    assert (cfg.target, cfg.base) == ("intention", "intention")
    assert cfg.intention_stiffness == pytest.approx(500.0, rel=1e-9)
    assert with_target(TINY_MODEL, "path", [_person(0, known=False)]) == TINY_MODEL
    with pytest.raises(EpisodeError, match=r"--target intention.*'p2' \(/real/p2.csv\)"):
        with_target(TINY_MODEL, "intention", [_person(2, known=False)], what="--target intention")


def test_the_intention_model_learns_the_intention_not_the_path() -> None:
    tr, va = [_person(s) for s in range(3)], [_person(7)]
    cfg = with_target(TINY_MODEL, "intention", tr)
    train = replace(TINY_TRAIN, epochs=1)
    model = train_model(tr, va, model_config=cfg, train_config=train, layout=TINY).predictor
    assert model.provenance["target"] == "intention" and model.config.target == "intention"
    from phri_intent.data.windows import make_windows

    w = make_windows(va, TINY, stride=4)
    pred = model.predict(w.features)
    to_intent = np.sqrt(np.mean((pred - w.intent_future) ** 2))
    to_path = np.sqrt(np.mean((pred - w.target) ** 2))
    assert to_intent < 0.5 * to_path  # eq. 12 holds exactly here: the base is near-perfect
    with pytest.raises(EpisodeError, match="'p5'"):
        train_model(
            [_person(5, known=False)], [], model_config=cfg, train_config=train, layout=TINY
        )


def test_finetune_keeps_or_changes_the_target_and_refuses_unknown_intentions() -> None:
    tr = [_person(s) for s in range(2)]
    cfg = with_target(TINY_MODEL, "intention", tr)
    base = train_model(
        tr, [], model_config=cfg, train_config=replace(TINY_TRAIN, epochs=1), layout=TINY
    ).predictor
    new = [_person(10), _person(11)]
    kept = finetune(base, new, [], train_config=replace(TINY_TRAIN, epochs=1)).predictor
    assert kept.config.target == "intention"
    real = [_person(12, known=False), _person(13, known=False)]
    on_path = finetune(base, real, [], train_config=TINY_TRAIN, target="path").predictor
    assert on_path.config.target == "path" and on_path.provenance["base_target"] == "intention"
    assert on_path.config.base == "intention"  # the residual still sits on eq. 12 inverted
    with pytest.raises(EpisodeError, match=r"'p12' \(/real/p12.csv\) does not hold"):
        finetune(base, real, [], train_config=TINY_TRAIN)
