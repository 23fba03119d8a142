"""The MPC rows of the controller comparison: their measures, and trials paired with the CGT's."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from phri_intent.control import ArbitrationConfig
from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.paper.collect import collect
from phri_intent.experiment.paper.mpc_comparison import (
    COMPARISON_MPC,
    _violations,
    alpha_summary,
    intent_rms_mm,
    max_force_step_n,
    simulate_mpc,
)
from phri_intent.predict.baselines import ConstantVelocity


def _episode(x: np.ndarray, x_ref_h: np.ndarray, u_r: np.ndarray) -> Episode:
    n = len(x)
    z = np.zeros((n, 2))
    return Episode(np.arange(n) * 0.008, x, z, z, u_r, z, x_ref_h, EpisodeMeta("e"))


def test_intention_distance_and_force_step_on_known_paths() -> None:
    x = np.zeros((5, 2))
    intent = np.tile([0.003, 0.004], (5, 1))  # 5 mm away all along
    u_r = np.zeros((5, 2))
    u_r[3] = [3.0, 4.0]  # one step of 5 N up, then 5 N down
    ep = _episode(x, intent, u_r)
    assert intent_rms_mm(ep) == pytest.approx(5.0)
    assert max_force_step_n([ep, _episode(x, intent, np.zeros((5, 2)))]) == pytest.approx(5.0)
    assert max_force_step_n([]) == 0.0
    with pytest.raises(ValueError, match="no intention"):
        intent_rms_mm(_episode(x, np.full((5, 2), np.nan), u_r))


def test_alpha_summary_shares_at_the_policys_bounds() -> None:
    arb = ArbitrationConfig(policy="confidence")
    a = np.array([arb.alpha_max] * 6 + [arb.alpha_min] * 2 + [0.8] * 2)
    s = alpha_summary(a, arb)
    assert s["share_at_max"] == pytest.approx(0.6) and s["share_at_min"] == pytest.approx(0.2)
    assert s["min"] == arb.alpha_min and s["max"] == arb.alpha_max
    assert "share_at_max" not in alpha_summary(a, None)


def test_violations_count_steps_beyond_the_configured_limits() -> None:
    u_r = np.zeros((6, 2))
    u_r[[1, 4], 0] = 9.0  # two steps over an 8 N bound
    ep = _episode(np.zeros((6, 2)), np.zeros((6, 2)), u_r)
    assert _violations([ep], COMPARISON_MPC) == 0  # the comparison's MPC has no limits
    limited = replace(COMPARISON_MPC, force_limit=(8.0, 8.0))
    assert _violations([ep, ep], limited) == 4


def test_mpc_trials_are_the_cgt_trials_seeds() -> None:
    # The MPC runs the same tasks and people as collect gives the CGT (paired trials).
    layout = FeatureLayout()
    cv = ConstantVelocity(layout)
    mpc_eps, totals = simulate_mpc(
        cv, subject="base", trajectories=["linear"], trials=2, seed=4, arbitration=None
    )
    cgt = collect(
        trajectories=["linear"],
        subject="base",
        controller="cgt",
        n_train=2,
        n_val=0,
        n_test=0,
        seed=4,
        predictor=cv,
    ).train
    assert len(mpc_eps) == len(cgt) == 2
    for m, c in zip(mpc_eps, cgt, strict=True):
        n = min(len(m), len(c))
        np.testing.assert_array_equal(m.x_ref_r[:n], c.x_ref_r[:n])  # the same task
        np.testing.assert_array_equal(m.x_ref_h[:n], c.x_ref_h[:n])  # the same person
        assert not np.allclose(m.u_r[:n], c.u_r[:n])  # by another controller
    assert np.all(np.isfinite(np.concatenate([e.u_r for e in mpc_eps])))
    assert "alpha" not in totals  # no online alpha ran
