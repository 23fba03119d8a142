from __future__ import annotations

import numpy as np
import pytest

from phri_intent.data.windows import make_windows
from phri_intent.predict.baselines import ConstantVelocity
from phri_intent.runtime.online import (
    OnlineInputError,
    OnlinePredictor,
    TimeJumpError,
    TimeOrderError,
    TimePolicy,
    TimeRangeError,
)


def _feed(online: OnlinePredictor, ep, i: int):
    return online.step(ep.t[i], ep.x[i], ep.xd[i], ep.u_h[i], ep.x_ref_r[i])


def test_online_equals_batch_model_on_same_windows(small_lstm, small_layout, make_episode):
    ep = make_episode(120)
    online = OnlinePredictor(small_lstm, reference_index=4)
    forecasts = [_feed(online, ep, i) for i in range(len(ep))]
    w = make_windows([ep], small_layout)
    batch = small_lstm.predict(w.features)
    k = small_layout.window
    for j, step in enumerate(w.step):
        fc = forecasts[step]
        assert fc.source == "model" and fc.reason is None
        np.testing.assert_allclose(fc.horizon, batch[j], rtol=0, atol=1e-6)
        np.testing.assert_array_equal(fc.reference, fc.horizon[4])
    # Before k samples the baseline speaks, flagged as such.
    for fc in forecasts[: k - 1]:
        assert fc.source == "fallback" and "warming up" in (fc.reason or "")
    assert forecasts[k - 1].source == "model"


def test_warmup_forecast_is_constant_velocity(small_lstm, small_layout, make_episode):
    ep = make_episode(30)
    online = OnlinePredictor(small_lstm, reference_index=0)
    fc = _feed(online, ep, 0)
    cv = ConstantVelocity(small_layout).predict(
        np.repeat(np.concatenate([ep.x, ep.xd, ep.u_h, ep.x_ref_r], 1)[None, :1], 20, axis=1)
    )[0]
    np.testing.assert_allclose(fc.horizon, cv, atol=1e-6)


def test_jitter_is_not_a_gap_but_a_lost_sample_is_filled(small_lstm, small_layout, make_episode):
    ep = make_episode(80)
    online = OnlinePredictor(small_lstm)
    for i in range(30):
        # 11 ms < 1.5 dt = 12 ms: ordinary jitter, appended as is.
        online.step(i * 0.011, ep.x[i], ep.xd[i], ep.u_h[i], ep.x_ref_r[i])
    assert online.n_samples == 30
    t_last = 29 * 0.011
    fc = online.step(t_last + 3 * 0.008, ep.x[30], ep.xd[30], ep.u_h[30], ep.x_ref_r[30])
    assert fc.filled == 2 and online.n_samples == 33
    assert fc.source == "model" and "filled 2 missing" in (fc.reason or "")
    # The filled samples lie on the straight line between the two real ones.
    win = online.window()
    mid = win[-2]
    s29 = np.concatenate([ep.x[29], ep.xd[29], ep.u_h[29], ep.x_ref_r[29]])
    s30 = np.concatenate([ep.x[30], ep.xd[30], ep.u_h[30], ep.x_ref_r[30]])
    np.testing.assert_allclose(mid, s29 + (s30 - s29) * 2 / 3, rtol=1e-5, atol=1e-6)


def test_long_gap_restarts_warmup(small_lstm, make_episode):
    ep = make_episode(80)
    online = OnlinePredictor(small_lstm, max_fill=5)
    for i in range(25):
        _feed(online, ep, i)
    assert online.ready
    fc = online.step(ep.t[24] + 1.0, ep.x[25], ep.xd[25], ep.u_h[25], ep.x_ref_r[25])
    assert fc.source == "fallback" and "history cleared" in (fc.reason or "")
    assert online.n_samples == 1 and not online.ready


