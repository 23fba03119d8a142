import numpy as np
import pytest

from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.experiment.protocols.headroom import (
    WINDOW,
    N,
    e_rms_h50_mm,
    ridge_features,
    ridge_headroom,
    ridge_summary,
)


def _episode(person: str, i: int, n: int = 320) -> Episode:
    rng = np.random.default_rng(10 * i + len(person))
    t = np.arange(n) * 0.008
    f = rng.uniform(0.3, 0.8, 2)
    x = 0.1 * np.sin(2 * np.pi * f * t[:, None] + rng.uniform(0, 6, 2))
    xd = np.gradient(x, 0.008, axis=0)
    return Episode(
        t=t,
        x=x,
        xd=xd,
        u_h=10.0 * xd,
        u_r=np.full_like(x, np.nan),
        x_ref_r=x + 0.01,
        x_ref_h=np.full_like(x, np.nan),
        meta=EpisodeMeta(f"{person}/trial_{i}", subject=person),
    )


def test_e_rms_h50_of_a_constant_error_is_that_error_in_mm() -> None:
    r = np.zeros((7, N, 2))
    r[..., 0], r[..., 1] = 0.003, 0.004  # 5 mm in the plane
    assert e_rms_h50_mm(r.reshape(7, -1)) == pytest.approx(5.0)


def test_ridge_features_shapes_and_target() -> None:
    ep = _episode("a", 0)
    x, y = ridge_features(ep, history=25, stride=4)
    rows = len(np.arange(WINDOW, len(ep) - N, 4))
    assert y.shape == (rows, N * 2)
    # 5 past samples of xd, u_h, x and the reference (2 DoF each), the reference now, a bias
    assert x.shape == (rows, 4 * 5 * 2 + 2 + 1)
    np.testing.assert_array_equal(x[:, -1], 1.0)


def test_ridge_headroom_one_record_per_held_out_trial() -> None:
    real = [_episode(p, i) for p in ("ann", "bob") for i in range(3)]
    trials = ridge_headroom(real, history=25, ridge=1e-3)
    assert [t["test"] for t in trials] == [ep.meta.episode_id for ep in real]
    assert all(t["ridge_mm"] > 0 and t["constant_velocity_mm"] > 0 for t in trials)
    summary = ridge_summary(trials)
    assert list(summary) == ["ann", "bob"]
    s = summary["ann"]
    cv = np.mean([t["constant_velocity_mm"] for t in trials if t["person"] == "ann"])
    assert s["constant_velocity_mm"] == pytest.approx(cv)
    assert s["gain"] == pytest.approx(1 - s["ridge_mm"] / s["constant_velocity_mm"])
