"""Physical baselines behind the same :class:`~phri_intent.predict.base.Predictor` interface.

- ``hold``: the person stays where they are, ``x_T``.
- ``constant-velocity``: ``x_T + xd_T * j * dt`` (j = 1..N); very strong at short horizons.
- ``nominal``: the paper's "no model" case (II-C): the robot takes its own plan as the
  person's, shifted to the current position: ``x_T + x_ref_r[T+j] - x_ref_r[T]``.

Also :func:`intention_errors`, scoring any forecast against the ground-truth intention
that simulated episodes carry.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from phri_intent.data.layout import FeatureLayout, Windows
from phri_intent.metrics import HORIZONS, horizon_errors
from phri_intent.predict.base import Predictor

#: Names accepted by :func:`make_baseline`.
BASELINES: tuple[str, ...] = ("hold", "constant-velocity", "nominal")


def _check_features(name: str, layout: FeatureLayout, features: np.ndarray) -> np.ndarray:
    features = np.asarray(features, dtype=np.float64)
    k, f = layout.window, layout.n_features
    if features.ndim != 3 or features.shape[1:] != (k, f):
        raise ValueError(f"{name}: features must have shape (B, {k}, {f}), got {features.shape}")
    return features


class HoldPosition:
    """Predicts that the person holds the current position x_T."""

    def __init__(self, layout: FeatureLayout):
        self.name = "hold"
        self.layout = layout

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        """(B, k, 4*dof) windows -> (B, N, dof) positions, all equal to x_T (m)."""
        features = _check_features(self.name, self.layout, features)
        x_t = features[:, -1, self.layout.group("x")]  # (B, d)
        return np.repeat(x_t[:, None, :], self.layout.horizon, axis=1)


class ConstantVelocity:
    """Extrapolates the current velocity: ``x_T + xd_T * j * dt``."""

    def __init__(self, layout: FeatureLayout):
        self.name = "constant-velocity"
        self.layout = layout

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        """(B, k, 4*dof) windows -> (B, N, dof) extrapolated positions (m)."""
        features = _check_features(self.name, self.layout, features)
        x_t = features[:, -1, self.layout.group("x")]  # (B, d)
        xd_t = features[:, -1, self.layout.group("xd")]  # (B, d) m/s
        steps = np.arange(1, self.layout.horizon + 1) * self.layout.dt  # (N,) s
        return x_t[:, None, :] + xd_t[:, None, :] * steps[None, :, None]


class NominalReference:
    """The paper's "no model" forecast: the robot's plan, shifted to the current position.

    ``x_T + x_ref_r[T+j] - x_ref_r[T]``. Without ``ref_future`` the plan's last step
    ``x_ref_r[T] - x_ref_r[T-1]`` is extrapolated instead.
    """

    def __init__(self, layout: FeatureLayout):
        self.name = "nominal"
        self.layout = layout

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        """(B, k, 4*dof) windows (+ (B, N, dof) future plan) -> (B, N, dof) positions (m)."""
        features = _check_features(self.name, self.layout, features)
        n, d = self.layout.horizon, self.layout.dof
        x_t = features[:, -1, self.layout.group("x")]  # (B, d)
        ref = features[:, :, self.layout.group("x_ref_r")]  # (B, k, d)
        ref_t = ref[:, -1, :]
        if ref_future is None:
            step = ref[:, -1, :] - ref[:, -2, :]  # (B, d) plan motion per sample
            future = ref_t[:, None, :] + step[:, None, :] * np.arange(1, n + 1)[None, :, None]
        else:
            future = np.asarray(ref_future, dtype=np.float64)
            if future.shape != (features.shape[0], n, d):
                raise ValueError(
                    f"{self.name}: ref_future must have shape ({features.shape[0]}, {n}, {d}), "
                    f"got {future.shape}"
                )
        return x_t[:, None, :] + future - ref_t[:, None, :]


def make_baseline(name: str, layout: FeatureLayout) -> Predictor:
    """A baseline by name: ``hold``, ``constant-velocity`` or ``nominal``."""
    if name == "hold":
        return HoldPosition(layout)
    if name == "constant-velocity":
        return ConstantVelocity(layout)
    if name == "nominal":
        return NominalReference(layout)
    raise ValueError(f"unknown baseline {name!r}; allowed: {list(BASELINES)}")


def intention_errors(
    predictor: Predictor, windows: Windows, horizons: Sequence[int] = HORIZONS
) -> dict[int, tuple[float, float]]:
    """Score a predictor against the ground-truth intention (simulated data only).

    Args:
        predictor: Any predictor.
        windows: Windows whose ``intent_future`` is finite (simulated episodes).
        horizons: Horizons H (samples) to score.

    Returns:
        ``{H: (e_rms, e_max)}`` of the forecast against ``intent_future`` (m), pooled over
        the windows given.

    Raises:
        ValueError: The windows carry no ground-truth intention (real recordings).
    """
    if len(windows) == 0:
        raise ValueError("no windows to score")
    if not np.all(np.isfinite(windows.intent_future)):
        raise ValueError(
            "windows have no ground-truth intention (intent_future is NaN); only simulated "
            "episodes can be scored against the intention"
        )
    pred = predictor.predict(windows.features, windows.ref_future)
    return horizon_errors(pred, windows.intent_future, horizons)
