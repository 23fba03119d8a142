"""Synthetic real-like trials for the sim-to-real tests."""

from __future__ import annotations

import numpy as np

from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.data.layout import FeatureLayout

TINY = FeatureLayout(dof=2, window=16, horizon=50, dt=0.008)

TINY_PRESET = (
    "[model]\nhidden = 8\nlayers = 1\nfc = [8]\n\n"
    "[train]\nepochs = 2\nbatch_size = 32\nlr = 3e-3\nstride = 2\nseed = 0\n"
)


def synthetic_trial(name: str, subject: str, n: int = 300, seed: int = 0) -> Episode:
    """A wobbly planar motion with a force that leads it (enough to learn something)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.008
    phase = rng.uniform(0, 2 * np.pi)
    x = np.stack([0.1 * np.sin(2 * t + phase), 0.05 * np.cos(3 * t + phase)], axis=1)
    xd = np.gradient(x, t, axis=0)
    return Episode(
        t=t,
        x=x,
        xd=xd,
        u_h=10.0 * np.roll(xd, -5, axis=0),
        u_r=np.full_like(x, np.nan),
        x_ref_r=x + 0.01,
        x_ref_h=np.full_like(x, np.nan),
        meta=EpisodeMeta(episode_id=name, subject=subject, source="csv"),
    )
