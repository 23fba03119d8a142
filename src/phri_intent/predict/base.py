"""The predictor interfaces, shared by the learned models and every baseline.

:class:`Predictor` is the one forecasting interface; :class:`StreamingPredictor` adds the
stateful ``reset`` / ``step`` API of the predictors that advance one sample at a time
(the streaming LSTM, the physical rollouts, their memory-wrapped and ONNX twins);
:func:`is_streaming` is the one test for it.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout

#: The forecast point (0-based; 19 is the paper's 20th, 0.16 s ahead at 8 ms) a point
#: controller (the CGT, IMP, MG) takes as the human reference x_ref_h: the one default of
#: every ``reference_index`` (simulator, controllers, runtime).
REFERENCE_INDEX = 19


@runtime_checkable
class Predictor(Protocol):
    """Forecasts the person's next N positions from the last k samples.

    Attributes:
        name: Short name used in tables (``lstm``, ``constant-velocity``, ...).
        layout: Window length, horizon, dof and sample period it works with.
    """

    name: str
    layout: FeatureLayout

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        """Forecast absolute future positions.

        Args:
            features: (B, k, 4*dof) windows in the layout's column order, SI units.
            ref_future: (B, N, dof) nominal robot reference at T+1..T+N (m), if known.
                Only predictors that use the robot's plan read it.

        Returns:
            (B, N, dof) predicted positions x_{T+1..T+N} (m), float64.
        """
        ...


@runtime_checkable
class StreamingPredictor(Predictor, Protocol):
    """A :class:`Predictor` that can also be fed one sample at a time, O(1) per step.

    ``reset(batch)`` starts ``batch`` new episodes; ``step(features_t)`` advances each by
    its current sample and forecasts its horizon. The forecast of ``step`` after the k
    samples of a window equals :meth:`Predictor.predict` on that window for the predictors
    whose ``predict`` starts from a fresh state (the streaming LSTM, the rollouts).
    """

    def reset(self, batch: int = 1) -> None:
        """Start ``batch`` new episodes: forget any state."""
        ...

    def step(self, features_t: np.ndarray) -> np.ndarray:
        """(B, 4*dof) current samples -> (B, N, dof) predicted positions (m), float64."""
        ...


def is_streaming(predictor: object) -> bool:
    """True for predictors with the stateful ``reset(batch)`` / ``step(features_t)`` API."""
    return isinstance(predictor, StreamingPredictor)


@runtime_checkable
class EpisodeAware(Protocol):
    """A predictor that specialises itself to the episode it forecasts.

    The ``impedance`` rollout uses the robot an episode was recorded with (its metadata's
    M and C) where the episode stores one; evaluation asks for that specialisation per
    episode, so every robot of a randomised dataset is rolled out with its own impedance.
    """

    def for_episode(self, ep: Episode) -> Predictor:
        """The predictor to use on ``ep`` (``self`` when nothing differs)."""
        ...


def for_episode(predictor: Predictor, ep: Episode) -> Predictor:
    """``predictor.for_episode(ep)`` for an :class:`EpisodeAware` predictor, else itself."""
    return predictor.for_episode(ep) if isinstance(predictor, EpisodeAware) else predictor


def check_windows(
    name: str, layout: FeatureLayout, features: np.ndarray, dtype: type | None = None
) -> np.ndarray:
    """``features`` as an array of (B, k, 4*dof) windows (of ``dtype``; None: its own).

    The one input check of every predictor's ``predict``.

    Raises:
        ValueError: Another shape; the message names the predictor ``name``.
    """
    features = np.asarray(features, dtype=dtype)
    k, f = layout.window, layout.n_features
    if features.ndim != 3 or features.shape[1:] != (k, f):
        raise ValueError(f"{name}: features must have shape (B, {k}, {f}), got {features.shape}")
    return features


def count_parameters(module: object, *, trainable_only: bool = False) -> int:
    """Number of (trainable) weights of a torch module."""
    params = module.parameters()  # type: ignore[attr-defined]
    return sum(p.numel() for p in params if p.requires_grad or not trainable_only)
