"""The one predictor interface, shared by the learned model and every baseline."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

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
