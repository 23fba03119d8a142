"""The alpha robustness protocol: a biased forecast, and fixed alphas beside the policy."""

from __future__ import annotations

import numpy as np
import pytest

from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.protocols.alpha_robustness import BiasedForecast, run_alpha_robustness
from phri_intent.predict.baselines import make_baseline


def test_biased_forecast_moves_every_point() -> None:
    base = make_baseline("constant-velocity", FeatureLayout(window=10, horizon=5))
    biased = BiasedForecast(base, 0.02)
    feats = np.random.default_rng(0).normal(size=(3, 10, 8)).astype(np.float32)
    np.testing.assert_allclose(biased.predict(feats) - base.predict(feats), 0.02)
    assert biased.layout == base.layout and "bias20mm" in biased.name
    with pytest.raises(ValueError, match="finite"):
        BiasedForecast(base, float("nan"))


@pytest.mark.slow
def test_protocol_pairs_fixed_alphas_and_the_policy() -> None:
    pred = make_baseline("constant-velocity", FeatureLayout())
    rec = run_alpha_robustness(
        pred, trajectories=("linear",), trials=1, biases_m=(0.0, 0.02), alphas=(0.8, 0.95)
    )
    assert set(rec["rows"]) == {"0", "20"}
    for level in rec["rows"].values():
        assert set(level) == {"fixed 0.8", "fixed 0.95", "policy"}
        assert all(len(r["f_rms_n"]) == 1 for r in level.values())
        pol = level["policy"]
        assert 0.6 - 1e-9 <= pol["alpha"]["min"] <= pol["alpha"]["max"] <= 0.95 + 1e-9
        assert pol["max_alpha_force_step_n"] <= 1.0 + 1e-9  # the documented bound
    # A wrong forecast costs force at a high fixed alpha.
    rows = rec["rows"]
    assert np.mean(rows["20"]["fixed 0.95"]["f_rms_n"]) > np.mean(
        rows["0"]["fixed 0.95"]["f_rms_n"]
    )
    assert isinstance(rec["summary"]["policy_never_worse"], bool)
    regret = rec["summary"]["worst_regret"]
    assert set(regret) == {"fixed 0.8", "fixed 0.95", "policy"} and min(regret.values()) >= 0
    assert rec["summary"]["smallest_worst_regret"] == min(regret, key=regret.__getitem__)
