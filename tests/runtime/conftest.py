"""Shared fixtures for the runtime tests: small models (the synthetic episodes are in
tests/conftest.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from phri_intent.data.layout import FeatureLayout

torch.set_num_threads(1)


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
