"""Shared test fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from phri_intent.data.episode import Episode, EpisodeMeta

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def real_data_dir() -> Path:
    """The real UR5 recordings (``<shared data>/real``), or skip when they are absent.

    The shared data folder is ``$PHRI_SHARED_DATA`` if set, else ``<repo>/../shared/data``.
    """
    root = Path(os.environ.get("PHRI_SHARED_DATA", REPO.parent / "shared" / "data"))
    real = root / "real"
    if not real.is_dir():
        pytest.skip(
            f"real recordings not found at {real} (set PHRI_SHARED_DATA to the shared data "
            "folder holding real/<subject>/trial_N)"
        )
    return real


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
    """Factory of seeded synthetic episodes (:func:`synthetic_episode`)."""
    return synthetic_episode
