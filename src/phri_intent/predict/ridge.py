"""A linear residual over a physical rollout: the cheapest learned predictor (beyond the paper).

Ridge regression of the N future positions minus a rollout (by default the robot's own
impedance model, :class:`~phri_intent.predict.baselines.PhysicalRollout`) on a short,
subsampled history of the window: the last ``history`` samples, every ``every``-th, of
position relative to x_T, velocity, human force and nominal reference relative to x_T
(the window model's relative inputs, :func:`~phri_intent.predict.window.transform_inputs`),
each column scaled by the same :class:`~phri_intent.predict.normalizer.Normalizer` the LSTM
uses. It is fitted in closed form (``scipy.linalg.solve`` of the regularised normal
equations) in seconds, and a zero weight matrix *is* the rollout: the floor every deeper
model must clear.

Saved as a checkpoint of its own kind, ``ridge`` (see :mod:`phri_intent.predict.checkpoint`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np
import scipy.linalg
import torch

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout, Windows
from phri_intent.data.windows import make_windows
from phri_intent.deprecation import renamed_keywords
from phri_intent.metrics import HORIZONS, horizon_errors
from phri_intent.predict.base import check_windows
from phri_intent.predict.baselines import ACC_SAMPLES, ROLLOUTS
from phri_intent.predict.checkpoint import checkpoint_payload
from phri_intent.predict.config import ConfigDict, ModelConfig
from phri_intent.predict.normalizer import Normalizer
from phri_intent.predict.window import base_prediction, fit_normalizer
from phri_intent.predict.window import transform_inputs as _transform_inputs
from phri_intent.robot import PAPER_DAMPING, PAPER_MASS
from phri_intent.validation import integer_in, positive_number

#: Ridge weights (per training sample) tried by :func:`fit_ridge` when validation windows are
#: given; the one with the lowest validation e_RMS at the horizon N is kept.
ALPHAS: tuple[float, ...] = (1e-4, 1e-3, 1e-2, 1e-1)


@dataclass(frozen=True)
class RidgeConfig(ConfigDict):
    """The linear residual model.

    Attributes:
        base: Rollout the residual is taken over (``impedance``, ``constant-velocity``,
            ``constant-acceleration`` or ``hold``).
        history: Past samples read (the last ``history`` of the window, <= k).
        every: Subsampling of that history (samples); ``history / every`` samples are read.
        alpha: Ridge weight per training sample (dimensionless: columns are normalised).
        base_mass: Inertia of the ``impedance`` base (kg).
        base_damping: Damping of the ``impedance`` base (Ns/m).
        acc_samples: Samples of the rollout's acceleration estimate.
        residual_gain: Per-step weights in [0, 1] on the correction (N values; empty: 1),
            see :func:`phri_intent.predict.calibrate.calibrate_residual`.
    """

    _where: ClassVar[str] = "ridge config"
    _tuple_fields: ClassVar[tuple[str, ...]] = ("residual_gain",)

    base: str = "impedance"
    history: int = 50
    every: int = 5
    alpha: float = 1e-3
    base_mass: float = PAPER_MASS
    base_damping: float = PAPER_DAMPING
    acc_samples: int = ACC_SAMPLES
    residual_gain: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        gain = tuple(float(g) for g in self.residual_gain)
        if not all(0.0 <= g <= 1.0 for g in gain):
            raise ValueError(f"ridge.residual_gain must hold values in [0, 1], got {list(gain)!r}")
        object.__setattr__(self, "residual_gain", gain)
        if self.base not in ROLLOUTS:
            raise ValueError(f"ridge.base must be one of {list(ROLLOUTS)}, got {self.base!r}")
        for name in ("history", "every", "acc_samples"):
            integer_in(f"ridge.{name}", getattr(self, name), 1)
        if self.every > self.history:
            raise ValueError(f"ridge.every ({self.every}) must not exceed history ({self.history})")
        for name in ("alpha", "base_mass", "base_damping"):
            object.__setattr__(self, name, positive_number(f"ridge.{name}", getattr(self, name)))

    def model_config(self) -> ModelConfig:
        """The window-model config with this one's frames and base (shared transforms)."""
        return ModelConfig(
            output="residual",
            base=self.base,
            inputs="relative",
            ref_origin="x_T",
            base_mass=self.base_mass,
            base_damping=self.base_damping,
            acc_samples=self.acc_samples,
        )

    def check_layout(self, layout: FeatureLayout) -> None:
        """ValueError unless the window holds the history and the rollout's samples."""
        if self.history > layout.window:
            raise ValueError(
                f"ridge.history ({self.history}) exceeds the window k = {layout.window}"
            )
        if self.acc_samples >= layout.window:
            raise ValueError(
                f"ridge.acc_samples ({self.acc_samples}) must be < the window k = {layout.window}"
            )


