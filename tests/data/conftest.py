"""Fixtures for the data tests: synthetic CSV trial folders with known signals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from synth_logs import SIGNALS, T0, MakeTrial, signal, write_topic


@pytest.fixture
def make_trial() -> MakeTrial:
    """Factory writing a synthetic trial folder.

    Arguments of the returned function:
        folder: Trial folder to create.
        n: Pose samples.
        dt: Nominal period (s).
        jitter: Uniform timing jitter (s) added to every topic's own stamps (seeded).
        drop: {file: [row indices to remove]} -- lost samples.
        lag: {file: receive lag (s)} added to the receive time ``Time`` only.
        seed: Jitter seed.

    Header stamps of the non-pose topics are their own jittered times (not the pose's), so
    alignment has to interpolate.
    """

    def _make(
        folder: Path,
        *,
        n: int = 200,
        dt: float = 0.008,
        jitter: float = 0.0,
        drop: dict[str, list[int]] | None = None,
        lag: dict[str, float] | None = None,
        seed: int = 0,
    ) -> Path:
        rng = np.random.default_rng(seed)
        folder.mkdir(parents=True, exist_ok=True)
        for file, fields in SIGNALS.items():
            t_rel = np.arange(n) * dt + rng.uniform(-jitter, jitter, n)
            keep = np.setdiff1d(np.arange(n), (drop or {}).get(file, []))
            t_rel = t_rel[keep]
            cols = {c: signal(file, c, t_rel) for c in fields}
            t_abs = T0 + t_rel
            write_topic(folder / file, t_abs + (lag or {}).get(file, 0.0), t_abs, cols)
        return folder

    return _make
