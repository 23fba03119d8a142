"""The forecast-value protocol: names, configs, one small grid and its summaries."""

from __future__ import annotations

import numpy as np
import pytest

from phri_intent.experiment.paper.forecast_value import (
    ForecastError,
    ForecastValueConfig,
    controller_config,
    make_forecast,
    run_forecast_value,
)
from phri_intent.experiment.paper.forecast_value_stats import gap_closed, guard_cost, summarize
from phri_intent.predict.baselines import HumanTargetEstimate
from phri_intent.predict.intention import IntentionBaseline
from phri_intent.sim.loop import IntentionOracle


def test_forecast_names_resolve_and_unknown_ones_are_named(tmp_path) -> None:
    assert make_forecast("none") is None
    assert isinstance(make_forecast("oracle"), IntentionOracle)
    assert isinstance(make_forecast("human-target"), HumanTargetEstimate)
    ib = make_forecast("intention-baseline")
    assert isinstance(ib, IntentionBaseline) and ib.name == "intention-baseline"
    with pytest.raises(ForecastError, match="unknown forecast 'lstm'.*checkpoint"):
        make_forecast("lstm")
    with pytest.raises(ForecastError, match="unknown forecast"):
        make_forecast(str(tmp_path / "missing.pt"))


@pytest.mark.parametrize("alpha", [0.0, 1.0, 1.5, -0.2, True])
def test_alpha_outside_the_open_interval_is_refused(alpha: float) -> None:
    with pytest.raises(ValueError, match=r"open interval \(0, 1\)"):
        controller_config("mpc", alpha)


def test_config_refuses_unknown_subjects_and_too_few_trials() -> None:
    with pytest.raises(ValueError, match="unknown subject 'nobody'"):
        ForecastValueConfig(subjects=("nobody",))
    with pytest.raises(ValueError, match="trials must be an integer >= 2"):
        ForecastValueConfig(trials=1)


def test_human_target_holds_x_plus_k_f() -> None:
    p = make_forecast("human-target")
    assert p is not None
    feats = np.zeros((1, p.layout.window, p.layout.n_features))
    feats[0, -1, 0:2] = [0.1, 0.2]  # x
    feats[0, -1, 4:6] = [10.0, -20.0]  # u_h
    out = p.predict(feats)
    np.testing.assert_allclose(out[0], np.broadcast_to([0.101, 0.198], (p.layout.horizon, 2)))


def test_a_small_grid_pairs_trials_and_the_oracle_helps() -> None:
    cfg = ForecastValueConfig(
        trajectories=("linear",), trials=2, alphas=(0.95,), controllers=("mpc",)
    )
    rec = run_forecast_value(cfg, forecasts=("constant-velocity", "oracle"))
    cells = rec["cells"]
    assert len(cells) == 4  # two forecasts, guard off and on
    for c in cells:
        assert set(c) >= {"controller", "alpha", "forecast", "subject", "f_rms_n", "divergent"}
        assert len(c["f_rms_n"]) == len(c["intent_rms_mm"]) == 2
        assert c["divergent"] == 0
    cv = [c for c in cells if c["forecast"] == "constant-velocity"]
    assert cv[0]["f_rms_n"] == cv[1]["f_rms_n"]  # the guard leaves constant velocity alone
    gap = gap_closed(cells, "mpc", 0.95, "oracle", ["cautious"])
    assert gap == pytest.approx(1.0)
    oracle = [c for c in cells if c["forecast"] == "oracle" and not c["guard"]][0]
    assert np.mean(oracle["f_rms_n"]) < np.mean(cv[0]["f_rms_n"])
    s = summarize(cells)
    assert s["divergent_with_guard"] == 0
    assert {r["forecast"] for r in guard_cost(cells)} == {"constant-velocity", "oracle"}
    t = [r for r in s["tests"] if r["forecast"] == "oracle" and not r["guard"]][0]
    assert t["vs_constant-velocity"]["diff_n"] < 0


def test_the_intention_claim_reads_the_baseline_where_no_model_was_learned() -> None:
    from phri_intent.experiment.paper.forecast_value_claims import forecast_value_claims

    cfg = ForecastValueConfig(
        trajectories=("linear",), trials=2, alphas=(0.8,), controllers=("cgt",)
    )
    rec = run_forecast_value(
        cfg, forecasts=("constant-velocity", "impedance", "intention-baseline", "oracle")
    )
    claims = {
        c["id"]: c for c in forecast_value_claims({**rec, "summary": summarize(rec["cells"])})
    }
    ev = claims["intention_forecast_closes_gap"]["evidence"]
    assert ev.startswith("forecast 'intention-baseline'") and "cgt 0.8: closes" in ev
