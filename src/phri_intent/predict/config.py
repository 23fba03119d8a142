"""The learned predictors' configs and their one serialisation.

:class:`ModelConfig` (the window LSTM+FC, paper II-B) and :class:`StreamingConfig` (the
streaming LSTM+FC and its TBPTT schedule) are frozen dataclasses validated in
``__post_init__``. Every config of the library (these two, the ridge model's and the
trainer's) is written to and read from plain dicts (checkpoints, TOML presets) through
:class:`ConfigDict`: tuples become lists, and unknown keys are an error naming them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any, ClassVar, TypeVar

from phri_intent.data.windows import TARGETS as WINDOW_TARGETS
from phri_intent.predict.baselines import ACC_SAMPLES
from phri_intent.predict.intention import (
    ADVANCES,
    DEFAULT_ADVANCE,
    DEFAULT_DAMPING,
    DEFAULT_DIFF_SAMPLES,
    DEFAULT_LAG_S,
    DEFAULT_STIFFNESS,
    IntentionParams,
)
from phri_intent.robot import PAPER_DAMPING, PAPER_MASS
from phri_intent.validation import integer_in, positive_number

OUTPUTS = ("residual", "relative", "absolute")
BASES = ("constant-velocity", "hold", "impedance", "constant-acceleration", "intention")
#: What a model is trained to forecast (:data:`phri_intent.data.windows.TARGETS`): the
#: measured ``path`` (eq. 14's target) or the person's ``intention`` x_ref_h.
TARGETS = WINDOW_TARGETS
INPUTS = ("relative", "absolute")
REF_ORIGINS = ("x_T", "ref_T")
ACTIVATIONS = ("relu", "tanh")
STREAM_INPUTS = ("delta", "absolute")

#: Bases the streaming model decodes over (the window model's path rollouts). The rollouts
#: that need an acceleration (``impedance``, ``constant-acceleration``) carry the last
#: ``acc_samples`` velocities in the state, beside the previous position. The ``intention``
#: base (whose ``nominal`` advance reads two samples of the plan) is the window model's only.
STREAM_BASES: tuple[str, ...] = tuple(b for b in BASES if b != "intention")

#: Bases whose per-step rollout reads an acceleration estimate.
ACC_BASES = ("impedance", "constant-acceleration")

_C = TypeVar("_C")


def config_from_dict(
    cls: type[_C], d: dict[str, Any], *, where: str, tuples: tuple[str, ...] = ()
) -> _C:
    """A frozen config dataclass from a plain dict (a checkpoint's or a TOML table).

    Unknown keys are an error naming them and ``where``; the keys in ``tuples`` (JSON and
    TOML lists) become tuples; a bad value's error is prefixed with ``where``.
    """
    known = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(known)}")
    kwargs = {k: tuple(v) if k in tuples else v for k, v in d.items()}
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from exc


class ConfigDict:
    """``to_dict`` / ``from_dict`` for a frozen config dataclass (the one serialisation).

    A subclass names how its errors call it (``_where``) and its tuple fields
    (``_tuple_fields``), which are stored as lists.
    """

    _where: ClassVar[str] = "config"
    _tuple_fields: ClassVar[tuple[str, ...]] = ()

    def to_dict(self) -> dict[str, Any]:
        """Plain-python dict (lists, no tuples) for checkpoints and TOML presets."""
        d = asdict(self)  # type: ignore[call-overload]
        for name in self._tuple_fields:
            d[name] = list(getattr(self, name))
        return d

    @classmethod
    def from_dict(cls: type[_D], d: dict[str, Any], *, where: str | None = None) -> _D:
        """Build from a dict, rejecting unknown keys (naming them and ``where``)."""
        return config_from_dict(cls, d, where=where or cls._where, tuples=cls._tuple_fields)


_D = TypeVar("_D", bound=ConfigDict)


def _check_choices(
    config: object, where: str, choices: tuple[tuple[str, tuple[str, ...]], ...]
) -> None:
    """ValueError unless each named field holds one of its allowed values."""
    for name, allowed in choices:
        value = getattr(config, name)
        if value not in allowed:
            raise ValueError(f"{where}.{name} must be one of {list(allowed)}, got {value!r}")


@dataclass(frozen=True)
class _Network(ConfigDict):
    """The LSTM+FC fields (and the paper's defaults, II-B) both model configs start with.

    Attributes: see :class:`ModelConfig` (``hidden`` .. ``base``); the subclasses add theirs.
    """

    hidden: int = 250
    layers: int = 3
    fc: tuple[int, ...] = (250, 200)
    dropout: float = 0.0
    output: str = "residual"
    base: str = "constant-velocity"

    def _check_network(self, where: str) -> None:
        """Check the network's sizes (``where``: the config's name in errors).

        Raises:
            ValueError: ``hidden`` or ``layers`` not an integer >= 1, an ``fc`` width below
                1, ``dropout`` outside [0, 1) or ``zero_init_head`` not a bool.
        """
        for name in ("hidden", "layers"):
            integer_in(f"{where}.{name}", getattr(self, name), 1)
        if any(isinstance(w, bool) or not isinstance(w, int) or w < 1 for w in self.fc):
            raise ValueError(f"{where}.fc must be a list of integers >= 1, got {list(self.fc)!r}")
        if not 0.0 <= float(self.dropout) < 1.0:
            raise ValueError(f"{where}.dropout must be in [0, 1), got {self.dropout!r}")
        zero = getattr(self, "zero_init_head", True)
        if not isinstance(zero, bool):
            raise ValueError(f"{where}.zero_init_head must be true or false, got {zero!r}")


@dataclass(frozen=True)
class ModelConfig(_Network):
    """Architecture and parameterisation of the LSTM+FC predictor.

    Attributes:
        hidden: Units per LSTM layer (the paper: 250).
        layers: Stacked LSTM layers (the paper: 3).
        fc: Widths of the hidden FC layers after the LSTM; the output layer (N * dof) is
            added after them (the paper: ``(250, 200)``).
        dropout: Dropout probability between LSTM layers and between FC layers, in [0, 1).
        output: ``residual`` (over ``base``), ``relative`` (to x_T) or ``absolute``.
        base: Physical baseline the residual is taken over: ``constant-velocity``
            (x_T + xd_T * j * dt), ``hold`` (x_T), ``impedance`` (the robot's own model
            rolled forward, :class:`phri_intent.predict.baselines.PhysicalRollout`),
            ``constant-acceleration`` or ``intention`` (eq. 12 inverted,
            :class:`phri_intent.predict.intention.IntentionBaseline`). Only read when
            ``output="residual"``.
        target: What the model forecasts: ``path`` (the measured positions, eq. 14) or
            ``intention`` (the person's hidden x_ref_h; trained only on data that hold it).
        intention_stiffness: K_h of the ``intention`` base (N/m).
        intention_damping: C_h of the ``intention`` base (N s/m, >= 0).
        intention_advance: How the ``intention`` base carries its estimate over the
            horizon: ``hold``, ``velocity`` or ``nominal``.
        intention_lag_s: The muscles' lag tau_a the ``intention`` base undoes (s).
        intention_diff_samples: Samples of its force difference (du_h/dt).
        base_mass: Inertia M of the ``impedance`` base (kg, every axis; the paper: 10).
        base_damping: Damping C of the ``impedance`` base (Ns/m, every axis; the paper: 100).
        acc_samples: Samples L of the acceleration estimate of the ``impedance`` and
            ``constant-acceleration`` bases, ``a_T = (xd_T - xd_{T-L}) / (L dt)``.
        residual_gain: Per-step weights in [0, 1] on the learned residual at inference
            (N values; empty: 1 everywhere), fitted on validation windows by
            :func:`phri_intent.predict.calibrate.calibrate_residual` so that a step where
            the correction does not help falls back towards the base. Training fits the
            unweighted residual; only ``output="residual"`` models take one.
        inputs: ``relative``: window positions given as x - x_T; ``absolute``: as measured.
        ref_origin: With relative inputs, the origin the nominal reference is expressed
            from: ``x_T`` (so it carries the person's deviation from the plan) or
            ``ref_T`` (only the plan's own recent motion).
        activation: Nonlinearity between FC layers, ``relu`` or ``tanh``.
        zero_init_head: Initialise the last FC layer to zero, so that an untrained residual
            model equals its baseline.
    """

    _where: ClassVar[str] = "model config"
    _tuple_fields: ClassVar[tuple[str, ...]] = ("fc", "residual_gain")

    inputs: str = "relative"
    ref_origin: str = "x_T"
    activation: str = "relu"
    zero_init_head: bool = True
    base_mass: float = PAPER_MASS
    base_damping: float = PAPER_DAMPING
    acc_samples: int = ACC_SAMPLES
    residual_gain: tuple[float, ...] = ()
    target: str = "path"
    intention_stiffness: float = DEFAULT_STIFFNESS
    intention_damping: float = DEFAULT_DAMPING
    intention_advance: str = DEFAULT_ADVANCE
    intention_lag_s: float = DEFAULT_LAG_S
    intention_diff_samples: int = DEFAULT_DIFF_SAMPLES

    def __post_init__(self) -> None:
        object.__setattr__(self, "fc", tuple(self.fc))
        try:
            params = self.intention_params()
        except ValueError as exc:
            raise ValueError(str(exc).replace("intention.", "model.intention_")) from exc
        object.__setattr__(self, "intention_stiffness", params.stiffness)
        object.__setattr__(self, "intention_damping", params.damping)
        object.__setattr__(self, "intention_lag_s", params.lag_s)
        gain = tuple(float(g) for g in self.residual_gain)
        if not all(0.0 <= g <= 1.0 for g in gain):
            raise ValueError(f"model.residual_gain must hold values in [0, 1], got {list(gain)!r}")
        if gain and self.output != "residual":
            raise ValueError("model.residual_gain needs output = 'residual'")
        object.__setattr__(self, "residual_gain", gain)
        for name in ("base_mass", "base_damping"):
            object.__setattr__(self, name, positive_number(f"model.{name}", getattr(self, name)))
        integer_in("model.acc_samples", self.acc_samples, 1)
        self._check_network("model")
        _check_choices(
            self,
            "model",
            (
                ("output", OUTPUTS),
                ("base", BASES),
                ("inputs", INPUTS),
                ("ref_origin", REF_ORIGINS),
                ("activation", ACTIVATIONS),
                ("target", TARGETS),
                ("intention_advance", ADVANCES),
            ),
        )

    def intention_params(self) -> IntentionParams:
        """The ``intention`` base's K_h, C_h and advance."""
        return IntentionParams(
            stiffness=self.intention_stiffness,
            damping=self.intention_damping,
            advance=self.intention_advance,
            lag_s=self.intention_lag_s,
            diff_samples=self.intention_diff_samples,
        )


@dataclass(frozen=True)
class StreamingConfig(_Network):
    """Architecture of the streaming LSTM+FC and its TBPTT training schedule.

    Attributes:
        hidden: Units per LSTM layer (the paper's window model: 250).
        layers: Stacked LSTM layers (the paper: 3).
        fc: Widths of the hidden FC layers; the output layer (N * dof) is added after.
        dropout: Dropout between LSTM layers and between FC layers, in [0, 1).
        output: ``residual`` (over ``base``), ``relative`` (to x_t) or ``absolute``.
        base: ``constant-velocity``, ``hold``, ``impedance`` or ``constant-acceleration``;
            read when ``output="residual"`` (see :class:`ModelConfig`).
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

    _where: ClassVar[str] = "streaming config"
    _tuple_fields: ClassVar[tuple[str, ...]] = ("fc",)

    inputs: str = "delta"
    activation: str = "relu"
    zero_init_head: bool = True
    chunk: int = 125
    warmup: int = 25
    episodes_per_batch: int = 4
    max_segment: int = 500
    base_mass: float = PAPER_MASS
    base_damping: float = PAPER_DAMPING
    acc_samples: int = ACC_SAMPLES

    def __post_init__(self) -> None:
        object.__setattr__(self, "fc", tuple(self.fc))
        self.output_config()  # validates base_mass, base_damping and acc_samples
        self._check_network("streaming")
        for name in ("chunk", "episodes_per_batch"):
            integer_in(f"streaming.{name}", getattr(self, name), 1)
        for name in ("warmup", "max_segment"):
            integer_in(f"streaming.{name}", getattr(self, name), 0)
        if 0 < self.max_segment <= self.warmup:
            raise ValueError(
                f"streaming.max_segment ({self.max_segment}) must exceed warmup ({self.warmup})"
            )
        _check_choices(
            self,
            "streaming",
            (
                ("output", OUTPUTS),
                ("base", STREAM_BASES),
                ("inputs", STREAM_INPUTS),
                ("activation", ACTIVATIONS),
            ),
        )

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

        Used to call :func:`~phri_intent.predict.window.base_prediction` so both modes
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
        return self.acc_samples if self.output == "residual" and self.base in ACC_BASES else 0
