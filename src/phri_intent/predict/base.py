"""The one predictor interface, shared by the learned model and every baseline."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout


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
