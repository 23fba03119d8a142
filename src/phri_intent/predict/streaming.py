"""Streaming LSTM+FC: the recurrent state is carried from sample to sample.

The window model (:mod:`phri_intent.predict.model`) re-reads the last k = 125 samples at
every control step: 125 LSTM cell updates per forecast. The streaming model keeps its
(h, c) state between steps and outputs the full N-step horizon at every step, so one
control step costs one cell update. It is trained over whole episodes, sequence to
sequence, with truncated back-propagation through time (:func:`train_streaming`): the
state is carried across chunks of ``chunk`` steps and detached at chunk boundaries, so
an epoch costs one cell update per sample instead of k.

Inputs. A window model can express positions relative to the current x_T; a recurrent
state that has already absorbed past samples cannot be re-expressed in a new frame. The
streaming model's ``delta`` inputs are therefore per-sample and translation invariant:
``[x_t - x_{t-1}, xd_t, u_h_t, x_ref_r_t - x_t]`` (the first sample's increment is 0).

Outputs. The same parameterisations as the window model (``residual`` over constant
velocity or hold, ``relative``, ``absolute``), computed from the current sample exactly as
:func:`phri_intent.predict.model.base_prediction` does for x_T, and the same
:class:`~phri_intent.predict.model.Normalizer`.

Evaluation. Through :meth:`StreamingPredictor.predict` (the ``Predictor`` protocol) each
window is run from a zero state over its k samples (a warm-up of k steps), so the model
sees exactly what the window model sees; its deployed use carries the state over the
whole episode, which :meth:`StreamingPredictor.predict_episode` reproduces (recommended
for evaluation: it is what the controller gets).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from phri_intent.data.episode import Episode, EpisodeError
from phri_intent.data.layout import FeatureLayout
from phri_intent.data.windows import episode_features
from phri_intent.predict.baselines import ACC_SAMPLES, rollout_coefficients
from phri_intent.predict.model import (
    ACTIVATIONS,
    BASES,
    OUTPUTS,
    ModelConfig,
    Normalizer,
    base_prediction,
    base_robot,
    build_head,
    config_from_dict,
)
from phri_intent.predict.train import (
    EpochStats,
    TrainConfig,
    epoch_loop,
    make_optimizer,
    rotate_augment,
    trainable,
    translate_augment,
    validation_horizon,
)

STREAM_INPUTS = ("delta", "absolute")

#: Bases the streaming model decodes over (all of the window model's). The rollouts that
#: need an acceleration (``impedance``, ``constant-acceleration``) carry the last
#: ``acc_samples`` velocities in the state, beside the previous position.
STREAM_BASES: tuple[str, ...] = BASES

#: Bases whose per-step rollout reads an acceleration estimate.
_ACC_BASES = ("impedance", "constant-acceleration")

#: Smallest spread a normalised column may have; a constant column is only centred.
_MIN_STD = 1e-8

#: (h, c, prev): ``prev`` is the previous position (B, dof), followed for the bases that
#: read an acceleration by the last L velocities, oldest first: (B, dof * (1 + L)).
State = tuple[torch.Tensor, torch.Tensor, torch.Tensor]


@dataclass(frozen=True)
class StreamingConfig:
    """Architecture of the streaming LSTM+FC and its TBPTT training schedule.

    Attributes:
        hidden: Units per LSTM layer (the paper's window model: 250).
        layers: Stacked LSTM layers (the paper: 3).
        fc: Widths of the hidden FC layers; the output layer (N * dof) is added after.
        dropout: Dropout between LSTM layers and between FC layers, in [0, 1).
        output: ``residual`` (over ``base``), ``relative`` (to x_t) or ``absolute``.
        base: ``constant-velocity``, ``hold``, ``impedance`` or ``constant-acceleration``;
            read when ``output="residual"`` (see :class:`~phri_intent.predict.model.ModelConfig`).
        base_mass: Inertia of the ``impedance`` base (kg).
        base_damping: Damping of the ``impedance`` base (Ns/m).
        acc_samples: Samples L of the acceleration estimate of the rollout bases.
        inputs: ``delta`` (per-sample increments, translation invariant, see the module
            docstring) or ``absolute`` (raw features).
        activation: ``relu`` or ``tanh`` between FC layers.
        zero_init_head: Last FC layer starts at zero (an untrained residual model is its
            baseline).
        chunk: TBPTT length (steps): gradients flow back at most this far; the state is
            carried to the next chunk, detached.
        warmup: Steps at the start of an episode left out of the loss (the state has seen
            little); predictions still run there.
        episodes_per_batch: Episodes run side by side in one TBPTT pass.
        max_segment: Long episodes are cut into independent segments of at most this
            many steps (0: never), so a few episodes still make several batches.
    """

    hidden: int = 250
    layers: int = 3
    fc: tuple[int, ...] = (250, 200)
    dropout: float = 0.0
    output: str = "residual"
    base: str = "constant-velocity"
    inputs: str = "delta"
    activation: str = "relu"
    zero_init_head: bool = True
    chunk: int = 125
    warmup: int = 25
    episodes_per_batch: int = 4
    max_segment: int = 500
    base_mass: float = 10.0
    base_damping: float = 100.0
    acc_samples: int = ACC_SAMPLES

    def __post_init__(self) -> None:
        object.__setattr__(self, "fc", tuple(self.fc))
        self.output_config()  # validates base_mass, base_damping and acc_samples
        for name in ("hidden", "layers", "chunk", "episodes_per_batch"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"streaming.{name} must be an integer >= 1, got {v!r}")
        for name in ("warmup", "max_segment"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise ValueError(f"streaming.{name} must be an integer >= 0, got {v!r}")
        if 0 < self.max_segment <= self.warmup:
            raise ValueError(
                f"streaming.max_segment ({self.max_segment}) must exceed warmup ({self.warmup})"
            )
        if any(not isinstance(w, int) or w < 1 for w in self.fc):
            raise ValueError(f"streaming.fc must be integers >= 1, got {list(self.fc)!r}")
        if not 0.0 <= float(self.dropout) < 1.0:
            raise ValueError(f"streaming.dropout must be in [0, 1), got {self.dropout!r}")
        for name, allowed in (
            ("output", OUTPUTS),
            ("base", STREAM_BASES),
            ("inputs", STREAM_INPUTS),
            ("activation", ACTIVATIONS),
        ):
            value = getattr(self, name)
            if value not in allowed:
                raise ValueError(f"streaming.{name} must be one of {list(allowed)}, got {value!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-python dict (lists, no tuples) for checkpoints and presets."""
        d = asdict(self)
        d["fc"] = list(self.fc)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, where: str = "streaming config") -> StreamingConfig:
        """Build from a dict, rejecting unknown keys (naming them and ``where``)."""
        return config_from_dict(cls, d, where=where, tuples=("fc",))

    @classmethod
    def from_model_config(cls, model: ModelConfig, **schedule: Any) -> StreamingConfig:
        """The streaming twin of a window-model config (e.g. a preset's ``[model]`` table).

        Copies the architecture and output fields (``hidden``, ``layers``, ``fc``,
        ``dropout``, ``output``, ``base``, ``activation``, ``zero_init_head``). The window
        model's ``inputs`` / ``ref_origin`` have no streaming equivalent (its inputs are
        always per-sample, ``delta``), so they are not carried over.

        Args:
            model: The window-model config.
            **schedule: TBPTT fields to set (``chunk``, ``warmup``,
                ``episodes_per_batch``, ``max_segment``); anything else is an error.

        Raises:
            ValueError: An unknown schedule key or a bad value.
        """
        allowed = {"chunk", "warmup", "episodes_per_batch", "max_segment"}
        unknown = sorted(set(schedule) - allowed)
        if unknown:
            raise ValueError(
                f"unknown streaming schedule key(s) {unknown}; allowed: {sorted(allowed)}"
            )
        base = cls(
            hidden=model.hidden,
            layers=model.layers,
            fc=model.fc,
            dropout=model.dropout,
            output=model.output,
            base=model.base,
            activation=model.activation,
            zero_init_head=model.zero_init_head,
            base_mass=model.base_mass,
            base_damping=model.base_damping,
            acc_samples=model.acc_samples,
        )
        return replace(base, **schedule)

    def output_config(self) -> ModelConfig:
        """The window-model config carrying this one's output parameterisation.

        Used to call :func:`~phri_intent.predict.model.base_prediction` so both modes
        decode their outputs identically.
        """
        try:
            return ModelConfig(
                output=self.output,
                base=self.base,
                base_mass=self.base_mass,
                base_damping=self.base_damping,
                acc_samples=self.acc_samples,
            )
        except ValueError as exc:
            raise ValueError(str(exc).replace("model.", "streaming.")) from exc

    @property
    def lag(self) -> int:
        """Velocities the state carries for the base's acceleration (0: none)."""
        return self.acc_samples if self.output == "residual" and self.base in _ACC_BASES else 0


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


