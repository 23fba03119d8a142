"""The affine input / target normalisation every learned predictor stores with its weights."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

#: Smallest spread a normalised column may have; a constant column is only centred.
MIN_STD = 1e-8


@dataclass(frozen=True, eq=False)
class Normalizer:
    """Affine normalisation of the model's (transformed) inputs and targets.

    Fitted on training windows only; stored with the model and never refitted when a model
    is fine-tuned or trained further.

    Attributes:
        input_mean: (4*dof,) mean of each transformed input column (SI units).
        input_std: (4*dof,) spread of each transformed input column.
        target_mean: (dof,) mean of the transformed target per axis (m).
        target_std: (dof,) spread of the transformed target per axis (m).
    """

    input_mean: np.ndarray
    input_std: np.ndarray
    target_mean: np.ndarray
    target_std: np.ndarray

    def __post_init__(self) -> None:
        for name in ("input_mean", "input_std", "target_mean", "target_std"):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.ndim != 1 or not np.all(np.isfinite(a)):
                raise ValueError(f"normalizer.{name} must be a finite 1-D array, got {a!r}")
            if name.endswith("std") and np.any(a <= 0):
                raise ValueError(f"normalizer.{name} must be positive, got {a!r}")
            object.__setattr__(self, name, a)
        if self.input_mean.shape != self.input_std.shape:
            raise ValueError("normalizer: input_mean and input_std must have the same length")
        if self.target_mean.shape != self.target_std.shape:
            raise ValueError("normalizer: target_mean and target_std must have the same length")
        if self.input_mean.size != 4 * self.target_mean.size:
            raise ValueError(
                f"normalizer: {self.input_mean.size} input columns for {self.target_mean.size} "
                "dof; expected 4 * dof"
            )

    @classmethod
    def identity(cls, dof: int) -> Normalizer:
        """No-op normaliser (zero mean, unit spread), for tests and untrained models."""
        return cls(np.zeros(4 * dof), np.ones(4 * dof), np.zeros(dof), np.ones(dof))

    def to_dict(self) -> dict[str, list[float]]:
        """Plain lists of floats (safe for ``torch.load(weights_only=True)``)."""
        return {
            "input_mean": [float(v) for v in self.input_mean],
            "input_std": [float(v) for v in self.input_std],
            "target_mean": [float(v) for v in self.target_mean],
            "target_std": [float(v) for v in self.target_std],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Normalizer:
        """Inverse of :meth:`to_dict`; raises ValueError naming a missing or bad key."""
        keys = ("input_mean", "input_std", "target_mean", "target_std")
        missing = [k for k in keys if k not in d]
        if missing:
            raise ValueError(f"normalizer: missing key(s) {missing}")
        unknown = sorted(set(d) - set(keys))
        if unknown:
            raise ValueError(f"normalizer: unknown key(s) {unknown}")
        return cls(*(np.asarray(d[k], dtype=np.float64) for k in keys))

    @classmethod
    def fitted(
        cls,
        input_mean: np.ndarray,
        input_std: np.ndarray,
        target_mean: np.ndarray,
        target_std: np.ndarray,
    ) -> Normalizer:
        """The normaliser of fitted statistics, each spread floored at :data:`MIN_STD`.

        A column whose spread is not above the floor (a constant column) gets spread 1: it
        is only centred.
        """
        input_std = np.where(input_std > MIN_STD, input_std, 1.0)
        target_std = np.where(target_std > MIN_STD, target_std, 1.0)
        return cls(input_mean, input_std, target_mean, target_std)
