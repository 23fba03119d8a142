import math

import numpy as np
import pytest
from predict_synth import TINY, linear_episode, wavy_episode

from phri_intent.predict.baselines import ConstantVelocity, HoldPosition
from phri_intent.predict.evaluate import evaluate, predict_episodes


def _hold_rms(speed: float, h: int) -> float:
    """RMS over j = 1..H of speed * j * dt, in mm."""
    return speed * TINY.dt * math.sqrt((h + 1) * (2 * h + 1) / 6) * 1000


def test_hold_on_two_constant_speed_trials_matches_hand_computation() -> None:
    eps = [linear_episode((0.03, 0.04), name="a"), linear_episode((0.0, 0.1), name="b")]
    r = evaluate(HoldPosition(TINY), eps, horizons=(1, 4, 8))
    d = r.to_json_dict()
    assert set(d) == {"predictor", "n_trials", "n_windows", "horizons"}
    assert d["predictor"] == "hold" and d["n_trials"] == 2
    per_ep = 60 - TINY.window - TINY.horizon + 1
    assert d["n_windows"] == 2 * per_ep
    assert list(d["horizons"]) == ["1", "4", "8"]
    for h in (1, 4, 8):
        a, b = _hold_rms(0.05, h), _hold_rms(0.1, h)
        v = d["horizons"][str(h)]
        assert set(v) == {"e_rms_mm", "e_rms_std_mm", "e_max_mm", "e_max_std_mm"}
        assert v["e_rms_mm"] == pytest.approx((a + b) / 2, rel=1e-4)
        assert v["e_rms_std_mm"] == pytest.approx(abs(a - b) / math.sqrt(2), rel=1e-3)
        assert v["e_max_mm"] == pytest.approx((a + b) / 2, rel=1e-4)
        assert r.pooled_e_max_mm[h] == pytest.approx(b, rel=1e-4)
        assert r.trials[0].e_rms_mm[h] == pytest.approx(a, rel=1e-4)


def test_intention_scores_appear_only_with_ground_truth() -> None:
    sim = [
        linear_episode(intention=True, name="s1"),
        linear_episode((0.02, 0.0), intention=True, name="s2"),
    ]
    d = evaluate(ConstantVelocity(TINY), sim, horizons=(8,)).to_json_dict()
    assert d["horizons"]["8"]["intent_e_rms_mm"] == pytest.approx(0.0, abs=1e-4)
    assert "intent_e_max_mm" in d["horizons"]["8"]
    mixed = [sim[0], linear_episode(name="real")]
    assert (
        "intent_e_rms_mm"
        not in evaluate(ConstantVelocity(TINY), mixed, horizons=(8,)).to_json_dict()["horizons"][
            "8"
        ]
    )


def test_bad_horizon_and_no_episodes() -> None:
    with pytest.raises(ValueError, match="horizon 9 outside"):
        evaluate(HoldPosition(TINY), [linear_episode()], horizons=(9,))
    with pytest.raises(ValueError, match="no episodes"):
        evaluate(HoldPosition(TINY), [])


def test_predict_episodes_shapes_and_stride() -> None:
    eps = [wavy_episode(0, n=100), wavy_episode(1, n=80)]
    out = predict_episodes(ConstantVelocity(TINY), eps, stride=5)
    assert len(out) == 2
    step, pred = out[1]
    np.testing.assert_array_equal(step, np.arange(TINY.window - 1, 80 - TINY.horizon, 5))
    assert pred.shape == (step.size, TINY.horizon, 2)
    # The forecast of window T starts from x_T.
    np.testing.assert_allclose(pred[:, 0] - eps[1].xd[step] * TINY.dt, eps[1].x[step], atol=1e-6)


def test_baselines_on_a_real_trial(real_data_dir) -> None:
    from phri_intent.data.io import load_episodes
    from phri_intent.data.layout import FeatureLayout
    from phri_intent.predict.baselines import NominalReference

    lay = FeatureLayout()
    eps = load_episodes(real_data_dir / "davide" / "trial_1")
    cv = evaluate(ConstantVelocity(lay), eps, stride=5)
    hold = evaluate(HoldPosition(lay), eps, stride=5)
    nom = evaluate(NominalReference(lay), eps, stride=5)
    # Constant velocity is sub-millimetre at 40 ms on the real recordings, far below holding.
    assert cv.e_rms(5)[0] < 0.2 < hold.e_rms(5)[0]
    for h in (5, 10, 20, 50):
        assert cv.e_rms(h)[0] < nom.e_rms(h)[0] < hold.e_rms(h)[0]
        assert cv.trials[0].e_rms_mm[h] <= cv.trials[0].e_max_mm[h]
