"""The headroom protocols: the ridge of one person's history against constant velocity."""

import numpy as np
import pytest

from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.protocols.headroom import ridge_config, ridge_headroom, ridge_summary
from phri_intent.predict.baselines import make_baseline
from phri_intent.predict.evaluate import evaluate


def _episode(person: str, i: int, n: int = 320, f: np.ndarray | None = None) -> Episode:
    rng = np.random.default_rng(10 * i + len(person))
    t = np.arange(n) * 0.008
    f = rng.uniform(0.3, 0.8, 2) if f is None else f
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


def test_ridge_config_is_the_librarys_residual_over_constant_velocity() -> None:
    c = ridge_config(25, 1e-3)
    assert (c.base, c.history, c.every, c.alpha) == ("constant-velocity", 25, 5, 1e-3)
    assert ridge_config(1, 1e-3).every == 1  # a history shorter than the subsampling


def test_ridge_headroom_scores_constant_velocity_as_the_library_baseline() -> None:
    f = np.array([0.9, 0.6])  # Hz: one motion, trials differ in phase
    real = [_episode(p, i, n=600, f=f) for p in ("ann", "bob") for i in range(3)]
    trials = ridge_headroom(real, history=25, ridge=1e-3)
    cv = make_baseline("constant-velocity", FeatureLayout())
    for t, ep in zip(trials, real, strict=True):
        assert t["constant_velocity_mm"] == pytest.approx(evaluate(cv, [ep]).e_rms(50)[0])
    # x'' = -(2 pi f)^2 x: the history holds the curvature constant velocity ignores, so
    # the linear model beats it on every held-out trial
    assert all(t["ridge_mm"] < 0.1 * t["constant_velocity_mm"] for t in trials)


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