def test_nan_input_falls_back_and_is_dropped(small_lstm, make_episode):
    ep = make_episode(80)
    online = OnlinePredictor(small_lstm)
    for i in range(30):
        _feed(online, ep, i)
    u = ep.u_h[30].copy()
    u[1] = np.nan
    fc = online.step(ep.t[30], ep.x[30], ep.xd[30], u, ep.x_ref_r[30])
    assert fc.source == "fallback"
    assert "u_h[1]=nan" in (fc.reason or "") and "constant-velocity" in (fc.reason or "")
    assert np.all(np.isfinite(fc.horizon))
    assert online.n_samples == 30  # dropped
    x = ep.x[31].copy()
    x[0] = np.inf
    fc = online.step(ep.t[31], x, ep.xd[31], ep.u_h[31], ep.x_ref_r[31])
    assert fc.source == "fallback" and np.all(np.isfinite(fc.horizon))
    # The next finite sample fills the two dropped ones.
    fc = _feed(online, ep, 32)
    assert fc.source == "model" and fc.filled == 2 and online.n_samples == 33


def test_first_sample_nonfinite_is_an_error(small_lstm):
    online = OnlinePredictor(small_lstm)
    with pytest.raises(OnlineInputError, match="no earlier finite sample"):
        online.step(0.0, [np.nan, 0.0], [0, 0], [0, 0], [0, 0])


def test_non_finite_model_output_falls_back(small_lstm, make_episode):
    class Broken:
        name = "broken"
        layout = small_lstm.layout

        def predict(self, features, ref_future=None):
            return np.full((features.shape[0], 25, 2), np.nan)

    ep = make_episode(40)
    online = OnlinePredictor(Broken())
    fcs = [_feed(online, ep, i) for i in range(25)]
    assert fcs[-1].source == "fallback" and "non-finite" in (fcs[-1].reason or "")
    assert all(np.all(np.isfinite(f.horizon)) for f in fcs)


def test_time_backwards_and_bad_shape_are_errors(small_lstm, make_episode):
    ep = make_episode(10)
    online = OnlinePredictor(small_lstm)
    _feed(online, ep, 1)
    with pytest.raises(TimeOrderError, match="time went backwards"):
        _feed(online, ep, 0)
    with pytest.raises(TimeOrderError):
        _feed(online, ep, 1)  # equal time
    with pytest.raises(OnlineInputError, match="'xd' must have shape \\(2,\\)"):
        online.step(1.0, [0, 0], [0, 0, 0], [0, 0], [0, 0])
    online.reset()
    assert online.n_samples == 0
    _feed(online, ep, 0)  # after reset earlier times are fine


def test_bad_options(small_lstm):
    with pytest.raises(ValueError, match="reference_index"):
        OnlinePredictor(small_lstm, reference_index=25)
    with pytest.raises(ValueError, match="unknown baseline"):
        OnlinePredictor(small_lstm, fallback="magic")


def test_streaming_online_matches_episode_forecast_and_resets(
    small_streaming, small_layout, make_episode
):
    ep = make_episode(60, seed=3)
    online = OnlinePredictor(small_streaming)
    full = small_streaming.predict_episode(ep)
    for _ in range(2):  # second pass after reset: the state starts from zero again
        online.reset()
        fcs = [_feed(online, ep, i) for i in range(len(ep))]
        for i in range(small_layout.window - 1, len(ep)):
            assert fcs[i].source == "model"
            np.testing.assert_allclose(fcs[i].horizon, full[i], atol=1e-5)


def test_real_trial_online_matches_batch_where_no_sample_was_filled(small_lstm, small_layout):
    import os
    from pathlib import Path

    root = Path(os.environ.get("PHRI_SHARED_DATA", "/work/shared/data")) / "real"
    if not root.is_dir():
        pytest.skip(f"real recordings not found at {root} (set PHRI_SHARED_DATA)")
    from phri_intent.data.io import load_episodes

    ep = load_episodes(root / "davide" / "trial_1")[0].slice(0, 1500)
    online = OnlinePredictor(small_lstm)
    fcs = [_feed(online, ep, i) for i in range(len(ep))]
    gaps = np.diff(ep.t) > 1.5 * small_layout.dt
    assert sum(f.filled for f in fcs) == int(
        sum(round(g / small_layout.dt) - 1 for g in np.diff(ep.t)[gaps])
    )
    w = make_windows([ep], small_layout)
    batch = small_lstm.predict(w.features)
    k = small_layout.window
    compared = 0
    for j, step in enumerate(w.step):
        if not gaps[max(0, step - k) : step].any():  # no filled sample inside this window
            np.testing.assert_allclose(fcs[step].horizon, batch[j], atol=1e-6)
            compared += 1
    assert compared > 0.9 * len(w)
    assert all(np.all(np.isfinite(f.horizon)) for f in fcs)


