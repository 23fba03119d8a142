"""Plausibility limits: the recordings pass, each kind of implausible data is named."""

from __future__ import annotations

import numpy as np
import pytest

from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.data.plausibility import (
    ImplausibleDataError,
    PlausibilityLimits,
    check_episode,
    check_period,
    enforce,
)


def _episode(n: int = 200, dt: float = 0.008, **scale: float) -> Episode:
    t = np.arange(n) * dt
    x = np.stack([0.1 * np.sin(t), -0.5 + 0.0 * t], axis=1) * scale.get("x", 1.0)
    xd = np.stack([0.1 * np.cos(t), 0.0 * t], axis=1) * scale.get("xd", 1.0)
    u_h = np.full((n, 2), 3.0) * scale.get("u_h", 1.0)
    nan = np.full((n, 2), np.nan)
    return Episode(t, x, xd, u_h, nan, x.copy(), nan, EpisodeMeta("e", path="/logs/p/trial_1"))


def test_plausible_episode_has_no_findings():
    assert check_episode(_episode()) == []


def test_mm_positions_are_suspicious_and_1e6_newton_impossible():
    (f,) = [f for f in check_episode(_episode(x=1000.0)) if f.field == "x"]
    assert not f.hard and "500 m" in f.message and "limit of 3 m" in f.message
    (g,) = check_episode(_episode(u_h=1e6 / 3.0))
    assert g.hard and g.field == "u_h" and "1.41421e+06 N" in g.message  # the norm
    with pytest.raises(ImplausibleDataError, match="u_h"):
        enforce([g], allow_implausible=True)  # impossible: refused even when allowed


def test_norm_of_1e200_does_not_overflow():
    (f,) = check_episode(_episode(u_h=1e200))
    assert f.hard and "4.24264e+200 N" in f.message


def test_sources_name_the_file():
    (f,) = check_episode(_episode(xd=100.0), sources={"xd": "current_velocity.csv"})
    assert f.where == "/logs/p/trial_1/current_velocity.csv" and f.field == "xd"


def test_enforce_warns_only_when_allowed(caplog):
    findings = check_episode(_episode(x=1000.0))
    with pytest.raises(ImplausibleDataError, match="--allow-implausible"):
        enforce(findings)
    enforce(findings, allow_implausible=True)
    assert "implausible data accepted" in caplog.text


def test_sample_period_and_gap():
    msgs = [f.message for f in check_episode(_episode(dt=8.0))]  # times in ms
    assert any("median sample period 8000 ms" in m for m in msgs)
    with pytest.raises(ImplausibleDataError, match="sampled every 8 ms.*16 ms"):
        check_period([_episode()], 0.016, what="model")
    check_period([_episode()], 0.008, what="model")


def test_limits_are_validated():
    with pytest.raises(ValueError, match="max_force_n must be > 0, got -1"):
        PlausibilityLimits(max_force_n=-1)
    with pytest.raises(ValueError, match="min_overlap"):
        PlausibilityLimits(min_overlap=1.5)
    with pytest.raises(ValueError, match="min_period_s"):
        PlausibilityLimits(min_period_s=0.1, max_period_s=0.05)


def test_recordings_are_plausible_with_margin(real_data_dir):
    from phri_intent.data.io import load_with_report

    rep = load_with_report(real_data_dir)  # raises on any finding
    assert len(rep.episodes) == 8
    tight = PlausibilityLimits(max_force_n=20.0)  # the recordings reach 31.7 N
    with pytest.raises(ImplausibleDataError, match="human_wrench.csv"):
        load_with_report(real_data_dir, limits=tight)
