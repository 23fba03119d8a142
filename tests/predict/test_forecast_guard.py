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


def _shaking(g: ForecastGuard, forecast_of, force_gain: float, steps: int = 400) -> None:
    """A tip shaking at 2.5 Hz, 2 cm (constant velocity's error is far past ``runaway_m``),
    the person's force ``force_gain`` times its velocity (N s/m), ``forecast_of(t)`` (N, 2)."""
    w, amp = 2 * np.pi * 2.5, 0.02
    for i in range(steps):
        t = i * LAY.dt
        x = np.array([[amp * np.sin(w * t), 0.0]])
        xd = np.array([[amp * w * np.cos(w * t), 0.0]])
        g(forecast_of(t, x)[None], x, xd, force_gain * xd)


def _offset(t: float, x: np.ndarray) -> np.ndarray:
    """A forecast 2 cm to the side of the tip: never right, never where the person pulls."""
    return np.broadcast_to(x + np.array([0.0, 0.02]), (LAY.horizon, 2)).copy()


def _better(t: float, x: np.ndarray) -> np.ndarray:
    """40 % of the way from constant velocity's forecast to the tip's true future: its error
    is 0.6 times constant velocity's at every step, often past ``runaway_m`` too."""
    w, amp = 2 * np.pi * 2.5, 0.02
    tk = np.arange(1, LAY.horizon + 1) * LAY.dt
    exact = amp * np.sin(w * (t + tk))
    cv = x[0, 0] + amp * w * np.cos(w * t) * tk
    return np.stack([cv + 0.4 * (exact - cv), np.zeros_like(tk)], axis=1)


@pytest.mark.parametrize(
    ("forecast_of", "force_gain", "trips"),
    [
        # The robot shakes the person (they do no work): a wrong forecast is replaced.
        (_offset, 0.0, True),
        # The person drives the motion (positive work, about 2 W): the same forecast is kept
        # by the runaway test (the error test needs them to strain: 9 N, not reached here).
        (_offset, 20.0, False),
        # A forecast clearly better than constant velocity is never swapped for it.
        (_better, 0.0, False),
    ],
)
def test_the_runaway_test_needs_a_passive_person_and_a_forecast_no_better_than_cv(
    forecast_of, force_gain: float, trips: bool
) -> None:
    g = ForecastGuard(GuardConfig(), LAY)
    g.reset(1)
    _shaking(g, forecast_of, force_gain)
    assert g.stats["max_cv_error_m"] > 2 * GuardConfig().runaway_m  # the tip is not smooth
    assert (g.stats["trips"] > 0) is trips


def test_a_forecast_ahead_of_a_moving_tip_where_the_person_pulls_is_kept() -> None:
    """The intention moves on: its point lies ahead of constant velocity's along the pull,
    not of the tip's (here 26 mm ahead of the tip at 67 degrees from the pull, which the
    plain test misses at 60 degrees), while the person strains with 18 N."""
    g = ForecastGuard(GuardConfig(agree_cos=0.5), LAY)
    g.reset(1)
    v = 0.1  # m/s along y; the pull is along x
    n = LAY.horizon
    steps = np.arange(1, n + 1)[:, None] * LAY.dt
    for i in range(300):
        x = np.array([[0.0, v * i * LAY.dt]])
        xd = np.array([[0.0, v]])
        cv = x + xd * steps
        fc = cv + np.array([0.01, 0.0])  # 1 cm ahead of cv along the pull
        fc[:, 1] += 0.5 * v * steps[:, 0]  # and faster than the tip: far from where it goes
        g(fc[None], x, xd, np.array([[18.0, 0.0]]))
    assert g.stats["max_error_m"] > GuardConfig().error_on_m
    assert g.stats["trips"] == 0


def test_the_fallback_is_the_intention_estimate_or_constant_velocity() -> None:
    """A NaN forecast is replaced by x + u_h / K_h moved along xd (a steady force: no lead
    term), or by constant velocity where asked; a bad fallback name is refused."""
    x, xd, u = np.array([[0.1, 0.2]]), np.array([[0.05, 0.0]]), np.array([[7.5, -3.0]])
    t = np.arange(1, LAY.horizon + 1)[None, :, None] * LAY.dt
    nan = np.full((1, LAY.horizon, 2), np.nan)
    for fallback, want in (
        ("intention", x[:, None] + u[:, None] / 750.0 + xd[:, None] * t),
        ("constant-velocity", x[:, None] + xd[:, None] * t),
    ):
        g = ForecastGuard(GuardConfig(fallback=fallback), LAY)
        g.reset(1)
        for _ in range(5):  # the force's backward difference needs 4 samples
            out = g(nan, x, xd, u)
        np.testing.assert_allclose(out, want, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="fallback must be one of"):
        GuardConfig(fallback="hold")
