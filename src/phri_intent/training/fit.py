"""One way to fit every learned predictor kind: ``fit(kind, train, validation, config)``.

Every learned kind is fitted through the same call, in the spirit of scikit-learn's
``fit``: training episodes to learn from, validation episodes to choose on (an epoch, a
ridge weight, a radius), and the kind's own frozen config::

    from phri_intent.training.fit import WindowFit, fit
    fitted = fit("window", train_eps, val_eps, WindowFit(model=ModelConfig(), train=tc))
    fitted.predictor.predict(windows.features)

The kinds are registered in one place, :data:`KINDS` below (``window``, ``streaming``,
``ridge``, ``finetune``, ``memory``); the residual calibration
(:func:`phri_intent.predict.calibrate.calibrate_residual`) is a step of any of them
(``calibrate=True``). Adding a kind is one file (its predictor, config and fit function)
plus one :func:`register_kind` call: see docs/extending.md, and
``tests/training/test_fit.py`` for a toy kind registered from the test file alone.

A :class:`Recipe` is a named way to get a predictor from a fold (the rows of the
cross-validation protocols); :class:`KindRecipe` is the one over a registered kind.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout
from phri_intent.predict.base import Predictor
from phri_intent.predict.calibrate import Calibration, calibrate_on_episodes
from phri_intent.predict.config import ModelConfig, StreamingConfig
from phri_intent.predict.memory import fit_memory, with_memory
from phri_intent.predict.ridge import RidgeConfig, fit_ridge
from phri_intent.predict.streaming import StreamingLSTMPredictor
from phri_intent.predict.window import LSTMPredictor
from phri_intent.training.config import TrainConfig
from phri_intent.training.streaming import train_streaming
from phri_intent.training.transfer import finetune
from phri_intent.training.window import train_model


@dataclass(frozen=True, eq=False)
class Fitted:
    """What :func:`fit` returns.

    Attributes:
        predictor: The fitted predictor (calibrated where asked and possible).
        details: The kind's own account of the fit: a
            :class:`~phri_intent.training.loop.TrainResult` (history, best epoch, wall time)
            for the LSTM kinds, a :class:`~phri_intent.predict.ridge.RidgeFit` for ``ridge``,
            the cross-fitted score (mm, or None) for ``memory``.
        calibration: The residual calibration's weights and errors, None where none was
            asked or the model has no residual (or no validation window) to calibrate.
    """

    predictor: Predictor
    details: Any = None
    calibration: Calibration | None = None


#: A kind's fit function: (train, validation, config, layout) -> :class:`Fitted`; the layout
#: is None where the caller gave none (the kind's default: :class:`FeatureLayout`'s, or that
#: of the model it starts from).
FitFunction = Callable[[Sequence[Episode], Sequence[Episode], Any, FeatureLayout | None], Fitted]


@dataclass(frozen=True)
class FitKind:
    """A registered predictor kind.

    Attributes:
        name: The kind's name (``fit``'s first argument).
        config_type: The class of its config; ``fit`` refuses any other.
        fit: Its fit function.
        summary: One line for listings.
    """

    name: str
    config_type: type
    fit: FitFunction
    summary: str = ""


#: Every registered kind by name: the one registry (filled below and by :func:`register_kind`).
KINDS: dict[str, FitKind] = {}


def register_kind(
    name: str, config_type: type, fit_function: FitFunction, *, summary: str = ""
) -> FitKind:
    """Register a predictor kind under ``name`` (the one registration a new kind needs).

    Args:
        name: The kind's name; must not be registered yet.
        config_type: The class of its config (a frozen dataclass).
        fit_function: ``(train, validation, config, layout) -> Fitted``.
        summary: One line for listings.

    Returns:
        The registration.

    Raises:
        ValueError: ``name`` is empty or already registered.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"a kind's name must be a non-empty str, got {name!r}")
    if name in KINDS:
        raise ValueError(f"predictor kind {name!r} is already registered")
    kind = FitKind(name, config_type, fit_function, summary)
    KINDS[name] = kind
    return kind


def unregister_kind(name: str) -> None:
    """Remove a registered kind (tests; a KeyError if there is none)."""
    del KINDS[name]


