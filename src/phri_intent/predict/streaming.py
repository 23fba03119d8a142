"""Streaming LSTM+FC: the recurrent state is carried from sample to sample.

The window model (:mod:`phri_intent.predict.window`) re-reads the last k = 125 samples at
every control step: 125 LSTM cell updates per forecast. The streaming model keeps its
(h, c) state between steps and outputs the full N-step horizon at every step, so one
control step costs one cell update. It is trained over whole episodes, sequence to
sequence, with truncated back-propagation through time
(:func:`phri_intent.training.streaming.train_streaming`): the
state is carried across chunks of ``chunk`` steps and detached at chunk boundaries, so
an epoch costs one cell update per sample instead of k.

Inputs. A window model can express positions relative to the current x_T; a recurrent
state that has already absorbed past samples cannot be re-expressed in a new frame. The
streaming model's ``delta`` inputs are therefore per-sample and translation invariant:
``[x_t - x_{t-1}, xd_t, u_h_t, x_ref_r_t - x_t]`` (the first sample's increment is 0).

Outputs. The same parameterisations as the window model (``residual`` over constant
velocity or hold, ``relative``, ``absolute``), computed from the current sample exactly as
:func:`phri_intent.predict.window.base_prediction` does for x_T, and the same
:class:`~phri_intent.predict.normalizer.Normalizer`.

Evaluation. Through :meth:`StreamingLSTMPredictor.predict` (the ``Predictor`` protocol) each
window is run from a zero state over its k samples (a warm-up of k steps), so the model
sees exactly what the window model sees; its deployed use carries the state over the
whole episode, which :meth:`StreamingLSTMPredictor.predict_episode` reproduces (recommended
for evaluation: it is what the controller gets).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from phri_intent.data.episode import Episode, EpisodeError
from phri_intent.data.layout import FeatureLayout
from phri_intent.data.windows import episode_features
from phri_intent.predict.base import check_windows, count_parameters
from phri_intent.predict.baselines import rollout_coefficients
from phri_intent.predict.checkpoint import learned_payload, rebuild_predictor
from phri_intent.predict.config import ACC_BASES, ModelConfig, StreamingConfig
from phri_intent.predict.normalizer import Normalizer
from phri_intent.predict.window import base_prediction, base_robot, build_network

#: (h, c, prev): ``prev`` is the previous position (B, dof), followed for the bases that
#: read an acceleration by the last L velocities, oldest first: (B, dof * (1 + L)).
State = tuple[torch.Tensor, torch.Tensor, torch.Tensor]


def stream_inputs(
    features: torch.Tensor, prev_x: torch.Tensor | None, layout: FeatureLayout, inputs: str
) -> torch.Tensor:
    """Per-sample model inputs (before normalisation).

    Args:
        features: (B, T, 4*dof) raw samples ``[x, xd, u_h, x_ref_r]`` (SI).
        prev_x: (B, dof) position of the sample before ``features[:, 0]``, or None at the
            start of an episode (the first increment is then 0).
        layout: Feature layout.
        inputs: ``delta`` or ``absolute``.

    Returns:
        (B, T, 4*dof): ``[x_t - x_{t-1}, xd_t, u_h_t, x_ref_r_t - x_t]`` for ``delta``.
    """
    if inputs == "absolute":
        return features
    x = features[..., layout.group("x")]  # (B, T, d)
    first = x[:, :1, :] if prev_x is None else prev_x[:, None, :]
    dx = x - torch.cat([first, x[:, :-1, :]], dim=1)
    ref = features[..., layout.group("x_ref_r")]
    return torch.cat(
        [dx, features[..., layout.group("xd")], features[..., layout.group("u_h")], ref - x],
        dim=-1,
    )


def per_step_base(
    features: torch.Tensor,
    layout: FeatureLayout,
    cfg: ModelConfig,
    vel_hist: torch.Tensor | None = None,
) -> torch.Tensor:
    """(B, T, 4*dof) samples -> (B, T, N, dof) baseline of the forecast made at each step.

    Args:
        features: The samples.
        layout: Feature layout.
        cfg: Output parameterisation (``base`` and its rollout settings).
        vel_hist: (B, L, dof) the L velocities before ``features[:, 0]``, oldest first, for
            the bases that read an acceleration; None at the start of an episode (the
            first velocity stands in for the missing ones).
    """
    b, t, f = features.shape
    if cfg.output != "residual" or cfg.base not in ACC_BASES:
        base = base_prediction(features.reshape(b * t, 1, f), layout, cfg)  # (B*T, N, d)
        return base.reshape(b, t, layout.horizon, layout.dof)
    lag = cfg.acc_samples
    x = features[..., layout.group("x")]  # (B, T, d)
    xd = features[..., layout.group("xd")]
    hist = xd[:, :1, :].expand(b, lag, layout.dof) if vel_hist is None else vel_hist
    xd_lag = torch.cat([hist, xd], dim=1)[:, :t, :]  # xd_{t-L}
    acc = (xd - xd_lag) / (lag * layout.dt)  # (B, T, d) m/s^2
    g_np, c_np = rollout_coefficients(cfg.base, layout, robot=base_robot(cfg))
    g = torch.as_tensor(g_np, dtype=features.dtype, device=features.device)
    c = torch.as_tensor(c_np, dtype=features.dtype, device=features.device)
    return x[:, :, None, :] + xd[:, :, None, :] * g + acc[:, :, None, :] * c


def _vel_hist(prev: torch.Tensor | None, lag: int, dof: int) -> torch.Tensor | None:
    """(B, L, dof) velocity history of a state's ``prev`` (None without one or L = 0)."""
    if prev is None or lag == 0:
        return None
    return prev[:, dof:].reshape(prev.shape[0], lag, dof)


