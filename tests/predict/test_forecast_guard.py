"""The forecast guard: its config, its counters, and the runaway it is for."""

from __future__ import annotations

import numpy as np
import pytest

from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.paper.forecast_value import controller_config
from phri_intent.metrics import f_rms
from phri_intent.predict.baselines import make_baseline
from phri_intent.predict.guard import ForecastGuard, GuardConfig
from phri_intent.sim import SimConfig, simulate

LAY = FeatureLayout()


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("error_on_m", 0.0, "error_on_m must be a finite number > 0"),
        ("error_ratio", 0.5, "error_ratio must be a finite number >= 1"),
        ("hold_s", float("nan"), "hold_s"),
        ("check_index", 1.5, "check_index must be an integer"),
        ("error_off_m", 0.5, "must not exceed error_on_m"),
    ],
)
def test_bad_config_is_refused(field: str, value: float, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        GuardConfig(**{field: value})


def test_check_index_must_lie_in_the_forecast() -> None:
    with pytest.raises(ValueError, match="outside the forecast of 50 points"):
        ForecastGuard(GuardConfig(check_index=50), LAY)


def test_constant_velocity_passes_unchanged_and_nan_falls_back() -> None:
    g = ForecastGuard(GuardConfig(), LAY)
    g.reset(2)
    x, xd, u = np.zeros((2, 2)), np.array([[0.1, 0.0], [0.0, -0.2]]), np.zeros((2, 2))
    t = np.arange(1, LAY.horizon + 1)[None, :, None] * LAY.dt
    cv = x[:, None] + xd[:, None] * t
    bad = cv.copy()
    bad[1, 3, 0] = np.nan
    out = g(bad, x, xd, u)
    np.testing.assert_array_equal(out[0], cv[0])  # the good episode is left alone
    np.testing.assert_allclose(out[1], cv[1])  # the NaN one gets constant velocity
    assert np.all(np.isfinite(out))
    assert g.stats["nan"] == 1 and g.stats["trips"] == 1 and g.stats["fallback_steps"] == 1


def test_guard_catches_the_rollouts_divergence_at_alpha_099() -> None:
    cfg = SimConfig(
        trajectory="linear",
        subject="cautious",
        controller="mpc",
        episodes=2,
        seed=90_000,
        controller_config=controller_config("mpc", 0.99),
    )
    rollout = make_baseline("impedance", LAY)
    guard = ForecastGuard(GuardConfig(), LAY)
    off = simulate(cfg, rollout)
    on = simulate(cfg, rollout, guard=guard)
    dev = [float(np.max(np.linalg.norm(e.x - e.x_ref_h, axis=1))) for e in off]
    dev_on = [float(np.max(np.linalg.norm(e.x - e.x_ref_h, axis=1))) for e in on]
    assert min(dev) > 0.04  # unguarded, the loop runs away (this setting: 7-11 cm)
    assert max(dev_on) < 0.03  # guarded, it does not
    f_off = np.mean([f_rms(e.u_h, e.t) for e in off])
    f_on = np.mean([f_rms(e.u_h, e.t) for e in on])
    assert f_on < 0.3 * f_off
    assert guard.stats["trips"] >= 2 and guard.stats["episodes_tripped"] == 2
    assert all(np.all(np.isfinite(e.u_r)) for e in on)
    again = simulate(cfg, rollout, guard=ForecastGuard(GuardConfig(), LAY))
    for a, b in zip(on, again, strict=True):  # no hidden state survives a fresh guard
        np.testing.assert_array_equal(a.x, b.x)


def _steady(g: ForecastGuard, lead: np.ndarray, u_h: np.ndarray, v: float, steps: int) -> None:
    """Feed ``steps`` steps of a tip moving at ``v`` m/s along x with a forecast ``lead`` ahead."""
    n = LAY.horizon
    for i in range(steps):
        x = np.array([[v * i * LAY.dt, 0.0]])
        xd = np.array([[v, 0.0]])
        fc = np.broadcast_to(x + lead, (1, n, 2)).copy()
        g(fc, x, xd, u_h)


@pytest.mark.parametrize(
    ("lead", "v", "trips"),
    [
        # The intention 15 N / 750 N/m ahead of a tip at rest, where the person pulls: agreed.
        ([0.02, 0.0], 0.0, False),
        # The same lead against the person's pull: the error test replaces it.
        ([-0.02, 0.0], 0.0, True),
        # The authors' held target x + K F (1.5 mm for 15 N) while the tip moves 0.1 m/s:
        # along the pull but ten times too close for any arm: replaced.
        ([0.0015, 0.0], 0.1, True),
    ],
)
def test_a_forecast_the_person_pulls_towards_is_not_replaced(
    lead: list[float], v: float, trips: bool
) -> None:
    g = ForecastGuard(GuardConfig(), LAY)
    g.reset(1)
    _steady(g, np.array([lead]), np.array([[15.0, 0.0]]), v, 200)
    assert (g.stats["trips"] > 0) is trips


def test_agreement_bounds_are_checked() -> None:
    with pytest.raises(ValueError, match="agree_cos must be a number in"):
        GuardConfig(agree_cos=1.0)
    with pytest.raises(ValueError, match="agree_stiffness must be a finite number > 0"):
        GuardConfig(agree_stiffness=0.0)