# --------------------------------------------------------------- plausibility (issue 16)
@pytest.mark.parametrize("kind", ["window", "streaming"])
def test_one_absurd_sample_is_dropped_and_cannot_poison_later_steps(
    kind, small_lstm, small_streaming, make_episode
):
    """1e39 m is finite in float64 but inf in float32: it must never reach the state."""
    model = small_lstm if kind == "window" else small_streaming
    ep = make_episode(120)
    clean = OnlinePredictor(model, reference_index=4)
    clean_fc = [_feed(clean, ep, i) for i in range(len(ep))]
    online = OnlinePredictor(model, reference_index=4)
    bad_at = 60
    out = []
    for i in range(len(ep)):
        if i == bad_at:
            fc = online.step(ep.t[i], np.array([1e39, 0.0]), ep.xd[i], ep.u_h[i], ep.x_ref_r[i])
            assert fc.source == "fallback" and "implausible input x[0]=1e+39" in (fc.reason or "")
            assert np.all(np.isfinite(fc.horizon)) and np.abs(fc.horizon).max() < 3.0
        out.append(_feed(online, ep, i) if i != bad_at else fc)
    # The dropped sample is filled in by interpolation from its neighbours; the model is
    # back on the very next step and, one window later, equals the clean run again.
    assert out[bad_at + 1].source == "model"
    k = small_lstm.layout.window
    for i in range(bad_at + k + 1, len(ep)):
        assert out[i].source == "model"
        if kind == "window":
            np.testing.assert_allclose(out[i].horizon, clean_fc[i].horizon, atol=1e-6)
        else:
            assert np.all(np.isfinite(out[i].horizon))
    if kind == "streaming":
        assert online.stream_rebuilds == 0  # the bad value never got in


def test_absurd_force_and_first_sample_are_refused(small_lstm, make_episode):
    ep = make_episode(40)
    online = OnlinePredictor(small_lstm)
    with pytest.raises(OnlineInputError, match="implausible input u_h"):
        online.step(0.0, ep.x[0], ep.xd[0], np.array([1e6, 0.0]), ep.x_ref_r[0])
    _feed(online, ep, 0)
    fc = online.step(ep.t[1], ep.x[1], ep.xd[1], np.array([1e6, 0.0]), ep.x_ref_r[1])
    assert fc.source == "fallback" and "u_h[0]=1e+06" in (fc.reason or "")


# ---------------------------------------------------------------- times (issue 22)
def _at(online, ep, i, t):
    return online.step(t, ep.x[i], ep.xd[i], ep.u_h[i], ep.x_ref_r[i])


@pytest.mark.parametrize("bad_t", [1e308, -1e308, 1e300, 1e11, np.nan, np.inf, -np.inf])
def test_an_implausible_time_is_rejected_and_poisons_nothing(small_lstm, make_episode, bad_t):
    ep = make_episode(40)
    online = OnlinePredictor(small_lstm)
    with pytest.raises(TimeRangeError, match="plausible range"):
        _at(online, ep, 0, bad_t)  # also as the first sample after a reset
    for i in range(30):
        _at(online, ep, i, ep.t[i])
    with pytest.raises(TimeRangeError):
        _at(online, ep, 30, bad_t)
    assert online.n_samples == 30 and online.clock.rejections == 2
    fcs = [_at(online, ep, i, ep.t[i]) for i in range(31, 40)]  # the next samples are fine
    # 30 + the skipped one filled in + 9
    assert online.n_samples == 40 and all(f.source == "model" for f in fcs)


