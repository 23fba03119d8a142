"""Predicted horizons along an executed path (Fig. 6-7), and their ``.npz`` files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from phri_intent.data.episode import Episode
from phri_intent.data.windows import make_windows
from phri_intent.predict.base import Predictor


def horizon_trace(
    predictor: Predictor, episode: Episode, *, every: int = 10
) -> dict[str, np.ndarray]:
    """Predicted horizons drawn along an executed path (Fig. 6-7).

    Returns:
        ``x`` (T, dof) executed path, ``x_ref_r`` (T, dof), ``x_ref_h`` (T, dof),
        ``steps`` (n,), ``pred`` (n, N, dof).
    """
    w = make_windows([episode], predictor.layout, stride=every)
    pred = predictor.predict(w.features, w.ref_future)
    return {
        "x": episode.x,
        "x_ref_r": episode.x_ref_r,
        "x_ref_h": episode.x_ref_h,
        "steps": w.step,
        "pred": pred,
    }


def save_trace(path: Path, trace: dict[str, np.ndarray]) -> None:
    """Write a trace (:func:`horizon_trace`) as ``.npz`` atomically.

    The report reads it back (:func:`phri_intent.report.render.load_trace`).
    """
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez_compressed(tmp, **trace)  # type: ignore[arg-type]
    tmp.replace(path)
