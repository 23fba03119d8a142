"""Wrench conditioning: closed forms of tare, deadband and low-pass, streaming == batch."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from phri_intent.data.wrench import (
    WrenchConditioner,
    WrenchConfig,
    WrenchFrameError,
    condition_episode,
    condition_wrench,
)


def test_lowpass_step_response_is_discrete_first_order() -> None:
    cfg = WrenchConfig(cutoff_hz=5.0, dt=0.008)
    tau = 1.0 / (2 * math.pi * 5.0)
    assert cfg.tau_s == pytest.approx(tau)
    u = np.zeros((60, 1))
    u[10:] = 1.0  # unit step at row 10
    y = condition_wrench(u, cfg)[:, 0]
    n = np.arange(50)
    expected = 1.0 - np.exp(-(n + 1) * cfg.dt / tau)  # 1 - exp(-t / tau), discrete
    np.testing.assert_allclose(y[10:], expected, rtol=0, atol=1e-12)
    assert np.all(y[:10] == 0.0)


def test_lowpass_starts_at_first_input_without_transient() -> None:
    u = np.full((30, 2), [3.0, -2.0])
    y = condition_wrench(u, WrenchConfig(cutoff_hz=2.0))
    np.testing.assert_allclose(y, u, atol=1e-12)


def test_tare_removes_the_bias() -> None:
    rng = np.random.default_rng(0)
    bias = np.array([4.0, -7.5])
    u = bias + rng.normal(0, 0.01, (200, 2))
    u[100:] += [2.0, 1.0]  # the person pushes after the tare
    cfg = WrenchConfig(tare_samples=50)
    y = condition_wrench(u, cfg)
    assert np.all(y[:49] == 0.0)  # bias not known yet: no force reported
    est = u[:50].mean(axis=0)
    np.testing.assert_allclose(y[50:], u[50:] - est, atol=1e-12)
    np.testing.assert_allclose(y[150:].mean(axis=0), [2.0, 1.0], atol=0.01)


def test_tare_on_request_keeps_old_bias_until_new_one_is_ready() -> None:
    u = np.concatenate([np.full((20, 1), 1.0), np.full((20, 1), 3.0)])
    y = condition_wrench(u, WrenchConfig(tare_samples=5), tare_at=(25,))
    np.testing.assert_allclose(y[5:20, 0], 0.0)
    np.testing.assert_allclose(y[20:29, 0], 2.0)  # drift, old bias 1 N still used
    np.testing.assert_allclose(y[29:, 0], 0.0)  # new bias 3 N measured over rows 25..29


def test_deadband_zeros_small_forces_and_is_continuous() -> None:
    cfg = WrenchConfig(deadband_n=0.5)
    f = np.linspace(-2, 2, 4001)[:, None]
    y = condition_wrench(f, cfg)[:, 0]
    small = np.abs(f[:, 0]) <= 0.5
    assert np.all(y[small] == 0.0)
    np.testing.assert_allclose(y[~small], np.sign(f[~small, 0]) * (np.abs(f[~small, 0]) - 0.5))
    # continuous: neighbouring inputs 1 mN apart give outputs at most 1 mN apart
    assert np.max(np.abs(np.diff(y))) <= np.max(np.abs(np.diff(f[:, 0]))) + 1e-12


def test_streaming_and_batch_agree_exactly() -> None:
    rng = np.random.default_rng(1)
    u = 5 + rng.normal(0, 2, (300, 3))
    u[77] = np.nan
    cfg = WrenchConfig(tare_samples=10, deadband_n=0.3, cutoff_hz=8.0)
    batch = condition_wrench(u, cfg, tare_at=(150,))
    cond = WrenchConditioner(cfg, 3)
    rows = []
    for i, row in enumerate(u):
        if i == 150:
            cond.request_tare()
        rows.append(cond.step(row))
    np.testing.assert_array_equal(np.array(rows), batch)


def test_nan_sample_returns_nan_and_leaves_state() -> None:
    cfg = WrenchConfig(cutoff_hz=4.0)
    u = np.array([[1.0], [2.0], [np.nan], [3.0]])
    y = condition_wrench(u, cfg)
    ref = condition_wrench(u[[0, 1, 3]], cfg)
    assert np.isnan(y[2, 0])
    np.testing.assert_array_equal(y[[0, 1, 3]], ref)


def test_frame_check() -> None:
    cond = WrenchConditioner(WrenchConfig(frame_id="tool0"), 2)
    np.testing.assert_array_equal(cond.step(np.array([1.0, 2.0]), "/tool0"), [1.0, 2.0])
    with pytest.raises(WrenchFrameError, match="'base_link'.*'tool0'"):
        cond.step(np.array([1.0, 2.0]), "base_link")
    with pytest.raises(WrenchFrameError, match="row 1"):
        condition_wrench(np.zeros((2, 2)), WrenchConfig(frame_id="tool0"), frame_ids=["tool0", ""])
    # no configured frame: anything goes
    no_check = WrenchConditioner(WrenchConfig(), 2)
    np.testing.assert_array_equal(no_check.step(np.array([1.0, 2.0]), "x"), [1.0, 2.0])


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"tare_samples": -1}, "tare_samples"),
        ({"tare_samples": 1.5}, "tare_samples"),
        ({"deadband_n": -0.1}, "deadband_n"),
        ({"deadband_n": float("nan")}, "deadband_n"),
        ({"cutoff_hz": 0.0}, "cutoff_hz"),
        ({"cutoff_hz": 62.5}, "cutoff_hz"),
        ({"dt": 0.0}, "dt"),
        ({"frame_id": 3}, "frame_id"),
    ],
)
def test_bad_config_names_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        WrenchConfig(**kwargs)


def test_from_dict_rejects_unknown_keys() -> None:
    assert WrenchConfig.from_dict({"cutoff_hz": 10.0}).cutoff_hz == 10.0
    with pytest.raises(ValueError, match="cutof"):
        WrenchConfig.from_dict({"cutof": 10.0})


def test_condition_episode(make_episode) -> None:
    ep = make_episode(100)
    assert condition_episode(ep, WrenchConfig()) is ep
    out = condition_episode(ep, WrenchConfig(deadband_n=1.0))
    np.testing.assert_array_equal(out.x, ep.x)
    np.testing.assert_array_equal(out.u_h, condition_wrench(ep.u_h, WrenchConfig(deadband_n=1.0)))
    assert np.sum(out.u_h == 0) > 0


def _shared_real() -> Path | None:
    root = Path(os.environ.get("PHRI_SHARED_DATA", Path(__file__).parents[3] / "shared" / "data"))
    real = root / "real"
    return real if real.is_dir() else None


def test_recordings_are_already_conditioned_by_the_measured_lowpass() -> None:
    """The default leaves the recordings unchanged; their decays show the upstream pole."""
    real = _shared_real()
    if real is None:
        pytest.skip("shared recordings not found (set PHRI_SHARED_DATA)")
    from phri_intent.data.io import load_episodes

    ep = load_episodes([real / "davide" / "trial_2"])[0]
    assert condition_episode(ep, WrenchConfig()) is ep
    v = ep.u_h.ravel(order="F")
    m = (np.abs(v[:-1]) > 1e-250) & (np.abs(v[:-1]) < 1e-3) & (v[1:] != 0)
    ratio = np.median(v[1:][m] / v[:-1][m])
    assert ratio == pytest.approx(WrenchConfig.raw_sensor().pole, abs=1e-4)
