"""The intention's physical baseline (eq. 12 inverted) and the residual model over it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from predict_synth import TINY, TINY_MODEL, wavy_episode

from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.data.windows import make_windows
from phri_intent.predict.config import ModelConfig, StreamingConfig
from phri_intent.predict.intention import (
    DEFAULT_STIFFNESS,
    IntentionBaseline,
    IntentionParams,
    fit_people,
    fit_stiffness,
)

torch = pytest.importorskip("torch")


def _windows(seed: int = 0, b: int = 12) -> np.ndarray:
    rng = np.random.default_rng(seed)
    f = rng.normal(0.0, 0.05, (b, TINY.window, TINY.n_features))
    f[..., TINY.group("u_h")] *= 200.0  # forces of a few N
    return f


def test_baseline_is_eq12_inverted_and_carried_forward() -> None:
    f = _windows()
    x = f[:, -1, TINY.group("x")]
    xd = f[:, -1, TINY.group("xd")]
    u = f[:, -1, TINY.group("u_h")]
    ref = f[:, :, TINY.group("x_ref_r")]
    du = (u - f[:, -4, TINY.group("u_h")]) / (3 * TINY.dt)  # 3-sample backward difference
    t = np.arange(1, TINY.horizon + 1) * TINY.dt
    k, c, tau = 600.0, 20.0, 0.04
    now = x + (u + tau * du + c * xd) / k  # (B, d)
    expect = {
        "hold": np.repeat(now[:, None], TINY.horizon, axis=1),
        "velocity": now[:, None] + xd[:, None] * t[None, :, None],
        "nominal": now[:, None] + ((ref[:, -1] - ref[:, -2]) / TINY.dt)[:, None] * t[None, :, None],
    }
    for advance, want in expect.items():
        params = IntentionParams(k, c, advance, lag_s=tau, diff_samples=3)
        got = IntentionBaseline(TINY, params).predict(f)
        assert got.shape == (12, TINY.horizon, 2)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_untrained_intention_residual_equals_its_baseline(tmp_path) -> None:
    from phri_intent.predict.checkpoint import save_checkpoint
    from phri_intent.predict.load import load_predictor
    from phri_intent.predict.window import LSTMPredictor, fit_normalizer

    f = _windows(1, 40).astype(np.float32)
    cfg = replace(
        TINY_MODEL,
        base="intention",
        target="intention",
        intention_stiffness=500.0,
        intention_advance="nominal",
    )
    norm = fit_normalizer(f, np.zeros((40, TINY.horizon, 2)), TINY, cfg)
    model = LSTMPredictor(cfg, TINY, norm)
    base = IntentionBaseline(TINY, cfg.intention_params()).predict(f)
    # float32 network against the float64 baseline: 1e-6 m is far below any error scored
    np.testing.assert_allclose(model.predict(f), base, rtol=0, atol=1e-6)
    assert np.abs(base - f[:, -1:, :2]).max() > 1e-3  # the base is not the hold
    path = save_checkpoint(tmp_path / "m.pt", model)
    loaded = load_predictor(path)
    assert loaded.config.target == "intention" and loaded.config.intention_stiffness == 500.0
    np.testing.assert_allclose(loaded.predict(f), base, rtol=0, atol=1e-6)


def test_config_validates_the_intention_fields() -> None:
    with pytest.raises(ValueError, match=r"model.target must be one of \['path', 'intention'\]"):
        ModelConfig(target="wish")
    with pytest.raises(ValueError, match="model.intention_advance must be one of"):
        ModelConfig(intention_advance="jump")
    with pytest.raises(ValueError, match="model.intention_stiffness must be > 0, got 0"):
        ModelConfig(intention_stiffness=0)
    with pytest.raises(ValueError, match="model.intention_damping must be >= 0"):
        ModelConfig(intention_damping=-1.0)
    with pytest.raises(ValueError, match="model.intention_lag_s must be >= 0"):
        ModelConfig(intention_lag_s=-0.1)
    with pytest.raises(ValueError, match="model.intention_diff_samples must be an integer >= 1"):
        ModelConfig(intention_diff_samples=0)
    with pytest.raises(ValueError, match="streaming.base must be one of"):
        StreamingConfig(base="intention")
    assert ModelConfig().target == "path"  # the default stays the path


def _spring_episode(k: float, seed: int, subject: str, *, intention: bool = True) -> Episode:
    ep = wavy_episode(seed, n=300, intention=True)
    rng = np.random.default_rng(seed)
    x_ref_h = ep.x + rng.normal(0.0, 0.01, ep.x.shape)
    u = k * (x_ref_h - ep.x)  # eq. 12 with the sensor's sign, no damping
    return replace(
        ep,
        u_h=u,
        x_ref_h=x_ref_h if intention else np.full_like(ep.x, np.nan),
        meta=EpisodeMeta(f"{subject}-{seed}", subject=subject, path=f"/logs/{subject}.csv"),
    )


def test_fit_recovers_the_stiffness_and_refuses_unknown_intentions() -> None:
    fit = fit_stiffness([_spring_episode(640.0, s, "a") for s in range(2)])
    assert fit.stiffness == pytest.approx(640.0, rel=1e-9)
    assert fit.residual_rms_n == pytest.approx(0.0, abs=1e-6)
    two = fit_stiffness([_spring_episode(640.0, 0, "a")], damping=True)
    assert IntentionBaseline(TINY, IntentionParams(640.0, lag_s=0.0)).params.lag_s == 0.0
    assert two.stiffness == pytest.approx(640.0, rel=1e-6) and two.damping == pytest.approx(
        0, abs=1e-6
    )
    people = [_spring_episode(k, i, f"p{i}") for i, k in enumerate((300.0, 700.0, 1500.0))]
    assert fit_people(people) == pytest.approx(700.0, rel=1e-9)  # the median person
    with pytest.raises(ValueError, match=r"'a-3' \(/logs/a.csv\) holds no intention"):
        fit_stiffness([_spring_episode(640.0, 3, "a", intention=False)])
    assert IntentionParams().stiffness == DEFAULT_STIFFNESS


def test_windows_select_the_intention_or_name_the_file() -> None:
    from phri_intent.data.episode import EpisodeError
    from phri_intent.data.windows import select_target

    eps = [_spring_episode(640.0, 0, "a")]
    w = make_windows(eps, TINY, stride=5)
    assert select_target(w, "path", eps) is w
    got = select_target(w, "intention", eps)
    np.testing.assert_array_equal(got.target, w.intent_future)
    assert not np.allclose(got.target, w.target)
    real = [_spring_episode(640.0, 1, "b", intention=False)]
    wr = make_windows(real, TINY, stride=5)
    with pytest.raises(EpisodeError, match=r"'b-1' \(/logs/b.csv\) does not hold the person"):
        select_target(wr, "intention", real)
    with pytest.raises(ValueError, match="target must be one of"):
        select_target(w, "goal", eps)