def _design(
    features: np.ndarray, layout: FeatureLayout, config: RidgeConfig, normalizer: Normalizer
) -> tuple[np.ndarray, torch.Tensor]:
    """(B, k, 4d) windows -> design matrix (B, P) and the rollout (B, N, d) as a tensor."""
    ft = torch.as_tensor(np.asarray(features, dtype=np.float64))
    mcfg = config.model_config()
    z = _transform_inputs(ft, layout, mcfg).numpy()  # (B, k, 4d)
    z = (z - normalizer.input_mean) / normalizer.input_std
    k = layout.window
    idx = np.arange(k - config.history + config.every - 1, k, config.every)  # ends at k - 1
    b = z.shape[0]
    x = np.concatenate([z[:, idx, :].reshape(b, -1), np.ones((b, 1))], axis=1)
    return x, base_prediction(ft, layout, mcfg)


class RidgeResidual:
    """Rollout + a ridge-regressed correction, behind the ``Predictor`` protocol.

    Attributes:
        name: Name used in tables (``ridge`` unless given).
        layout: Feature layout.
        config: The model's config.
        normalizer: Column scaling of the inputs and targets (fitted on training windows).
        weight: (P, N * dof) regression weights in normalised units; zero is the rollout.
        bounds: (2, P) lowest and highest value of each design column over the training
            windows; inputs are clipped into them, so a person who pushes harder or strays
            further than anyone in training gets the correction of the nearest trained
            state, not a linear extrapolation of it (without the clip, the residual fitted on
            davide's trials is 4 times the rollout's error on adriano's).
        provenance: How it was fitted (stored in checkpoints).
    """

    kind = "ridge"

    def __init__(
        self,
        config: RidgeConfig,
        layout: FeatureLayout,
        normalizer: Normalizer,
        weight: np.ndarray | None = None,
        bounds: np.ndarray | None = None,
        *,
        name: str = "ridge",
        provenance: dict[str, Any] | None = None,
    ) -> None:
        config.check_layout(layout)
        self.name = name
        self.layout = layout
        self.config = config
        self.normalizer = normalizer
        p = len(range(config.every - 1, config.history, config.every)) * layout.n_features + 1
        shape = (p, layout.horizon * layout.dof)
        w = np.zeros(shape) if weight is None else np.asarray(weight, dtype=np.float64)
        if w.shape != shape:
            raise ValueError(f"{name}: weight must have shape {shape}, got {w.shape}")
        if not np.all(np.isfinite(w)):
            raise ValueError(f"{name}: weight has non-finite values")
        if config.residual_gain and len(config.residual_gain) != layout.horizon:
            raise ValueError(
                f"{name}: residual_gain has {len(config.residual_gain)} values for a horizon "
                f"of N = {layout.horizon}"
            )
        self._gain = (
            np.asarray(config.residual_gain)[None, :, None] if config.residual_gain else None
        )
        if bounds is None:
            bnd = np.stack([np.full(p, -1e300), np.full(p, 1e300)])  # finite: no clip
        else:
            bnd = np.asarray(bounds, dtype=np.float64)
        if bnd.shape != (2, p) or np.any(np.isnan(bnd)) or np.any(bnd[0] > bnd[1]):
            raise ValueError(f"{name}: bounds must be (2, {p}) with low <= high, got {bnd.shape}")
        self.weight = w
        self.bounds = bnd
        self.provenance: dict[str, Any] = dict(provenance or {})

    def predict(
        self, features: np.ndarray, ref_future: np.ndarray | None = None, *, batch: int = 8192
    ) -> np.ndarray:
        """(B, k, 4*dof) windows -> (B, N, dof) forecast positions (m), float64."""
        del ref_future
        features = check_windows(self.name, self.layout, features, np.float64)
        n, d = self.layout.horizon, self.layout.dof
        out = np.empty((features.shape[0], n, d))
        for i in range(0, features.shape[0], batch):
            x, base = _design(features[i : i + batch], self.layout, self.config, self.normalizer)
            x = np.clip(x, self.bounds[0], self.bounds[1])
            y = (x @ self.weight).reshape(-1, n, d) * self.normalizer.target_std
            y = y + self.normalizer.target_mean
            out[i : i + batch] = base.numpy() + (y if self._gain is None else y * self._gain)
        return out

    def to_checkpoint(self) -> dict[str, Any]:
        """The checkpoint payload (kind ``ridge``), see :mod:`.checkpoint`."""
        return checkpoint_payload(
            kind=self.kind,
            config_dict=self.config.to_dict(),
            state_dict={
                "weight": torch.as_tensor(self.weight),
                "bounds": torch.as_tensor(self.bounds),
            },
            normalizer_dict=self.normalizer.to_dict(),
            layout=self.layout,
            extra={"name": self.name, "provenance": self.provenance},
        )

    @classmethod
    def from_checkpoint_dict(cls, d: dict[str, Any]) -> RidgeResidual:
        """Rebuild from a validated checkpoint payload."""
        config = RidgeConfig.from_dict(d["config"])
        state = d["state_dict"]
        if set(state) != {"weight", "bounds"}:
            raise ValueError(
                f"ridge state_dict must hold exactly 'weight' and 'bounds', got {sorted(state)}"
            )
        extra = d.get("extra") or {}
        return cls(
            config,
            FeatureLayout.from_dict(d["layout"]),
            Normalizer.from_dict(d["normalizer"]),
            state["weight"].numpy().astype(np.float64),
            state["bounds"].numpy().astype(np.float64),
            name=str(extra.get("name", "ridge")),
            provenance=dict(extra.get("provenance") or {}),
        )


