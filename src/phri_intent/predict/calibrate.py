"""Per-step shrinkage of a learned residual towards its physical base (beyond the paper).

A residual model forecasts ``base + r`` (``base``: a rollout such as the robot's impedance
model). Where the learned correction ``r`` does not help at step j, e.g. at the shortest
horizons, where the rollout is already sub-millimetre, the model should not do worse than
its base. :func:`calibrate_residual` fits, on validation windows the model was not trained
on, one weight per step by least squares,

    s_j = clip( sum (r_j . e_j) / sum |r_j|^2, 0, 1 ),   e_j = target_j - base_j,

over every window and axis, and returns the model with ``residual_gain = s``: on those
windows its squared error at each step is never above the base's (s_j = 0 *is* the base),
and never above the unweighted model's (s_j = 1 is a candidate of the fit).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch

from phri_intent.data.episode import Episode
from phri_intent.data.layout import Windows
from phri_intent.data.windows import make_windows, select_target
from phri_intent.metrics import HORIZONS, horizon_errors
from phri_intent.predict.ridge import RidgeResidual
from phri_intent.predict.window import LSTMPredictor, base_prediction


@dataclass(frozen=True)
class Calibration:
    """What :func:`calibrate_residual` found.

    Attributes:
        gain: (N,) the per-step weights in [0, 1].
        base_mm: ``{H: e_RMS}`` of the bare base on the windows (mm).
        raw_mm: ``{H: e_RMS}`` of the model without weights (mm).
        calibrated_mm: ``{H: e_RMS}`` of the weighted model (mm).
    """

    gain: np.ndarray
    base_mm: dict[int, float]
    raw_mm: dict[int, float]
    calibrated_mm: dict[int, float]


def has_residual(predictor: object) -> bool:
    """True for the models :func:`calibrate_residual` takes: residual LSTMs and ridge models."""
    if isinstance(predictor, RidgeResidual):
        return True
    return isinstance(predictor, LSTMPredictor) and predictor.config.output == "residual"


def _base(predictor: LSTMPredictor | RidgeResidual, features: np.ndarray) -> np.ndarray:
    cfg = (
        predictor.config
        if isinstance(predictor, LSTMPredictor)
        else predictor.config.model_config()
    )
    if cfg.output != "residual":
        raise ValueError(
            f"{predictor.name}: only a residual model (output = 'residual') has a base to "
            f"shrink towards, got output = {cfg.output!r}"
        )
    ft = torch.as_tensor(np.asarray(features, dtype=np.float32))
    with torch.no_grad():
        return base_prediction(ft, predictor.layout, cfg).numpy().astype(np.float64)


def with_residual_gain(
    predictor: LSTMPredictor | RidgeResidual, gain: np.ndarray | tuple[float, ...]
) -> LSTMPredictor | RidgeResidual:
    """A copy of ``predictor`` whose residual is weighted per step by ``gain`` (N,)."""
    g = tuple(float(v) for v in np.asarray(gain, dtype=np.float64).ravel())
    if isinstance(predictor, RidgeResidual):
        return RidgeResidual(
            replace(predictor.config, residual_gain=g),
            predictor.layout,
            predictor.normalizer,
            predictor.weight,
            predictor.bounds,
            name=predictor.name,
            provenance=dict(predictor.provenance),
        )
    out = LSTMPredictor(
        replace(predictor.config, residual_gain=g),
        predictor.layout,
        predictor.normalizer,
        name=predictor.name,
        provenance=dict(predictor.provenance),
    )
    out.module.load_state_dict(predictor.module.state_dict(), strict=True)
    out.module.eval()
    return out


def calibrate_residual(
    predictor: LSTMPredictor | RidgeResidual, windows: Windows
) -> tuple[Any, Calibration]:
    """Fit the per-step weights on ``windows`` (validation data) and apply them.

    Args:
        predictor: A residual LSTM+FC or ridge model (its own weights are not changed).
        windows: Validation windows, not used in the model's training.

    Returns:
        ``(model, calibration)``: the weighted copy and the fitted weights with the errors
        of the base, the raw model and the weighted one on ``windows``.

    Raises:
        ValueError: No windows, or a model without a residual base.
    """
    if len(windows) == 0:
        raise ValueError("calibrate_residual: no validation windows")
    raw_model = with_residual_gain(predictor, ())
    base = _base(predictor, windows.features)
    pred = raw_model.predict(windows.features)
    r = pred - base
    e = windows.target - base
    num = np.einsum("wnd,wnd->n", r, e)
    den = np.einsum("wnd,wnd->n", r, r)
    gain = np.clip(np.divide(num, den, out=np.zeros_like(num), where=den > 0), 0.0, 1.0)
    model = with_residual_gain(predictor, gain)
    horizons = tuple(h for h in HORIZONS if h <= predictor.layout.horizon)

    def mm(p: np.ndarray) -> dict[int, float]:
        return {h: v[0] * 1000.0 for h, v in horizon_errors(p, windows.target, horizons).items()}

    weighted = base + gain[None, :, None] * r  # what ``model`` forecasts, without a second pass
    return model, Calibration(gain, mm(base), mm(pred), mm(weighted))


def calibrate_on_episodes(
    predictor: Any, val_episodes: Sequence[Episode], *, stride: int = 2
) -> tuple[Any, Calibration | None]:
    """:func:`calibrate_residual` on the windows of validation episodes.

    How ``train`` and ``finetune`` calibrate by default.

    Args:
        predictor: Any predictor; only residual LSTM+FC and ridge models are calibrated.
        val_episodes: Validation episodes, unseen in training.
        stride: Step between the calibration windows (samples); every 2nd by default.

    Returns:
        ``(model, calibration)``; ``(predictor, None)``, unchanged, without a residual or a
        validation window.
    """
    if not val_episodes or not has_residual(predictor):
        return predictor, None
    windows = make_windows(val_episodes, predictor.layout, stride=stride)
    if len(windows) == 0:
        return predictor, None
    # scored against what the model forecasts: the path, or the intention (issue 26)
    target = getattr(predictor.config, "target", "path")
    return calibrate_residual(predictor, select_target(windows, target, val_episodes))