def fit(
    kind: str,
    train: Sequence[Episode],
    validation: Sequence[Episode] = (),
    config: Any = None,
    *,
    layout: FeatureLayout | None = None,
    calibrate: bool = False,
    calibration_episodes: Sequence[Episode] | None = None,
) -> Fitted:
    """Fit a predictor of a registered kind.

    Args:
        kind: A name of :data:`KINDS`.
        train: Training episodes.
        validation: Held-out episodes to choose on (may be empty where the kind allows).
        config: The kind's config (its ``config_type``); None: that type's defaults.
        layout: Window length, horizon, dof and dt (None: :class:`FeatureLayout`'s, or the
            initial model's for a kind that continues one).
        calibrate: Then shrink the residual per step towards its physical base on
            ``calibration_episodes`` (:func:`~phri_intent.predict.calibrate.calibrate_on_episodes`);
            a model without a residual is left as it is (``Fitted.calibration`` None).
        calibration_episodes: Where the calibration fits (None: ``validation``).

    Returns:
        :class:`Fitted`.

    Raises:
        ValueError: Unknown kind, or a config of another type (both named), or what the
            kind's own fit raises.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown predictor kind {kind!r}; registered: {', '.join(KINDS)}")
    reg = KINDS[kind]
    if config is None:
        config = reg.config_type()
    if not isinstance(config, reg.config_type):
        raise ValueError(
            f"predictor kind {kind!r} takes a {reg.config_type.__name__} config, got a "
            f"{type(config).__name__}"
        )
    fitted = reg.fit(list(train), list(validation), config, layout)
    if not calibrate:
        return fitted
    on = validation if calibration_episodes is None else calibration_episodes
    model, cal = calibrate_on_episodes(fitted.predictor, list(on))
    return Fitted(model, fitted.details, cal)


class Recipe(Protocol):
    """A named way to get a predictor from a fold's training trials (a protocol's row)."""

    @property
    def name(self) -> str:
        """Row name in tables (``impedance``, ``ridge``, ``sim+ft-all``, ...)."""
        ...

    @property
    def learned(self) -> bool:
        """Whether it learns anything from the trials."""
        ...

    def fit(
        self, train: Sequence[Episode], val: Sequence[Episode], layout: FeatureLayout
    ) -> Predictor:
        """The predictor for a fold: ``train`` pieces to learn from, ``val`` blocks to select."""
        ...


@dataclass(frozen=True)
class KindRecipe:
    """A :class:`Recipe` over a registered kind: ``fit(kind, train, val, config)``.

    Attributes:
        name: Row name.
        kind: A name of :data:`KINDS`.
        config: The kind's config.
        learned: Always True (a registered kind learns from the trials).
    """

    name: str
    kind: str
    config: Any = None
    learned: bool = True

    def fit(
        self, train: Sequence[Episode], val: Sequence[Episode], layout: FeatureLayout
    ) -> Predictor:
        """The kind fitted on the fold."""
        return fit(self.kind, train, val, self.config, layout=layout).predictor


# ---- the built-in kinds -------------------------------------------------------------------


def _check_layout(kind: str, start: Predictor, layout: FeatureLayout | None) -> None:
    """ValueError where a layout is given and differs from the model the kind starts from."""
    if layout is not None and layout != start.layout:
        raise ValueError(
            f"{kind}: the model it starts from has layout {start.layout}, not {layout}"
        )


@dataclass(frozen=True, eq=False)
class WindowFit:
    """Config of kind ``window``: the LSTM+FC over windows (:func:`train_model`).

    Attributes:
        model: Architecture; None to continue ``init`` with its own (one that differs from
            the initial model's is refused).
        train: Optimisation settings.
        init: A window predictor to continue from (not modified).
        init_source: How ``init`` is named in the provenance (e.g. its checkpoint path).
        progress: A tqdm bar on stderr.
    """

    model: ModelConfig | None = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    init: LSTMPredictor | None = None
    init_source: str | None = None
    progress: bool = False


@dataclass(frozen=True, eq=False)
class StreamingFit:
    """Config of kind ``streaming``: the streaming LSTM+FC, TBPTT (:func:`train_streaming`).

    Attributes:
        model: Architecture and TBPTT schedule; None to continue ``init`` with its own.
        train: Optimisation settings.
        init: A streaming predictor to continue from (not modified).
        progress: A tqdm bar on stderr.
    """

    model: StreamingConfig | None = field(default_factory=StreamingConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    init: StreamingLSTMPredictor | None = None
    progress: bool = False


@dataclass(frozen=True)
class RidgeFitConfig:
    """Config of kind ``ridge``: the linear residual, closed form (:func:`fit_ridge`).

    Attributes:
        model: The model; its ``alpha`` is used without validation episodes.
        alphas: Ridge weights tried on the validation episodes (None: ``ridge.ALPHAS``).
        stride: Step between training windows (samples).
        name: The predictor's name.
    """

    model: RidgeConfig = field(default_factory=RidgeConfig)
    alphas: tuple[float, ...] | None = None
    stride: int = 2
    name: str = "ridge"


def _fit_ridge(
    train: Sequence[Episode],
    val: Sequence[Episode],
    cfg: RidgeFitConfig,
    layout: FeatureLayout | None,
) -> Fitted:
    res = fit_ridge(
        train,
        val or None,
        model_config=cfg.model,
        layout=layout,
        alphas=cfg.alphas,
        stride=cfg.stride,
        name=cfg.name,
    )
    return Fitted(res.predictor, res)


@dataclass(frozen=True, eq=False)
class FinetuneFit:
    """Config of kind ``finetune``: a pre-trained window model adapted (:func:`finetune`).

    Attributes:
        pretrained: The model to start from (M_K; not modified).
        train: Optimisation settings.
        freeze: ``lstm`` (the paper) or ``none``.
        target: What the result forecasts (None: the pre-trained model's target).
        progress: A tqdm bar on stderr.
    """

    pretrained: LSTMPredictor
    train: TrainConfig = field(default_factory=TrainConfig)
    freeze: str = "lstm"
    target: str | None = None
    progress: bool = False


def _fit_trained(
    train: Sequence[Episode],
    val: Sequence[Episode],
    cfg: WindowFit | StreamingFit | FinetuneFit,
    layout: FeatureLayout | None,
) -> Fitted:
    """Kinds ``window``, ``streaming`` and ``finetune``: one trainer call, own arguments bound."""
    trainer: Callable[..., Any]
    if isinstance(cfg, FinetuneFit):
        _check_layout("finetune", cfg.pretrained, layout)
        trainer = functools.partial(finetune, cfg.pretrained, freeze=cfg.freeze, target=cfg.target)
    elif isinstance(cfg, WindowFit):
        trainer = functools.partial(train_model, init_source=cfg.init_source)
    else:
        trainer = functools.partial(train_streaming)
    if not isinstance(cfg, FinetuneFit):
        trainer = functools.partial(trainer, model_config=cfg.model, layout=layout, init=cfg.init)
    res = trainer(train, val, train_config=cfg.train, progress=cfg.progress)
    return Fitted(res.predictor, res)


@dataclass(frozen=True, eq=False)
class MemoryFit:
    """Config of kind ``memory``: a task memory over a fitted predictor (:func:`fit_memory`).

    Attributes:
        inner: The predictor whose errors are stored and corrected.
        k: Neighbours averaged per query.
        tau: Seconds that scale velocity into the state key (s).
        stride: Step between the stored windows (samples).
        radius: Radius (m) without cross-fitting (None: ``memory.RADII[0]``).
        cross_fit: Choose the radius by cross-fitting on the validation episodes, which must
            then be the training trials' blocks (``<trial id>[...]``, as
            :func:`phri_intent.data.windows.split_validation` names them).
    """

    inner: Predictor
    k: int = 20
    tau: float = 1.0
    stride: int = 2
    radius: float | None = None
    cross_fit: bool = False

    def __post_init__(self) -> None:
        if self.cross_fit and self.radius is not None:
            raise ValueError(
                f"memory: radius={self.radius} with cross_fit=True; the radius is either given "
                "or cross-fitted, not both"
            )


def _fit_memory(
    train: Sequence[Episode], val: Sequence[Episode], cfg: MemoryFit, layout: FeatureLayout | None
) -> Fitted:
    _check_layout("memory", cfg.inner, layout)
    memory, score = fit_memory(
        cfg.inner,
        train,
        blocks=val if cfg.cross_fit else None,
        radius=cfg.radius,
        k=cfg.k,
        tau=cfg.tau,
        stride=cfg.stride,
    )
    return Fitted(with_memory(cfg.inner, memory), score)


register_kind("window", WindowFit, _fit_trained, summary="LSTM+FC over windows (the paper)")
register_kind("streaming", StreamingFit, _fit_trained, summary="streaming LSTM+FC, TBPTT")
register_kind("ridge", RidgeFitConfig, _fit_ridge, summary="linear residual, closed form")
register_kind("finetune", FinetuneFit, _fit_trained, summary="a pre-trained model adapted")
register_kind("memory", MemoryFit, _fit_memory, summary="task memory over a predictor")
