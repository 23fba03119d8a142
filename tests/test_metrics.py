import math

import numpy as np
import pytest

from phri_intent.metrics import (
    HORIZON_KEYS,
    HORIZONS,
    e_max,
    e_rms,
    f_rms,
    horizon_errors,
    mean_std,
    window_rms,
)


def _pair(errors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Prediction = target + errors, target arbitrary."""
    target = np.random.default_rng(0).normal(size=errors.shape)
    return target + errors, target


def test_window_rms_is_euclidean_rms_over_first_h_steps() -> None:
    # Window 0: per-step errors (3, 4) -> norm 5 at every step.
    # Window 1: error norms 1, 2, 3, 4 along x.
    err = np.zeros((2, 4, 2))
    err[0] = [3.0, 4.0]
    err[1, :, 0] = [1.0, 2.0, 3.0, 4.0]
    pred, target = _pair(err)
    np.testing.assert_allclose(window_rms(pred, target, 4), [5.0, math.sqrt(30 / 4)])
    np.testing.assert_allclose(window_rms(pred, target, 2), [5.0, math.sqrt(5 / 2)])
    np.testing.assert_allclose(window_rms(pred, target, 1), [5.0, 1.0])


def test_e_rms_is_mean_and_e_max_the_largest_window() -> None:
    err = np.zeros((3, 2, 2))
    err[0, :, 0] = 1.0
    err[1, :, 1] = 3.0
    err[2, :, 0] = 2.0
    pred, target = _pair(err)
    assert e_rms(pred, target, 2) == pytest.approx(2.0)
    assert e_max(pred, target, 2) == pytest.approx(3.0)
    assert horizon_errors(pred, target, (1, 2)) == {
        1: pytest.approx((2.0, 3.0)),
        2: pytest.approx((2.0, 3.0)),
    }


def test_bad_shapes_and_horizon_are_refused() -> None:
    a = np.zeros((2, 5, 2))
    with pytest.raises(ValueError, match="shape"):
        window_rms(a, np.zeros((2, 4, 2)), 2)
    with pytest.raises(ValueError, match="horizon"):
        window_rms(a, a, 6)
    with pytest.raises(ValueError, match="horizon"):
        window_rms(a, a, 0)
    with pytest.raises(ValueError, match="zero windows"):
        e_rms(np.zeros((0, 5, 2)), np.zeros((0, 5, 2)), 2)


def test_mean_std_across_trials() -> None:
    assert mean_std([1.0, 3.0]) == pytest.approx((2.0, math.sqrt(2.0)))
    assert mean_std([4.0]) == (4.0, 0.0)
    with pytest.raises(ValueError):
        mean_std([])


def test_f_rms_of_constant_and_piecewise_forces() -> None:
    f = np.tile([3.0, 4.0], (10, 1))
    assert f_rms(f) == pytest.approx(5.0)
    assert f_rms(f, t=np.arange(10) * 0.008) == pytest.approx(5.0)
    # |f| = 0, 2, 2 at t = 0, 1, 3 s: the trapezoids give (0+4)/2*1 + (4+4)/2*2 = 10 over 3 s.
    g = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])
    assert f_rms(g, t=np.array([0.0, 1.0, 3.0])) == pytest.approx(math.sqrt(10 / 3))
    # Uniform sampling: sqrt(mean |f_k|^2) = sqrt(8 / 3).
    assert f_rms(g) == pytest.approx(math.sqrt(8 / 3))
    with pytest.raises(ValueError, match="increasing"):
        f_rms(g, t=np.array([0.0, 0.0, 1.0]))


def test_horizons_are_the_papers_and_record_keys_follow_them() -> None:
    assert HORIZONS == (5, 10, 20, 50)  # 0.04, 0.08, 0.16 and 0.4 s at 8 ms
    assert HORIZON_KEYS == ("5", "10", "20", "50")
