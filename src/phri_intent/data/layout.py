"""Feature layout of the predictor's input windows and the window batch structure.

The paper's input (II-B) is, for each of the last k samples: position, velocity, human
force and nominal robot reference, i.e. ``4 * dof`` features (8 for 2 DoF, 24 for 6 DoF),
in this order. The target is the measured position at T+1..T+N (eq. 14 compares with
measured poses).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from phri_intent.data.episode import axis_names

#: Feature groups, in order, with their unit.
GROUPS: tuple[tuple[str, str], ...] = (("x", "m"), ("xd", "m/s"), ("u_h", "N"), ("x_ref_r", "m"))


@dataclass(frozen=True)
class FeatureLayout:
    """Which features sit in which column of a window.

    Attributes:
        dof: Cartesian degrees of freedom.
        window: k, past samples per window (the paper: 125, 1 s).
        horizon: N, predicted future samples (the paper: 50, 0.4 s).
        dt: Nominal sample period (s).
    """

    dof: int = 2
    window: int = 125
    horizon: int = 50
    dt: float = 0.008

    def __post_init__(self) -> None:
        axis_names(self.dof)  # validates dof
        if self.window < 2:
            raise ValueError(f"window (k) must be >= 2 samples, got {self.window}")
        if self.horizon < 1:
            raise ValueError(f"horizon (N) must be >= 1 sample, got {self.horizon}")
        if not self.dt > 0:
            raise ValueError(f"dt must be positive, got {self.dt}")

    @property
    def n_features(self) -> int:
        """Features per sample: 4 * dof."""
        return 4 * self.dof

    @property
    def names(self) -> tuple[str, ...]:
        """Column names, e.g. ``('x', 'y', 'xd_x', 'xd_y', 'u_h_x', ...)``."""
        axes = axis_names(self.dof)
        out: list[str] = []
        for group, _ in GROUPS:
            out.extend(a if group == "x" else f"{group}_{a}" for a in axes)
        return tuple(out)

    def group(self, name: str) -> slice:
        """Column slice of one feature group (``x``, ``xd``, ``u_h``, ``x_ref_r``)."""
        for i, (g, _) in enumerate(GROUPS):
            if g == name:
                return slice(i * self.dof, (i + 1) * self.dof)
        raise KeyError(f"unknown feature group {name!r}; allowed: {[g for g, _ in GROUPS]}")

    def to_dict(self) -> dict[str, float | int]:
        """Plain dict for checkpoints."""
        return {"dof": self.dof, "window": self.window, "horizon": self.horizon, "dt": self.dt}

    @classmethod
    def from_dict(cls, d: dict[str, float | int]) -> FeatureLayout:
        """Inverse of :meth:`to_dict`."""
        return cls(
            dof=int(d["dof"]), window=int(d["window"]), horizon=int(d["horizon"]), dt=float(d["dt"])
        )


@dataclass(frozen=True, eq=False)
class Windows:
    """A batch of input windows with their targets.

    Attributes:
        features: (M, k, 4*dof) float32, columns as :attr:`FeatureLayout.names`.
        target: (M, N, dof) measured future positions x_{T+1..T+N} (m).
        ref_future: (M, N, dof) nominal robot reference at T+1..T+N (m); the robot plans it,
            so it is known ahead (used by the ``nominal`` baseline).
        intent_future: (M, N, dof) ground-truth human intention at T+1..T+N (m); NaN for
            real recordings.
        episode: (M,) int index of the episode each window comes from.
        step: (M,) int index T of the window's last sample inside its episode.
        layout: The feature layout.
    """

    features: np.ndarray
    target: np.ndarray
    ref_future: np.ndarray
    intent_future: np.ndarray
    episode: np.ndarray
    step: np.ndarray
    layout: FeatureLayout

    def __len__(self) -> int:
        return int(self.features.shape[0])

    def subset(self, index: np.ndarray) -> Windows:
        """The windows selected by ``index`` (bool mask or integer array)."""
        return Windows(
            features=self.features[index],
            target=self.target[index],
            ref_future=self.ref_future[index],
            intent_future=self.intent_future[index],
            episode=self.episode[index],
            step=self.step[index],
            layout=self.layout,
        )
