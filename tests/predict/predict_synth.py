"""Small synthetic episodes and tiny configs for the predictor tests."""

from __future__ import annotations

import numpy as np

from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.data.layout import FeatureLayout
from phri_intent.predict.config import ModelConfig
from phri_intent.training.config import TrainConfig

#: A short layout so that tests run in milliseconds: k = 16 past samples, N = 8 future.
TINY = FeatureLayout(dof=2, window=16, horizon=8, dt=0.008)

TINY_MODEL = ModelConfig(hidden=8, layers=1, fc=(8,))

TINY_TRAIN = TrainConfig(epochs=2, batch_size=32, lr=3e-3, stride=2, seed=0)


def linear_episode(
    v: tuple[float, float] = (0.05, -0.02),
    *,
    n: int = 60,
    x0: tuple[float, float] = (0.1, -0.5),
    dt: float = 0.008,
    name: str = "lin",
    intention: bool = False,
) -> Episode:
    """Motion at constant velocity ``v`` (m/s); the nominal reference moves with it."""
    t = np.arange(n) * dt
    vv = np.asarray(v, dtype=float)
    x = np.asarray(x0) + t[:, None] * vv
    xd = np.repeat(vv[None, :], n, axis=0)
    ref = x + np.array([0.01, 0.02])
    x_ref_h = x.copy() if intention else np.full_like(x, np.nan)
    return Episode(
        t=t,
        x=x,
        xd=xd,
        u_h=np.zeros_like(x),
        u_r=np.full_like(x, np.nan),
        x_ref_r=ref,
        x_ref_h=x_ref_h,
        meta=EpisodeMeta(name),
    )


def wavy_episode(seed: int, *, n: int = 200, dt: float = 0.008, intention: bool = False) -> Episode:
    """Smooth random motion (sum of sines) with the force of an M = 10, C = 100 impedance."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    amp = rng.uniform(0.02, 0.06, size=(3, 2))
    freq = rng.uniform(0.5, 2.5, size=(3, 2))
    phase = rng.uniform(0, 2 * np.pi, size=(3, 2))
    w = 2 * np.pi * freq
    arg = w[None] * t[:, None, None] + phase[None]  # (T, 3, 2)
    x = (amp * np.sin(arg)).sum(1) + rng.uniform(-0.3, 0.3, size=2)
    xd = (amp * w * np.cos(arg)).sum(1)
    xdd = -(amp * w**2 * np.sin(arg)).sum(1)
    u_h = 10.0 * xdd + 100.0 * xd
    ref = x + 0.01 * np.sin(t)[:, None]
    return Episode(
        t=t,
        x=x,
        xd=xd,
        u_h=u_h,
        u_r=np.full_like(x, np.nan),
        x_ref_r=ref,
        x_ref_h=x + 0.001 if intention else np.full_like(x, np.nan),
        meta=EpisodeMeta(f"wavy-{seed}", source="sim"),
    )


#: The streaming tests' layout: k = 20, N = 10.
STREAM_LAYOUT = FeatureLayout(dof=2, window=20, horizon=10, dt=0.008)


def stream_episode(length: int, seed: int, name: str) -> Episode:
    """Smooth random sinusoids in STREAM_LAYOUT's sample period (the streaming tests)."""
    rng = np.random.default_rng(seed)
    t = np.arange(length) * STREAM_LAYOUT.dt
    f = rng.uniform(0.3, 0.9, 2)
    ph = rng.uniform(0, 6.28, 2)
    x = 0.15 * np.sin(2 * np.pi * f * t[:, None] + ph)
    xd = np.gradient(x, STREAM_LAYOUT.dt, axis=0)
    u = 3.0 * np.cos(2 * np.pi * f * t[:, None] + ph)
    nan = np.full((length, 2), np.nan)
    return Episode(t, x, xd, u, nan, x + 0.01, nan, EpisodeMeta(name))