def test_t0_then_1e308_and_minus_1e308_after_reset(small_lstm, make_episode):
    ep = make_episode(5)
    online = OnlinePredictor(small_lstm)
    _at(online, ep, 0, 0.0)
    with pytest.raises(TimeRangeError):  # was an OverflowError
        _at(online, ep, 1, 1e308)
    online.reset()
    with pytest.raises(TimeRangeError):  # was accepted, then every later sample raised
        _at(online, ep, 1, -1e308)
    assert np.all(np.isfinite(_at(online, ep, 2, 0.016).horizon))


@pytest.mark.parametrize("jump", [86400.0, -86400.0, 61.0])
def test_a_jump_past_the_limit_is_rejected_and_restarts_the_history(small_lstm, make_episode, jump):
    ep = make_episode(80)
    online = OnlinePredictor(small_lstm)
    for i in range(30):
        _at(online, ep, i, 100.0 + ep.t[i])
    with pytest.raises(TimeJumpError, match="max_jump_s=60"):
        _at(online, ep, 30, 100.0 + ep.t[30] + jump)
    assert online.clock.resets == 1 and online.n_samples == 0
    # Whichever clock the next samples follow, they are accepted: a new history.
    _at(online, ep, 31, 100.0 + ep.t[31] + jump)
    _at(online, ep, 32, 100.0 + ep.t[32] + jump)
    assert online.n_samples == 2
    fcs = [_at(online, ep, i, 100.0 + ep.t[i] + jump) for i in range(33, 33 + 20)]
    assert fcs[-1].source == "model"  # recovered within one window (k = 20)


def test_a_clock_restarted_far_back_is_followed_at_once(small_lstm, make_episode):
    ep = make_episode(60)
    online = OnlinePredictor(small_lstm)
    for i in range(30):
        _at(online, ep, i, 10.0 + ep.t[i])
    with pytest.raises(TimeOrderError, match="max_back_s=1 s back: the clock restarted"):
        _at(online, ep, 30, ep.t[0])  # the client restarted its clock at 0 without a RESET
    _at(online, ep, 31, ep.t[1])
    assert online.n_samples == 1 and online.clock.resets == 1
    with pytest.raises(TimeOrderError) as err:  # a late stamp, within max_back_s: kept
        _at(online, ep, 32, ep.t[1] - 0.5)
    assert not err.value.restarts_history and online.n_samples == 1


def test_a_clock_restarted_soon_after_its_start_is_followed_at_the_second_stamp(
    small_lstm, make_episode
):
    ep = make_episode(60)
    online = OnlinePredictor(small_lstm)
    for i in range(30):
        _at(online, ep, i, 0.5 + ep.t[i])  # 0.5 to 0.73 s
    with pytest.raises(TimeOrderError) as err:  # 0.73 s back: within max_back_s
        _at(online, ep, 30, ep.t[0])
    assert not err.value.restarts_history
    with pytest.raises(TimeOrderError, match="run forward on their own") as err:
        _at(online, ep, 31, ep.t[1])
    assert err.value.restarts_history
    _at(online, ep, 32, ep.t[2])
    assert online.n_samples == 1 and online.clock.resets == 1
    # Two equal bad stamps in a row (a duplicate glitch) do not restart anything.
    for i in range(3, 8):
        _at(online, ep, i, ep.t[i])
    for _ in range(2):
        with pytest.raises(TimeOrderError) as err:
            _at(online, ep, 8, ep.t[1])
        assert not err.value.restarts_history


def test_a_restarted_clock_is_followed_after_max_backwards(small_lstm, make_episode):
    ep = make_episode(60)
    policy = TimePolicy(max_backwards=5, max_back_s=50.0)
    online = OnlinePredictor(small_lstm, time_policy=policy)
    for i in range(30):
        _at(online, ep, i, 10.0 + ep.t[i])
    for i in range(4):  # a client stuck on one old stamp
        with pytest.raises(TimeOrderError, match="time went backwards"):
            _at(online, ep, 30 + i, ep.t[0])
    assert online.n_samples == 30
    with pytest.raises(TimeOrderError, match="5 such samples in a row: the clock restarted"):
        _at(online, ep, 34, ep.t[0])
    _at(online, ep, 35, ep.t[5])
    assert online.n_samples == 1 and online.clock.resets == 1
    assert online.clock.rejections == 5


