"""The paper's RNN+FC predictor (II-B): an LSTM cascaded with fully connected layers.

The network reads the last k samples of ``[x, xd, u_h, x_ref_r]`` and outputs the next N
positions. Three output parameterisations are offered:

- ``absolute``: the paper's plain form, the network outputs world-frame positions
  (normalised by the training set's mean and spread).
- ``relative``: the network outputs ``x_{T+j} - x_T``, the displacement from the current
  position, so that it does not depend on where in the workspace the motion happens.
- ``residual`` (default): the network outputs the correction to a physical baseline,
  ``x_{T+j} - (x_T + xd_T * j * dt)`` for constant velocity. Constant velocity is already
  sub-millimetre at 40 ms on real data; learning only what it misses is much easier, and
  with the last layer initialised to zero the untrained model *is* the baseline.

With ``inputs="relative"`` the positions in the window (and the nominal reference) are
expressed relative to the current position x_T, which makes the model invariant to
translations of the task in the plane (train and test trajectories differ).

Every transform and the input normalisation live inside :class:`IntentNet` (as non-learned
buffers), so the module maps raw SI windows to absolute positions and can be exported as
one graph; the normaliser is still stored separately in checkpoints (see
:mod:`phri_intent.predict.checkpoint`) and never refitted when a model is fine-tuned.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from phri_intent.data.layout import FeatureLayout
from phri_intent.predict.base import check_windows, count_parameters
from phri_intent.predict.baselines import RolloutRobot, rollout_coefficients
from phri_intent.predict.checkpoint import learned_payload, rebuild_predictor
from phri_intent.predict.config import ModelConfig, StreamingConfig
from phri_intent.predict.intention import advance_steps, intention_forecast
from phri_intent.predict.normalizer import Normalizer


def _group(t: torch.Tensor, layout: FeatureLayout, name: str) -> torch.Tensor:
    return t[..., layout.group(name)]


def transform_inputs(
    features: torch.Tensor, layout: FeatureLayout, config: ModelConfig
) -> torch.Tensor:
    """Express a window in the model's input frame (before normalisation).

    Args:
        features: (B, k, 4*dof) raw windows, columns ``[x, xd, u_h, x_ref_r]`` (SI).
        layout: Feature layout.
        config: Model configuration (``inputs``, ``ref_origin``).

    Returns:
        (B, k, 4*dof): with relative inputs, ``x - x_T`` and ``x_ref_r - origin``; velocity
        and force unchanged.
    """
    if config.inputs == "absolute":
        return features
    x = _group(features, layout, "x")  # (B, k, d)
    ref = _group(features, layout, "x_ref_r")
    x_t = x[:, -1:, :]  # (B, 1, d)
    origin = x_t if config.ref_origin == "x_T" else ref[:, -1:, :]
    return torch.cat(
        [x - x_t, _group(features, layout, "xd"), _group(features, layout, "u_h"), ref - origin],
        dim=-1,
    )


def base_prediction(
    features: torch.Tensor, layout: FeatureLayout, config: ModelConfig
) -> torch.Tensor:
    """The part of the forecast the network does not learn, (B, N, dof) in m.

    Zero for ``absolute``; ``x_T`` for ``relative`` and for a ``hold`` residual;
    ``x_T + xd_T * j * dt`` (j = 1..N) for a ``constant-velocity`` residual; the rollout of
    :func:`~phri_intent.predict.baselines.rollout_coefficients` for ``impedance`` and
    ``constant-acceleration``, ``x_T + xd_T g_j + a_T c_j`` with
    ``a_T = (xd_T - xd_{T-L}) / (L dt)`` (the window must hold L + 1 samples); for
    ``intention``, eq. 12 inverted and carried forward
    (:func:`~phri_intent.predict.intention.intention_forecast`, the formula of
    :class:`~phri_intent.predict.intention.IntentionBaseline`).
    """
    b, k, _ = features.shape
    n, d = layout.horizon, layout.dof
    if config.output == "absolute":
        return features.new_zeros((b, n, d))
    x_t = _group(features, layout, "x")[:, -1:, :]  # (B, 1, d)
    if config.output == "relative" or config.base == "hold":
        return x_t.expand(b, n, d)
    if config.base == "intention":
        steps = torch.as_tensor(advance_steps(layout), dtype=features.dtype, device=features.device)
        return intention_forecast(features, layout, config.intention_params(), steps)
    xd = _group(features, layout, "xd")
    xd_t = xd[:, -1:, :]
    if config.base == "constant-velocity":
        steps = torch.arange(1, n + 1, dtype=features.dtype, device=features.device) * layout.dt
        return x_t + xd_t * steps[None, :, None]  # (B, N, d)
    lag = config.acc_samples
    if k <= lag:
        raise ValueError(
            f"base {config.base!r} needs windows of more than acc_samples = {lag} samples, got {k}"
        )
    g_np, c_np = rollout_coefficients(config.base, layout, robot=base_robot(config))
    g = torch.as_tensor(g_np, dtype=features.dtype, device=features.device)
    c = torch.as_tensor(c_np, dtype=features.dtype, device=features.device)
    a_t = (xd_t - xd[:, -1 - lag : -lag, :]) / (lag * layout.dt)  # (B, 1, d) m/s^2
    return x_t + xd_t * g[None] + a_t * c[None]


def base_robot(config: ModelConfig) -> RolloutRobot:
    """The impedance the ``impedance`` base rolls out (M, C from the config)."""
    return RolloutRobot(mass=(config.base_mass,), damping=(config.base_damping,))


def build_head(
    *,
    hidden: int,
    fc: tuple[int, ...],
    activation: str,
    dropout: float,
    out_features: int,
    zero_init: bool,
) -> nn.Sequential:
    """The fully connected head (paper II-B): hidden -> fc[0] -> ... -> out_features.

    Shared by the window and the streaming model, so transfer learning freezes the same
    kind of part in both. With ``zero_init`` the last layer starts at zero, so an untrained
    residual model is exactly its physical baseline.
    """
    act: type[nn.Module] = nn.ReLU if activation == "relu" else nn.Tanh
    blocks: list[nn.Module] = []
    width = hidden
    for w in fc:
        blocks += [nn.Linear(width, w), act()]
        if dropout > 0:
            blocks.append(nn.Dropout(dropout))
        width = w
    last = nn.Linear(width, out_features)
    if zero_init:
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)
    blocks.append(last)
    return nn.Sequential(*blocks)


def build_network(
    config: ModelConfig | StreamingConfig, layout: FeatureLayout, normalizer: Normalizer
) -> tuple[nn.LSTM, nn.Sequential]:
    """The LSTM and the FC head of paper II-B, as the window and the streaming model build them.

    The LSTM is built first, then the head (the order their weights are drawn in).

    Raises:
        ValueError: The normaliser is for another number of DoF than the layout.
    """
    if normalizer.target_mean.size != layout.dof:
        raise ValueError(
            f"normalizer is for {normalizer.target_mean.size} dof, layout has {layout.dof}"
        )
    lstm = nn.LSTM(
        input_size=layout.n_features,
        hidden_size=config.hidden,
        num_layers=config.layers,
        batch_first=True,
        dropout=config.dropout if config.layers > 1 else 0.0,
    )
    head = build_head(
        hidden=config.hidden,
        fc=tuple(config.fc),
        activation=config.activation,
        dropout=config.dropout,
        out_features=layout.horizon * layout.dof,
        zero_init=config.zero_init_head,
    )
    return lstm, head


class IntentNet(nn.Module):
    """LSTM + FC network mapping raw windows to absolute future positions.

    Submodules: ``lstm`` (the recurrent feature extractor, frozen by transfer learning)
    and ``head`` (the FC layers, fine-tuned by transfer learning). The normaliser and the
    frame transforms are non-persistent buffers: they are not in ``state_dict``.
    """

    def __init__(self, config: ModelConfig, layout: FeatureLayout, normalizer: Normalizer):
        super().__init__()
        self.lstm, self.head = build_network(config, layout, normalizer)
        self.config = config
        self.layout = layout
        self.in_mean: torch.Tensor
        self.in_std: torch.Tensor
        self.tgt_mean: torch.Tensor
        self.tgt_std: torch.Tensor
        self.register_buffer("in_mean", _f32(normalizer.input_mean), persistent=False)
        self.register_buffer("in_std", _f32(normalizer.input_std), persistent=False)
        self.register_buffer("tgt_mean", _f32(normalizer.target_mean), persistent=False)
        self.register_buffer("tgt_std", _f32(normalizer.target_std), persistent=False)
        self.gain: torch.Tensor | None
        self.register_buffer("gain", None, persistent=False)
        if config.residual_gain:
            if len(config.residual_gain) != layout.horizon:
                raise ValueError(
                    f"model.residual_gain has {len(config.residual_gain)} values for a "
                    f"horizon of N = {layout.horizon}"
                )
            gain = _f32(np.asarray(config.residual_gain))[None, :, None]  # (1, N, 1)
            self.register_buffer("gain", gain, persistent=False)

    def encode_inputs(self, features: torch.Tensor) -> torch.Tensor:
        """(B, k, 4*dof) raw windows -> (B, k, 4*dof) normalised network inputs."""
        return (transform_inputs(features, self.layout, self.config) - self.in_mean) / self.in_std

    def core(self, z: torch.Tensor) -> torch.Tensor:
        """(B, k, 4*dof) normalised inputs -> (B, N, dof) normalised outputs."""
        h, _ = self.lstm(z)  # (B, k, hidden)
        y = self.head(h[:, -1, :])  # (B, N * dof)
        return y.view(-1, self.layout.horizon, self.layout.dof)

    def encode_target(self, features: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """(B, N, dof) absolute future positions -> the normalised output they correspond to."""
        base = base_prediction(features, self.layout, self.config)
        return (target - base - self.tgt_mean) / self.tgt_std

    def decode(self, y: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """(B, N, dof) normalised outputs -> (B, N, dof) absolute positions (m)."""
        base = base_prediction(features, self.layout, self.config)
        residual = y * self.tgt_std + self.tgt_mean
        if self.gain is not None:
            residual = residual * self.gain
        return base + residual

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """(B, k, 4*dof) raw windows (SI) -> (B, N, dof) absolute positions (m)."""
        return self.decode(self.core(self.encode_inputs(features)), features)


def _f32(a: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(np.asarray(a, dtype=np.float32))


def fit_normalizer(
    features: np.ndarray,
    target: np.ndarray,
    layout: FeatureLayout,
    config: ModelConfig,
    *,
    chunk: int = 8192,
) -> Normalizer:
    """Fit the input and target normalisation on training windows.

    Args:
        features: (M, k, 4*dof) training windows (raw SI); only training episodes' windows
            may be passed here.
        target: (M, N, dof) their future positions (m).
        layout: Feature layout.
        config: Model configuration (decides the frames the statistics are taken in).
        chunk: Windows transformed at a time (bounds memory).

    Returns:
        The normaliser: per-column mean and standard deviation (floored, so a constant
        column is only centred).
    """
    m = features.shape[0]
    if m == 0:
        raise ValueError("cannot fit a normalizer on zero training windows")
    f = layout.n_features
    d = layout.dof
    s_in = np.zeros(f)
    s2_in = np.zeros(f)
    s_t = np.zeros(d)
    s2_t = np.zeros(d)
    for i in range(0, m, chunk):
        ft = torch.as_tensor(np.asarray(features[i : i + chunk], dtype=np.float64))
        z = transform_inputs(ft, layout, config).reshape(-1, f).numpy()
        tt = torch.as_tensor(np.asarray(target[i : i + chunk], dtype=np.float64))
        y = (tt - base_prediction(ft, layout, config)).reshape(-1, d).numpy()
        s_in += z.sum(0)
        s2_in += (z**2).sum(0)
        s_t += y.sum(0)
        s2_t += (y**2).sum(0)
    n_in = m * layout.window
    n_t = m * layout.horizon
    mean_in = s_in / n_in
    std_in = np.sqrt(np.maximum(s2_in / n_in - mean_in**2, 0.0))
    mean_t = s_t / n_t
    std_t = np.sqrt(np.maximum(s2_t / n_t - mean_t**2, 0.0))
    if config.output != "absolute":
        # Relative and residual targets are centred on zero by construction: keeping the
        # mean at 0 keeps the translation / rotation invariance of the parameterisation.
        mean_t = np.zeros(d)
        std_t = np.sqrt(s2_t / n_t)
    if config.inputs == "relative":
        # Same argument for relative positions and for velocity and force: a non-zero mean
        # would single out a direction of the plane seen in training.
        mean_in = np.zeros(f)
        std_in = np.sqrt(s2_in / n_in)
    return Normalizer.fitted(mean_in, std_in, mean_t, std_t)


class LSTMPredictor:
    """The trained LSTM+FC model behind the :class:`~phri_intent.predict.base.Predictor` protocol.

    Attributes:
        name: Name used in tables (``lstm`` unless given).
        layout: Feature layout it was trained with.
        config: Model configuration.
        normalizer: Input/target normalisation fitted on its training windows.
        module: The torch network (:class:`IntentNet`).
        provenance: Plain-python description of how it was trained (stored in checkpoints).
    """

    kind = "window"

    def __init__(
        self,
        config: ModelConfig,
        layout: FeatureLayout,
        normalizer: Normalizer,
        *,
        module: IntentNet | None = None,
        name: str = "lstm",
        provenance: dict[str, Any] | None = None,
    ):
        self.name = name
        self.layout = layout
        self.config = config
        self.normalizer = normalizer
        self.module = module if module is not None else IntentNet(config, layout, normalizer)
        self.provenance: dict[str, Any] = dict(provenance or {})

    def predict(
        self, features: np.ndarray, ref_future: np.ndarray | None = None, *, batch: int = 256
    ) -> np.ndarray:
        """Forecast absolute future positions.

        Args:
            features: (B, k, 4*dof) windows in the layout's column order (SI).
            ref_future: Unused (the model reads the nominal reference from the window);
                accepted for the protocol.
            batch: Windows per forward pass (bounds memory). 256 ran twice as fast per
                window as 4096 on one core (issue 23: the LSTM's state stays in cache).

        Returns:
            (B, N, dof) predicted positions x_{T+1..T+N} (m), float64.
        """
        del ref_future
        features = check_windows(self.name, self.layout, features)
        out = np.empty((features.shape[0], self.layout.horizon, self.layout.dof))
        was_training = self.module.training
        if was_training:  # train()/eval() walk every submodule: 10 % of a loop step's forecast
            self.module.eval()
        try:
            with torch.no_grad():
                for i in range(0, features.shape[0], batch):
                    ft = torch.as_tensor(np.asarray(features[i : i + batch], dtype=np.float32))
                    out[i : i + batch] = self.module(ft).numpy()
        finally:
            if was_training:
                self.module.train(True)
        return out

    def n_parameters(self, *, trainable_only: bool = False) -> int:
        """Number of (trainable) weights."""
        return count_parameters(self.module, trainable_only=trainable_only)

    def to_checkpoint(self) -> dict[str, Any]:
        """The checkpoint payload (plain python + state dict), see :mod:`.checkpoint`."""
        return learned_payload(self)

    @classmethod
    def from_checkpoint_dict(cls, d: dict[str, Any]) -> LSTMPredictor:
        """Rebuild from a validated checkpoint payload (see :func:`.load.load_predictor`).

        Raises:
            ValueError: The config, normaliser or weights do not fit together.
        """
        config = ModelConfig.from_dict(d["config"])
        return rebuild_predictor(cls, config, d, default_name="lstm", what="model config")
