"""Shared fixtures for the runtime tests: small models and synthetic episodes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.data.layout import FeatureLayout

torch.set_num_threads(1)


def synthetic_episode(
    length: int = 220, *, seed: int = 0, dof: int = 2, dt: float = 0.008, name: str = "ep"
) -> Episode:
    """A smooth random 2-D motion with force and a nominal reference, seeded."""
    rng = np.random.default_rng(seed)
    t = np.arange(length) * dt
    freq = rng.uniform(0.2, 0.8, size=dof)
    phase = rng.uniform(0, 2 * np.pi, size=dof)
    x = 0.2 * np.sin(2 * np.pi * freq * t[:, None] + phase)
    xd = np.gradient(x, dt, axis=0)
    u_h = 5.0 * np.cos(2 * np.pi * freq * t[:, None]) + rng.normal(0, 0.3, (length, dof))
    x_ref_r = x + 0.01 * np.sin(t[:, None])
    nan = np.full((length, dof), np.nan)
    return Episode(t, x, xd, u_h, nan, x_ref_r, nan, EpisodeMeta(name, source="sim"))


@pytest.fixture
def make_episode():
    return synthetic_episode


@pytest.fixture
def small_layout() -> FeatureLayout:
    return FeatureLayout(dof=2, window=20, horizon=25, dt=0.008)


@pytest.fixture
def small_lstm(small_layout: FeatureLayout):
    from phri_intent.predict.config import ModelConfig
    from phri_intent.predict.normalizer import Normalizer
    from phri_intent.predict.window import LSTMPredictor

    torch.manual_seed(0)
    cfg = ModelConfig(hidden=16, layers=2, fc=(16,), zero_init_head=False)
    norm = Normalizer(np.zeros(8), np.full(8, 0.5), np.zeros(2), np.full(2, 0.01))
    return LSTMPredictor(cfg, small_layout, norm)


@pytest.fixture
def small_streaming(small_layout: FeatureLayout):
    from phri_intent.predict.config import StreamingConfig
    from phri_intent.predict.normalizer import Normalizer
    from phri_intent.predict.streaming import StreamingLSTMPredictor

    torch.manual_seed(0)
    cfg = StreamingConfig(hidden=16, layers=2, fc=(16,), zero_init_head=False, chunk=30, warmup=5)
    norm = Normalizer(np.zeros(8), np.full(8, 0.5), np.zeros(2), np.full(2, 0.01))
    return StreamingLSTMPredictor(cfg, small_layout, norm)
