import numpy as np
import pytest

from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.protocols.soak import (
    FAULTS,
    FaultStream,
    Tally,
    interleave,
    latency_record,
    motion,
    run_paired,
    run_soak,
    tiny_streaming,
)
from phri_intent.predict.baselines import make_baseline
from phri_intent.runtime.online import OnlinePredictor


def _cv() -> OnlinePredictor:
    return OnlinePredictor(make_baseline("constant-velocity", FeatureLayout()))


def test_motion_is_smooth_and_finite() -> None:
    a, b = motion(10, 0.3), motion(11, 0.3)
    assert all(np.all(np.isfinite(v)) for v in a)
    assert np.max(np.abs(a[0] - b[0])) < 0.01  # m per 8 ms step
    np.testing.assert_allclose(a[3], a[0] + 0.005)


def test_a_clean_stream_has_no_faults_and_the_model_speaks() -> None:
    st = FaultStream(_cv(), 300, np.random.default_rng(0), 0.0)
    for _ in range(300):
        st.step()
    t = st.tally
    assert sum(t.faults.values()) == 0
    assert t.exceptions == t.rejected == t.non_finite == 0
    assert 0 < t.fallbacks < 300  # the fallback answers only until the window is full
    assert np.all(t.latency_s > 0)


def test_paired_streams_are_reproducible_and_survive_faults() -> None:
    a = run_paired(_cv, 600, 1, 0.2)
    b = run_paired(_cv, 600, 1, 0.2)
    faulted, clean, control = a
    assert sum(faulted.faults.values()) > 0 and set(faulted.faults) == set(FAULTS)
    assert faulted.faults == b[0].faults and faulted.rejected == b[0].rejected
    assert faulted.non_finite == 0 and faulted.exceptions == 0
    assert sum(clean.faults.values()) == sum(control.faults.values()) == 0
    assert clean.fallbacks == control.fallbacks  # same phases, same model


def test_interleave_needs_equal_lengths() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="same number of steps"):
        interleave([FaultStream(_cv(), 3, rng, 0.0), FaultStream(_cv(), 4, rng, 0.0)], rng)


def test_latency_record_ratios() -> None:
    def tally(ms: float) -> Tally:
        return Tally(steps=3, latency_s=np.full(3, ms * 1e-3))

    rec = latency_record(tally(2.0), tally(1.0), tally(1.5))
    assert rec["p99_ms"] == pytest.approx(2.0) and rec["p50_clean_ms"] == pytest.approx(1.0)
    assert rec["p99_ratio"] == pytest.approx(2.0)
    assert rec["p99_control_ratio"] == pytest.approx(1.5)


def test_tiny_streaming_is_seeded() -> None:
    layout = FeatureLayout()
    a, b = OnlinePredictor(tiny_streaming(layout)), OnlinePredictor(tiny_streaming(layout))
    for i in range(layout.window + 3):
        fa, fb = a.step(i * 0.008, *motion(i, 0.0)), b.step(i * 0.008, *motion(i, 0.0))
    assert fa.source == "model"
    np.testing.assert_array_equal(fa.horizon, fb.horizon)


def test_run_soak_record_without_server() -> None:
    rec = run_soak(400, 0, 0, 0.05, seed=0)
    assert rec["steps"] == 400 and rec["exceptions"] == 0 and rec["non_finite"] == 0
    assert rec["server"] == {"messages": 0, "no_reply": 0, "alive": False}
    assert rec["streaming"]["steps"] == 0 and rec["clean_streams"]["steps"] == 800
    assert rec["p99_ratio"] == rec["latency"]["p99_ratio"]
    assert sum(rec["faults"].values()) > 0
