import numpy as np
import pytest
from predict_synth import TINY, linear_episode

from phri_intent.data.windows import make_windows
from phri_intent.predict.baselines import (
    BASELINES,
    ConstantVelocity,
    HoldPosition,
    NominalReference,
    intention_errors,
    make_baseline,
)


def test_constant_velocity_is_exact_on_constant_velocity_motion() -> None:
    w = make_windows([linear_episode((0.05, -0.02))], TINY)
    pred = ConstantVelocity(TINY).predict(w.features)
    np.testing.assert_allclose(pred, w.target, atol=1e-7)  # float32 features


def test_hold_error_grows_with_speed_times_time() -> None:
    v = np.array([0.05, -0.02])
    w = make_windows([linear_episode(tuple(v))], TINY)
    pred = HoldPosition(TINY).predict(w.features)
    j = np.arange(1, TINY.horizon + 1)
    expected = np.linalg.norm(v) * TINY.dt * j  # (N,) m
    # Features are float32: positions carry ~3e-8 m of rounding.
    err = np.linalg.norm(pred - w.target, axis=-1)
    np.testing.assert_allclose(err, np.tile(expected, (len(w), 1)), atol=1e-7)
    np.testing.assert_allclose(
        pred, np.repeat(w.target[:, :1] - v * TINY.dt, TINY.horizon, 1), atol=1e-7
    )


def test_nominal_follows_the_shifted_plan_with_and_without_ref_future() -> None:
    ep = linear_episode((0.03, 0.01))
    w = make_windows([ep], TINY)
    nom = NominalReference(TINY)
    # The plan moves exactly as the person does, so the shifted plan is the future.
    np.testing.assert_allclose(nom.predict(w.features, w.ref_future), w.target, atol=1e-6)
    np.testing.assert_allclose(nom.predict(w.features), w.target, atol=1e-6)
    # A plan that stays put predicts holding.
    still = np.repeat(w.features[:, -1:, TINY.group("x_ref_r")], TINY.horizon, axis=1)
    np.testing.assert_allclose(
        nom.predict(w.features, still), HoldPosition(TINY).predict(w.features), atol=1e-12
    )
    with pytest.raises(ValueError, match="ref_future"):
        nom.predict(w.features, w.ref_future[:, :3])


def test_make_baseline_names() -> None:
    assert [make_baseline(n, TINY).name for n in BASELINES] == list(BASELINES)
    with pytest.raises(ValueError, match="unknown baseline 'kalman'"):
        make_baseline("kalman", TINY)


def test_bad_feature_shape_is_refused() -> None:
    with pytest.raises(ValueError, match=r"\(B, 16, 8\)"):
        ConstantVelocity(TINY).predict(np.zeros((3, 15, 8)))


def test_intention_errors_against_ground_truth() -> None:
    w = make_windows([linear_episode((0.05, 0.0), intention=True)], TINY)
    scores = intention_errors(ConstantVelocity(TINY), w, horizons=(1, 8))
    assert scores[8][0] == pytest.approx(0.0, abs=1e-7)
    hold = intention_errors(HoldPosition(TINY), w, horizons=(1,))
    assert hold[1] == pytest.approx((0.05 * TINY.dt, 0.05 * TINY.dt), abs=1e-7)
    real = make_windows([linear_episode()], TINY)
    with pytest.raises(ValueError, match="no ground-truth intention"):
        intention_errors(ConstantVelocity(TINY), real)