@dataclass(frozen=True)
class RidgeFit:
    """What :func:`fit_ridge` returns.

    Attributes:
        predictor: The fitted model (the alpha with the lowest validation error).
        val_e_rms_mm: ``{alpha: validation e_RMS at H = N}`` (mm); empty without validation.
        base_val_e_rms_mm: ``{H: e_RMS}`` of the bare rollout on the validation windows (mm).
        val_horizons_mm: ``{H: e_RMS}`` of the kept model on the validation windows (mm).
    """

    predictor: RidgeResidual
    val_e_rms_mm: dict[float, float]
    base_val_e_rms_mm: dict[int, float]
    val_horizons_mm: dict[int, float]


def _windows(episodes: Sequence[Episode], layout: FeatureLayout, stride: int) -> Windows:
    w = make_windows(list(episodes), layout, stride=stride)
    if len(w) == 0:
        raise ValueError(f"no window of k + N = {layout.window + layout.horizon} samples")
    return w


@renamed_keywords(train="train_episodes", val="val_episodes", config="model_config")
def fit_ridge(
    train_episodes: Sequence[Episode] | Windows,
    val_episodes: Sequence[Episode] | Windows | None = None,
    *,
    model_config: RidgeConfig | None = None,
    layout: FeatureLayout | None = None,
    alphas: Sequence[float] | None = None,
    stride: int = 2,
    name: str = "ridge",
) -> RidgeFit:
    """Fit the linear residual in closed form.

    Args:
        train_episodes: Training episodes (or their windows; was ``train``).
        val_episodes: Validation episodes or windows (was ``val``); when given, each of
            ``alphas`` is fitted and the one with the lowest e_RMS at H = N on them is kept.
        model_config: Model config (None: the defaults; its ``alpha`` is used without
            validation; was ``config``).
        layout: Feature layout (None: the paper's, or the windows' own).
        alphas: Ridge weights to try with ``val`` (None: :data:`ALPHAS`).
        stride: Step between training windows (samples).
        name: The predictor's name.

    Returns:
        :class:`RidgeFit`.
    """
    train, val = train_episodes, val_episodes
    config = model_config or RidgeConfig()
    if isinstance(train, Windows):
        layout = layout or train.layout
        tw = train
    else:
        layout = layout or FeatureLayout()
        tw = _windows(train, layout, stride)
    config.check_layout(layout)
    mcfg = config.model_config()
    normalizer = fit_normalizer(tw.features, tw.target, layout, mcfg)
    x, base = _design(tw.features, layout, config, normalizer)
    y = ((tw.target - base.numpy() - normalizer.target_mean) / normalizer.target_std).reshape(
        len(tw), -1
    )
    bounds = np.stack([x.min(axis=0), x.max(axis=0)])
    gram, rhs = x.T @ x, x.T @ y
    eye = np.eye(gram.shape[0])

    def solve(alpha: float) -> np.ndarray:
        return scipy.linalg.solve(gram + alpha * len(x) * eye, rhs, assume_a="pos")

    provenance = {"trainer": "fit_ridge", "n_train_windows": len(tw), "stride": stride}
    if val is None:
        pred = RidgeResidual(
            config,
            layout,
            normalizer,
            solve(config.alpha),
            bounds,
            name=name,
            provenance=provenance,
        )
        return RidgeFit(pred, {}, {}, {})
    vw = val if isinstance(val, Windows) else _windows(val, layout, 1)
    n = layout.horizon
    horizons = tuple(sorted({h for h in HORIZONS if h <= n} | {n}))
    scores: dict[float, float] = {}
    best: RidgeResidual | None = None
    best_err = np.inf
    for alpha in alphas or ALPHAS:
        cfg = replace(config, alpha=float(alpha))
        cand = RidgeResidual(cfg, layout, normalizer, solve(float(alpha)), bounds, name=name)
        err = horizon_errors(cand.predict(vw.features), vw.target, (n,))[n][0] * 1000.0
        scores[float(alpha)] = err
        if err < best_err:
            best, best_err = cand, err
    if best is None:
        raise ValueError("fit_ridge: no alpha to try")
    best.provenance = {**provenance, "val_e_rms_mm": scores, "alpha": best.config.alpha}
    zero = RidgeResidual(config, layout, normalizer, name="rollout")
    base_err = horizon_errors(zero.predict(vw.features), vw.target, horizons)
    kept = horizon_errors(best.predict(vw.features), vw.target, horizons)
    return RidgeFit(
        best,
        scores,
        {h: v[0] * 1000.0 for h, v in base_err.items()},
        {h: v[0] * 1000.0 for h, v in kept.items()},
    )