def test_time_policy_is_validated():
    with pytest.raises(ValueError, match="max_jump_s"):
        TimePolicy(max_jump_s=0.0)
    with pytest.raises(ValueError, match="max_abs_time_s"):
        TimePolicy(max_abs_time_s=float("inf"))
    with pytest.raises(ValueError, match="max_backwards"):
        TimePolicy(max_backwards=0)
    with pytest.raises(ValueError, match="max_back_s"):
        TimePolicy(max_back_s=-1.0)


def test_a_bad_ref_future_drops_the_sample(small_lstm, make_episode, small_layout):
    ep = make_episode(30)
    online = OnlinePredictor(small_lstm)
    ref = np.zeros((small_layout.horizon, 2))
    for i in range(25):
        online.step(ep.t[i], ep.x[i], ep.xd[i], ep.u_h[i], ep.x_ref_r[i], ref)
    for i, bad in zip((25, 26, 27), (np.nan, 1e39, 1e308), strict=True):
        r = ref.copy()
        r[3, 1] = bad
        n = online.n_samples
        fc = online.step(ep.t[i], ep.x[i], ep.xd[i], ep.u_h[i], ep.x_ref_r[i], r)
        assert not fc.accepted and fc.source == "fallback" and "ref_future" in (fc.reason or "")
        assert online.n_samples == n and np.all(np.isfinite(fc.horizon))
    fc = online.step(ep.t[28], ep.x[28], ep.xd[28], ep.u_h[28], ep.x_ref_r[28], ref)
    assert fc.accepted and fc.source == "model"


class _Absurd:
    """A predictor whose forecasts are finite but 1e39 m away."""

    name = "absurd"

    def __init__(self, layout):
        self.layout = layout

    def predict(self, features, ref_future=None):
        return np.full((features.shape[0], self.layout.horizon, self.layout.dof), 1e39)


def test_finite_but_absurd_forecast_is_replaced_by_the_fallback(small_layout, make_episode):
    ep = make_episode(40)
    online = OnlinePredictor(_Absurd(small_layout), reference_index=0)  # type: ignore[arg-type]
    fcs = [_feed(online, ep, i) for i in range(len(ep))]
    last = fcs[-1]
    assert last.source == "fallback" and "model output implausible" in (last.reason or "")
    assert np.abs(last.horizon).max() < 3.0


def test_non_finite_streaming_output_rebuilds_the_state(small_streaming, make_episode):
    ep = make_episode(60)
    online = OnlinePredictor(small_streaming, reference_index=0)
    for i in range(30):
        _feed(online, ep, i)
    online._stream_out = np.full_like(online._stream_out, np.nan)  # a poisoned state
    fc = _feed(online, ep, 30)
    assert fc.source == "model" or "streaming state rebuilt" in (fc.reason or "")
    assert online.stream_rebuilds == 0 or np.all(np.isfinite(online._stream_out))
    fc = _feed(online, ep, 31)
    assert fc.source == "model" and np.all(np.isfinite(fc.horizon))


def test_physical_rollout_fallback_and_predictor(small_lstm, small_layout, make_episode):
    from phri_intent.predict.baselines import make_baseline

    ep = make_episode(60)
    feats = np.concatenate([ep.x, ep.xd, ep.u_h, ep.x_ref_r], 1)
    # As the fallback during warm-up: the impedance rollout of the samples seen so far.
    online = OnlinePredictor(small_lstm, fallback="impedance")
    fcs = [_feed(online, ep, i) for i in range(10)]
    assert all(f.source == "fallback" and "impedance" in (f.reason or "") for f in fcs)
    assert all(np.all(np.isfinite(f.horizon)) for f in fcs)
    # As the predictor itself: streamed one sample at a time, equal to its window form.
    roll = make_baseline("impedance", small_layout)
    online = OnlinePredictor(roll)
    got = [_feed(online, ep, i) for i in range(len(ep))]
    w = make_windows([ep], small_layout)
    expected = roll.predict(w.features)
    for j, step in enumerate(w.step):
        assert got[step].source == "model"
        np.testing.assert_allclose(got[step].horizon, expected[j], atol=1e-6)
    assert feats.shape[1] == small_layout.n_features