def _per_step_base(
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
    if cfg.output != "residual" or cfg.base not in _ACC_BASES:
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

    Submodules ``lstm`` and ``head`` as in :class:`~phri_intent.predict.model.IntentNet`
    (so transfer learning can freeze ``lstm`` and fine-tune ``head`` the same way).
    """

    def __init__(self, config: StreamingConfig, layout: FeatureLayout, normalizer: Normalizer):
        super().__init__()
        if normalizer.target_mean.size != layout.dof:
            raise ValueError(
                f"normalizer is for {normalizer.target_mean.size} dof, layout has {layout.dof}"
            )
        self.config = config
        self.layout = layout
        self.out_cfg = config.output_config()
        self.lstm = nn.LSTM(
            input_size=layout.n_features,
            hidden_size=config.hidden,
            num_layers=config.layers,
            batch_first=True,
            dropout=config.dropout if config.layers > 1 else 0.0,
        )
        self.head = build_head(
            hidden=config.hidden,
            fc=tuple(config.fc),
            activation=config.activation,
            dropout=config.dropout,
            out_features=layout.horizon * layout.dof,
            zero_init=config.zero_init_head,
        )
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
        base = _per_step_base(features, self.layout, self.out_cfg, hist)
        return base + y * self.tgt_std + self.tgt_mean

    def encode_target(
        self, features: torch.Tensor, target: torch.Tensor, prev: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(B, T, N, dof) absolute futures -> the normalised outputs they correspond to."""
        hist = _vel_hist(prev, self.config.lag, self.layout.dof)
        base = _per_step_base(features, self.layout, self.out_cfg, hist)
        return (target - base - self.tgt_mean) / self.tgt_std

    def forward(
        self, features: torch.Tensor, state: State | None = None
    ) -> tuple[torch.Tensor, State]:
        """(B, T, 4*dof) raw samples -> (B, T, N, dof) absolute horizons (m), new state."""
        y, new_state = self.core(features, state)
        return self.decode(y, features, None if state is None else state[2]), new_state


def fit_stream_normalizer(
    episodes: Sequence[Episode], layout: FeatureLayout, config: StreamingConfig
) -> Normalizer:
    """Fit input and target normalisation on whole training episodes (per sample).

    Args:
        episodes: Training episodes only (finite inputs, >= N + 1 samples).
        layout: Feature layout.
        config: Streaming config (decides the frames).

    Returns:
        The normaliser; centred on zero for ``delta`` inputs and residual / relative
        outputs (as the window model does, to keep their invariances).
    """
    f, d = layout.n_features, layout.dof
    out_cfg = config.output_config()
    zs, ys = [], []
    for ep in episodes:
        feats, target, valid = _episode_arrays(ep, layout)
        ft = torch.as_tensor(feats[None])
        zs.append(stream_inputs(ft, None, layout, config.inputs)[0].numpy().reshape(-1, f))
        base = _per_step_base(ft, layout, out_cfg)[0].numpy()
        ys.append((target - base)[valid].reshape(-1, d))
    z = np.concatenate(zs).astype(np.float64)
    y = np.concatenate(ys).astype(np.float64)
    if y.size == 0:
        raise ValueError("cannot fit a normalizer: no episode is longer than the horizon N")
    if config.inputs == "delta":
        mean_in = np.zeros(f)
        std_in = np.sqrt((z**2).mean(0))
    else:
        mean_in, std_in = z.mean(0), z.std(0)
    if config.output != "absolute":
        mean_t = np.zeros(d)
        std_t = np.sqrt((y**2).mean(0))
    else:
        mean_t, std_t = y.mean(0), y.std(0)
    std_in = np.where(std_in > _MIN_STD, std_in, 1.0)
    std_t = np.where(std_t > _MIN_STD, std_t, 1.0)
    return Normalizer(mean_in, std_in, mean_t, std_t)


def _episode_arrays(
    ep: Episode, layout: FeatureLayout
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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


class StreamingPredictor:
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
        feats, _, _ = _episode_arrays(ep, self.layout)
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
        features = np.asarray(features)
        k, f = self.layout.window, self.layout.n_features
        if features.ndim != 3 or features.shape[1:] != (k, f):
            raise ValueError(
                f"{self.name}: features must have shape (B, {k}, {f}), got {features.shape}"
            )
        out = np.empty((features.shape[0], self.layout.horizon, self.layout.dof))
        for i in range(0, features.shape[0], batch):
            out[i : i + batch] = self.predict_sequence(features[i : i + batch])[:, -1]
        return out

    def n_parameters(self, *, trainable_only: bool = False) -> int:
        """Number of (trainable) weights."""
        return sum(
            p.numel() for p in self.module.parameters() if p.requires_grad or not trainable_only
        )

    # ------------------------------------------------------------ checkpoints
    def to_checkpoint(self) -> dict[str, Any]:
        """The checkpoint payload (kind ``streaming``), see :mod:`.checkpoint`."""
        from phri_intent.predict.checkpoint import checkpoint_payload

        return checkpoint_payload(
            kind=self.kind,
            config_dict=self.config.to_dict(),
            state_dict=self.module.state_dict(),
            normalizer_dict=self.normalizer.to_dict(),
            layout=self.layout,
            extra={"name": self.name, "provenance": self.provenance},
        )

    def to_checkpoint_dict(self) -> dict[str, Any]:
        """Alias of :meth:`to_checkpoint` (the name the runtime docs use)."""
        return self.to_checkpoint()

    @classmethod
    def from_checkpoint_dict(cls, d: dict[str, Any]) -> StreamingPredictor:
        """Rebuild from a validated checkpoint payload.

        Raises:
            ValueError: The config, normaliser or weights do not fit together.
        """
        from phri_intent.predict.checkpoint import rebuild_predictor

        config = StreamingConfig.from_dict(d["config"])
        return rebuild_predictor(
            cls, config, d, default_name="lstm-streaming", what="streaming config"
        )


# ---------------------------------------------------------------------------- training
@dataclass
class StreamingTrainResult:
    """What :func:`train_streaming` returns.

    Attributes:
        predictor: The model with the weights of the best validation epoch (the last
            epoch without validation episodes).
        history: One :class:`~phri_intent.predict.train.EpochStats` per epoch, from 0.
        best_epoch: Epoch whose weights ``predictor`` holds.
        wall_s: Total training time (s).
    """

    predictor: StreamingPredictor
    history: list[EpochStats] = field(default_factory=list)
    best_epoch: int = 0
    wall_s: float = 0.0


@dataclass(frozen=True, eq=False)
class _Segment:
    features: np.ndarray  # (L, 4d) float32
    target: np.ndarray  # (L, N, d) float32
    mask: np.ndarray  # (L,) bool: in the loss


def _segments(
    episodes: Sequence[Episode], layout: FeatureLayout, config: StreamingConfig
) -> list[_Segment]:
    """Cut episodes into independent training segments (each starts from a zero state).

    A segment's first ``warmup`` steps are left out of the loss; consecutive segments of
    one episode overlap by ``warmup`` steps so that the loss covers every step after the
    episode's first ``warmup`` exactly once.
    """
    out: list[_Segment] = []
    for ep in episodes:
        feats, target, valid = _episode_arrays(ep, layout)
        t_len = len(ep)
        seg = config.max_segment or t_len
        stride = seg - config.warmup
        start = 0
        while True:
            stop = min(start + seg, t_len)
            mask = valid[start:stop].copy()
            mask[: config.warmup] = False
            if mask.any():
                out.append(_Segment(feats[start:stop], target[start:stop], mask))
            if stop >= t_len:
                break
            start += stride
    return out


def _batch(segs: Sequence[_Segment]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Pad segments to one length (last sample repeated, masked out) and stack."""
    length = max(s.features.shape[0] for s in segs)
    f = np.stack([np.pad(s.features, ((0, length - len(s.mask)), (0, 0)), "edge") for s in segs])
    t = np.stack(
        [np.pad(s.target, ((0, length - len(s.mask)), (0, 0), (0, 0)), "edge") for s in segs]
    )
    m = np.stack([np.pad(s.mask, (0, length - len(s.mask))) for s in segs])
    return torch.as_tensor(f), torch.as_tensor(t), torch.as_tensor(m)


def streaming_validation_mm(
    predictor: StreamingPredictor, episodes: Sequence[Episode], horizon: int
) -> float:
    """Mean over episodes of the e_RMS (mm) at ``horizon`` of whole-episode forecasts.

    Scored at the same steps as the window model's windows (T = k-1 .. len-N-1), with the
    state carried from each episode's first sample.
    """
    from phri_intent.metrics import MM, window_rms

    k, n = predictor.layout.window, predictor.layout.horizon
    per_ep = []
    for ep in episodes:
        if len(ep) < k + n:
            continue
        pred = predictor.predict_episode(ep)
        steps = np.arange(k - 1, len(ep) - n)
        target = ep.x[steps[:, None] + np.arange(1, n + 1)[None, :]]
        per_ep.append(float(window_rms(pred[steps], target, horizon).mean()))
    return float(np.mean(per_ep)) * MM if per_ep else float("nan")


def train_streaming(
    train_eps: Sequence[Episode],
    val_eps: Sequence[Episode],
    *,
    config: StreamingConfig | None = None,
    train_config: TrainConfig,
    layout: FeatureLayout | None = None,
    init: StreamingPredictor | str | Path | None = None,
    on_epoch: Callable[[EpochStats], None] | None = None,
    progress: bool = False,
) -> StreamingTrainResult:
    """Train the streaming model over whole episodes with truncated BPTT.

    Each epoch shuffles the training segments (see :class:`StreamingConfig`), runs
    ``episodes_per_batch`` of them side by side, and takes one optimiser step per chunk
    of ``config.chunk`` steps; the (h, c) state is carried to the next chunk, detached.
    The loss is the normalised MSE of the full horizon at every step after the warm-up.

    From :class:`~phri_intent.predict.train.TrainConfig` it reads ``epochs``, ``lr``,
    ``optimizer``, ``momentum``, ``weight_decay``, the LR schedule (``lr_factor``),
    ``grad_clip``, ``val_horizon``, ``augment_rotation``, ``augment_translation_m`` and
    ``seed``. ``batch_size``, ``stride`` and ``val_stride`` count windows, which this
    mode has none of: the batch is ``config.episodes_per_batch`` segments and every step
    is used; they are recorded in the provenance but have no effect.

    Args:
        train_eps: Training episodes (the normaliser is fitted on them unless ``init``).
        val_eps: Held-out episodes for model selection (may be empty).
        config: Architecture and TBPTT schedule; required unless ``init`` is given.
        train_config: A :class:`~phri_intent.predict.train.TrainConfig`.
        layout: Layout (default :class:`FeatureLayout`, or the initial model's).
        init: A streaming predictor or checkpoint path to continue from (not modified).
        on_epoch: Called with each epoch's stats (epoch 0 included); may raise.
        progress: tqdm progress bar on stderr.

    Returns:
        The best-validation predictor, the history, the best epoch and the wall time.

    Raises:
        ValueError: Inconsistent config / layout / init, or no training steps.
    """
    import copy
    import datetime as dt

    from phri_intent import __version__

    cfg = train_config
    start = _resolve_streaming_init(init)
    if start is not None:
        if config is not None and config != start.config:
            raise ValueError(
                f"config {config} differs from the initial model's {start.config}; "
                "pass config=None to continue training"
            )
        if layout is not None and layout != start.layout:
            raise ValueError(f"layout {layout} differs from the initial model's {start.layout}")
        config, layout = start.config, start.layout
    if config is None:
        raise ValueError("config is required when training from scratch (init=None)")
    layout = layout or FeatureLayout()
    val_h = validation_horizon(cfg, layout)
    train_ids = {e.meta.episode_id for e in train_eps}
    for e in val_eps:
        if e.meta.episode_id in train_ids:
            raise ValueError(
                f"episode {e.meta.episode_id!r} is both a training and a validation episode"
            )
    segs = _segments(train_eps, layout, config)
    if not segs:
        raise ValueError(
            f"no training steps: {len(train_eps)} episode(s), each needs more than "
            f"warmup + N = {config.warmup + layout.horizon} samples"
        )
    torch.manual_seed(cfg.seed)
    if start is None:
        predictor = StreamingPredictor(
            config, layout, fit_stream_normalizer(train_eps, layout, config)
        )
    else:
        predictor = StreamingPredictor(
            start.config,
            start.layout,
            start.normalizer,
            module=copy.deepcopy(start.module),
            name=start.name,
        )
    module = predictor.module
    params = trainable(module)
    opt = make_optimizer(params, cfg)
    gen = torch.Generator().manual_seed(cfg.seed)
    n_steps = int(sum(int(s.mask.sum()) for s in segs))

    def run_batch(group: Sequence[_Segment], train: bool) -> tuple[float, int]:
        feats, target, mask = _batch(group)  # (B, L, 4d), (B, L, N, d), (B, L)
        b, length = mask.shape
        if train and cfg.augment_rotation:
            feats, tf = rotate_augment(feats, target.reshape(b, -1, layout.dof), layout, gen)
            target = tf.reshape(target.shape)
        if train and cfg.augment_translation_m > 0:
            feats, tf = translate_augment(
                feats, target.reshape(b, -1, layout.dof), layout, cfg.augment_translation_m, gen
            )
            target = tf.reshape(target.shape)
        state: State | None = None
        total, count = 0.0, 0
        for c0 in range(0, length, config.chunk):
            f = feats[:, c0 : c0 + config.chunk]
            m = mask[:, c0 : c0 + config.chunk]
            prev = None if state is None else state[2]
            y, state = module.core(f, state)  # (B, C, N, d) normalised
            state = (state[0].detach(), state[1].detach(), state[2].detach())
            n_valid = int(m.sum())
            if n_valid == 0:
                continue
            err = (y - module.encode_target(f, target[:, c0 : c0 + config.chunk], prev)) ** 2
            loss = (err.mean(dim=(2, 3)) * m).sum() / n_valid
            if train:
                opt.zero_grad(set_to_none=True)
                loss.backward()
                if cfg.grad_clip > 0:
                    torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
                opt.step()
            total += float(loss.detach()) * n_valid
            count += n_valid
        return total, count

    def epoch_zero_loss() -> float:
        module.eval()
        total, count = 0.0, 0
        with torch.no_grad():
            for i in range(0, len(segs), config.episodes_per_batch):
                s, c = run_batch(segs[i : i + config.episodes_per_batch], train=False)
                total, count = total + s, count + c
        return total / max(count, 1)

    def train_epoch() -> float:
        order = torch.randperm(len(segs), generator=gen).tolist()
        total, count = 0.0, 0
        for i in range(0, len(order), config.episodes_per_batch):
            group = [segs[j] for j in order[i : i + config.episodes_per_batch]]
            s, c = run_batch(group, train=True)
            total, count = total + s, count + c
        return total / max(count, 1)

    loop = epoch_loop(
        module,
        opt,
        cfg,
        train_epoch=train_epoch,
        validate=lambda: streaming_validation_mm(predictor, val_eps, val_h),
        initial_loss=epoch_zero_loss,
        on_epoch=on_epoch,
        progress=progress,
        desc="train-streaming",
    )
    history, best_epoch, best_val, wall = loop.history, loop.best_epoch, loop.best_val, loop.wall_s
    predictor.provenance = {
        "mode": "train" if start is None else "continue",
        "train_episodes": [e.meta.episode_id for e in train_eps],
        "val_episodes": [e.meta.episode_id for e in val_eps],
        "train_config": cfg.to_dict(),
        "unused_train_keys": ["batch_size", "stride", "val_stride"],
        "n_train_steps": n_steps,
        "n_train_segments": len(segs),
        "best_epoch": int(best_epoch),
        "best_val_e_rms_mm": float(best_val),
        "val_horizon": int(val_h),
        "epochs_run": int(len(history) - 1),
        "wall_s": float(wall),
        "library_version": __version__,
        "created_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    }
    return StreamingTrainResult(predictor, history, best_epoch, wall)


def _resolve_streaming_init(
    init: StreamingPredictor | str | Path | None,
) -> StreamingPredictor | None:
    if init is None or isinstance(init, StreamingPredictor):
        return init
    from phri_intent.predict.checkpoint import load_predictor

    pred = load_predictor(init)
    if not isinstance(pred, StreamingPredictor):
        raise ValueError(
            f"init {init}: holds a {type(pred).__name__}, train_streaming continues only "
            "streaming checkpoints"
        )
    return pred
