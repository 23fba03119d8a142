"""Simulated twins of a real trial."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from phri_intent.data.episode import EpisodeMeta
from phri_intent.experiment.protocols.sim_to_real import SimToRealConfig, TwinConfig, simulate_twins
from phri_intent.sim.batch import simulate
from phri_intent.sim.config import SimConfig


def test_twins_run_the_trials_reference_at_about_its_force_and_are_reproducible() -> None:
    cfg = SimToRealConfig(twins=TwinConfig(count=3))
    # A "recording" by an arm the twins' arms are like (the synthetic trials' are no arm's).
    rec = simulate(SimConfig(trajectory="linear", subject="base", controller="mg", seed=1))[0]
    trial = replace(rec, meta=EpisodeMeta("p/7", subject="p", trajectory="linear", source="csv"))
    twins = simulate_twins(trial, cfg)
    assert [e.meta.episode_id for e in twins] == [f"p/7/twin-{k:03d}" for k in range(3)]
    force = np.mean(np.linalg.norm(trial.u_h, axis=1))
    for ep in twins:
        n = min(len(ep), len(trial))
        np.testing.assert_allclose(ep.x_ref_r[:n], trial.x_ref_r[:n], atol=1e-3)
        ratio = np.mean(np.linalg.norm(ep.u_h, axis=1)) / force
        assert 1 / cfg.twins.force_ratio <= ratio <= cfg.twins.force_ratio
    again = simulate_twins(trial, cfg)  # a trial has the same twins in every fold
    for a, b in zip(twins, again, strict=True):
        np.testing.assert_array_equal(a.x, b.x)
    strong = replace(trial, u_h=1e4 * trial.u_h)  # no arm pushes that hard
    with pytest.raises(ValueError, match=r"no simulated twin of trial 'p/7'"):
        simulate_twins(strong, replace(cfg, twins=TwinConfig(count=1)))
    with pytest.raises(ValueError, match="TwinConfig.force_ratio"):
        TwinConfig(force_ratio=1.0)
    with pytest.raises(ValueError, match="TwinConfig.lead_s"):
        TwinConfig(lead_s=(0.2, 0.1))
    with pytest.raises(ValueError, match="TwinConfig.count must be an integer"):
        TwinConfig(count=0)
