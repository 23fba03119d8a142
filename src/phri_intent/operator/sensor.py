"""The F/T sensor at its own rate: sampled, then held into the control loop.

In every shared recording the human wrench repeats its previous value exactly on about
every fifth sample (20.0 % to 23.9 % of the samples per trial, the repeats 5 samples =
40 ms apart): a sensor at about 100 Hz whose latest sample the 125 Hz loop reads, so that
one loop period in five sees no new sample (the beat of 125 Hz and 100 Hz is 25 Hz).
:func:`fresh_samples` gives, per loop step, whether a new sensor sample has arrived since
the previous step; the operator model
(:class:`~phri_intent.operator.arm.OperatorBatch`, ``SubjectProfile.sensor_rate_hz``)
holds its measured force on the other steps. :func:`repeat_stats` measures the
repeated samples of a force series, the same way on simulated and recorded episodes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def fresh_samples(n: int, dt: float, rate_hz: float) -> np.ndarray:
    """(n,) True where the loop step sees a new sensor sample (step 0 always does).

    The sensor samples at ``k / rate_hz`` (k = 0, 1, ...) and the loop reads its latest
    sample at ``i * dt``. A step sees a new one when the count of samples taken by then
    grows. ``rate_hz`` 0 (or at least the loop rate): every step is fresh.

    Args:
        n: Loop steps.
        dt: Loop period (s).
        rate_hz: Sensor rate (Hz, >= 0).
    """
    if not (math.isfinite(rate_hz) and rate_hz >= 0):
        raise ValueError(f"rate_hz must be a rate >= 0 Hz, got {rate_hz!r}")
    fresh = np.ones(n, dtype=bool)
    if rate_hz == 0 or rate_hz * dt >= 1.0:
        return fresh
    # samples taken by t_i = i * dt: floor(t_i * rate) + 1 (the 1e-9 absorbs rounding)
    taken = np.floor(np.arange(n) * dt * rate_hz + 1e-9).astype(np.int64)
    fresh[1:] = taken[1:] != taken[:-1]
    return fresh


@dataclass(frozen=True)
class RepeatStats:
    """Exact repeats of a force series.

    Attributes:
        fraction: Repeated samples / samples after the first (a sample is repeated when
            every axis equals the previous sample's exactly).
        n_samples: Samples compared (T - 1).
        period_samples: The most common distance between repeats (samples), or 0.
        period_share: Share of the distances that equal ``period_samples``.
    """

    fraction: float
    n_samples: int
    period_samples: int
    period_share: float


def repeat_stats(u: np.ndarray, *, in_contact: bool = False) -> RepeatStats:
    """Repeated samples of a (T, d) force series (see :class:`RepeatStats`).

    Args:
        u: (T, d) forces (N).
        in_contact: Compare only pairs of samples that both have a non-zero axis, leaving
            out the stretches of exactly 0 N (nobody touching: before the grasp in the
            simulator, inside the upstream deadband in the recordings), which repeat
            whatever the sensor's rate.
    """
    u = np.asarray(u, dtype=np.float64)
    if u.ndim != 2 or u.shape[0] < 2:
        raise ValueError(f"u must have shape (T >= 2, d), got {u.shape}")
    rep = np.all(u[1:] == u[:-1], axis=1)
    if in_contact:
        touched = np.any(u != 0, axis=1)
        rep = rep[touched[1:] & touched[:-1]]
        if rep.size == 0:
            return RepeatStats(0.0, 0, 0, 0.0)
    gaps = np.diff(np.flatnonzero(rep))
    if gaps.size:
        vals, counts = np.unique(gaps, return_counts=True)
        j = int(np.argmax(counts))
        period, share = int(vals[j]), float(counts[j] / gaps.size)
    else:
        period, share = 0, 0.0
    return RepeatStats(float(rep.mean()), int(rep.size), period, share)


__all__ = ["RepeatStats", "fresh_samples", "repeat_stats"]