def initial_prev(features_t: np.ndarray, layout: FeatureLayout, lag: int) -> np.ndarray:
    """The state's ``prev`` that a new episode starting at ``features_t`` (B, 4*dof) implies.

    The previous position is the first one (its increment is 0) and, for a base with an
    acceleration, the first velocity stands in for the L before it: the same as starting
    from ``state=None``. Used by runtimes that hold the state themselves (ONNX).
    """
    x = features_t[:, layout.group("x")]
    xd = features_t[:, layout.group("xd")]
    return np.concatenate([x, np.tile(xd, (1, lag))], axis=1).astype(features_t.dtype)


class StreamingNet(nn.Module):
    """LSTM + FC applied at every step; maps raw samples to absolute horizons.

    Submodules ``lstm`` and ``head`` as in :class:`~phri_intent.predict.window.IntentNet`
    (so transfer learning can freeze ``lstm`` and fine-tune ``head`` the same way).
    """

    def __init__(self, config: StreamingConfig, layout: FeatureLayout, normalizer: Normalizer):
        super().__init__()
        self.lstm, self.head = build_network(config, layout, normalizer)
        self.config = config
        self.layout = layout
        self.out_cfg = config.output_config()
        self.in_mean: torch.Tensor
        self.in_std: torch.Tensor
        self.tgt_mean: torch.Tensor
        self.tgt_std: torch.Tensor
        for name, value in (
            ("in_mean", normalizer.input_mean),
            ("in_std", normalizer.input_std),
            ("tgt_mean", normalizer.target_mean),
            ("tgt_std", normalizer.target_std),
        ):
            self.register_buffer(name, torch.as_tensor(np.asarray(value, np.float32)), False)

    def zero_state(self, batch: int) -> State:
        """Initial (h, c, prev) for ``batch`` new episodes (``prev`` all zero)."""
        h = self.in_mean.new_zeros((self.config.layers, batch, self.config.hidden))
        width = self.layout.dof * (1 + self.config.lag)
        return h, h.clone(), self.in_mean.new_zeros((batch, width))

    def core(self, features: torch.Tensor, state: State | None) -> tuple[torch.Tensor, State]:
        """(B, T, 4*dof) raw samples -> (B, T, N, dof) normalised outputs and the new state.

        ``state`` None starts new episodes (zero (h, c), first increment 0).
        """
        b, t, _ = features.shape
        d, lag = self.layout.dof, self.config.lag
        prev_x = None if state is None else state[2][:, :d]
        z = stream_inputs(features, prev_x, self.layout, self.config.inputs) - self.in_mean
        z = z / self.in_std
        hc = None if state is None else (state[0], state[1])
        h_seq, (h, c) = self.lstm(z, hc)  # (B, T, hidden)
        y = self.head(h_seq).view(b, t, self.layout.horizon, self.layout.dof)
        prev = features[:, -1, self.layout.group("x")]
        if lag:
            xd = features[..., self.layout.group("xd")]
            old = _vel_hist(None if state is None else state[2], lag, d)
            hist = xd[:, :1, :].expand(b, lag, d) if old is None else old
            prev = torch.cat([prev, torch.cat([hist, xd], dim=1)[:, -lag:, :].reshape(b, -1)], 1)
        return y, (h, c, prev)

    def decode(
        self, y: torch.Tensor, features: torch.Tensor, prev: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(B, T, N, dof) normalised outputs -> absolute positions (m).

        ``prev`` is the state's ``prev`` before ``features[:, 0]`` (None: a new episode).
        """
        hist = _vel_hist(prev, self.config.lag, self.layout.dof)
        base = per_step_base(features, self.layout, self.out_cfg, hist)
        return base + y * self.tgt_std + self.tgt_mean

    def encode_target(
        self, features: torch.Tensor, target: torch.Tensor, prev: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(B, T, N, dof) absolute futures -> the normalised outputs they correspond to."""
        hist = _vel_hist(prev, self.config.lag, self.layout.dof)
        base = per_step_base(features, self.layout, self.out_cfg, hist)
        return (target - base - self.tgt_mean) / self.tgt_std

    def forward(
        self, features: torch.Tensor, state: State | None = None
    ) -> tuple[torch.Tensor, State]:
        """(B, T, 4*dof) raw samples -> (B, T, N, dof) absolute horizons (m), new state."""
        y, new_state = self.core(features, state)
        return self.decode(y, features, None if state is None else state[2]), new_state


def episode_arrays(ep: Episode, layout: FeatureLayout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Features (T, 4d) float32, targets (T, N, d) float32 (0 where unknown), valid (T,)."""
    if ep.dof != layout.dof:
        raise EpisodeError(
            f"episode {ep.meta.episode_id!r}: has {ep.dof} DoF, the layout expects {layout.dof}"
        )
    ep.check_finite()
    t_len, n = len(ep), layout.horizon
    feats = episode_features(ep).astype(np.float32)
    target = np.zeros((t_len, n, layout.dof), dtype=np.float32)
    valid = np.zeros(t_len, dtype=bool)
    if t_len > n:
        ends = np.arange(0, t_len - n)
        target[ends] = ep.x[ends[:, None] + np.arange(1, n + 1)[None, :]]
        valid[ends] = True
    return feats, target, valid


class StreamingLSTMPredictor:
    """Streaming LSTM+FC behind the ``Predictor`` protocol, plus a stateful step API.

    Attributes:
        name: Name used in tables (``lstm-streaming`` unless given).
        layout: Feature layout (k is the warm-up used by :meth:`predict`).
        config: Streaming config.
        normalizer: Fitted normalisation.
        module: The torch network (:class:`StreamingNet`).
        provenance: How it was trained (stored in checkpoints).
    """

    kind = "streaming"

    def __init__(
        self,
        config: StreamingConfig,
        layout: FeatureLayout,
        normalizer: Normalizer,
        *,
        module: StreamingNet | None = None,
        name: str = "lstm-streaming",
        provenance: dict[str, Any] | None = None,
    ) -> None:
        self.name = name
        self.layout = layout
        self.config = config
        self.normalizer = normalizer
        self.module = module if module is not None else StreamingNet(config, layout, normalizer)
        self.provenance: dict[str, Any] = dict(provenance or {})
        self._state: State | None = None
        self._batch = 0

    # ------------------------------------------------------------ stateful use
    def reset(self, batch: int = 1) -> None:
        """Start ``batch`` new episodes: forget the recurrent state."""
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        self._state = None
        self._batch = batch
        self.module.eval()

    @torch.inference_mode()
    def step(self, features_t: np.ndarray) -> np.ndarray:
        """Advance every episode by one sample and forecast its horizon.

        Args:
            features_t: (B, 4*dof) the current sample ``[x, xd, u_h, x_ref_r]`` (SI) of
                each of the B episodes started by :meth:`reset`.

        Returns:
            (B, N, dof) predicted positions x_{t+1..t+N} (m), float64.
        """
        f = self.layout.n_features
        ft = torch.as_tensor(np.asarray(features_t, dtype=np.float32))
        if ft.shape != (self._batch, f):
            raise ValueError(
                f"{self.name}: features_t must have shape ({self._batch}, {f}) after "
                f"reset({self._batch}), got {tuple(ft.shape)}"
            )
        out, self._state = self.module(ft[:, None, :], self._state)
        return out[:, 0].numpy().astype(np.float64)

    # ------------------------------------------------------------ batch use
    @torch.inference_mode()
    def predict_sequence(self, features: np.ndarray) -> np.ndarray:
        """Forecast at every step of B whole sequences, each from a zero state.

        Args:
            features: (B, T, 4*dof) samples.

        Returns:
            (B, T, N, dof) horizons (m), float64; equal to calling :meth:`step` T times.
        """
        self.module.eval()
        ft = torch.as_tensor(np.asarray(features, dtype=np.float32))
        if ft.ndim != 3 or ft.shape[2] != self.layout.n_features:
            raise ValueError(
                f"{self.name}: features must have shape (B, T, {self.layout.n_features}), "
                f"got {tuple(ft.shape)}"
            )
        out, _ = self.module(ft, None)
        return out.numpy().astype(np.float64)

    def predict_episode(self, ep: Episode) -> np.ndarray:
        """Forecasts at every sample of an episode, state carried from its first sample.

        Returns:
            (T, N, dof) horizons (m); row T is the forecast made at sample T, comparable
            with the window whose ``step`` is T.
        """
        feats, _, _ = episode_arrays(ep, self.layout)
        return self.predict_sequence(feats[None])[0]

    def predict(
        self, features: np.ndarray, ref_future: np.ndarray | None = None, *, batch: int = 1024
    ) -> np.ndarray:
        """``Predictor`` protocol: each window is run from a zero state (a k-step warm-up).

        Args:
            features: (B, k, 4*dof) windows.
            ref_future: Unused; accepted for the protocol.
            batch: Windows per forward pass.

        Returns:
            (B, N, dof) the forecast at each window's last sample (m), float64.
        """
        del ref_future
        features = check_windows(self.name, self.layout, features)
        out = np.empty((features.shape[0], self.layout.horizon, self.layout.dof))
        for i in range(0, features.shape[0], batch):
            out[i : i + batch] = self.predict_sequence(features[i : i + batch])[:, -1]
        return out

    def n_parameters(self, *, trainable_only: bool = False) -> int:
        """Number of (trainable) weights."""
        return count_parameters(self.module, trainable_only=trainable_only)

    # ------------------------------------------------------------ checkpoints
    def to_checkpoint(self) -> dict[str, Any]:
        """The checkpoint payload (kind ``streaming``), see :mod:`.checkpoint`."""
        return learned_payload(self)

    def to_checkpoint_dict(self) -> dict[str, Any]:
        """Alias of :meth:`to_checkpoint` (the name the runtime docs use)."""
        return self.to_checkpoint()

    @classmethod
    def from_checkpoint_dict(cls, d: dict[str, Any]) -> StreamingLSTMPredictor:
        """Rebuild from a validated checkpoint payload.

        Raises:
            ValueError: The config, normaliser or weights do not fit together.
        """
        config = StreamingConfig.from_dict(d["config"])
        return rebuild_predictor(
            cls, config, d, default_name="lstm-streaming", what="streaming config"
        )
