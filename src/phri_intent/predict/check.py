"""The predictor checker: hold any predictor, yours included, to the ``Predictor`` interface.

As Gymnasium ships ``check_env`` and scikit-learn ``check_estimator``, this is library code:
the conformance test runs it over every kind the library offers, and a user runs it on their
own class before handing it to the simulator, an evaluation or the server::

    from phri_intent.predict.check import check_predictor
    check_predictor(MyPredictor(layout))            # raises PredictorCheckError if not

What it holds a predictor to (:class:`~phri_intent.predict.base.Predictor`):

* **protocol members**: a non-empty ``name`` (str), a ``layout``
  (:class:`~phri_intent.data.layout.FeatureLayout`), a callable ``predict``;
* **shape and type**: ``predict`` of (B, k, 4*dof) windows returns (B, N, dof) float64, with
  and without ``ref_future``, for B = 1 and B > 1;
* **finiteness**: no NaN or inf on finite input;
* **no hidden state**: a batch forecasts what its windows do one by one, and a second call
  what the first did;
* **units**: positions are absolute, in metres: the first forecast step lies within
  :data:`MAX_FIRST_STEP_M` of the window's last position (a forecast in mm, or relative to
  x_T, fails here);
* **bad input**: a window of the wrong shape is refused with a ValueError;
* where it applies: **streaming** (``reset`` / ``step`` after a window's k samples
  forecasts what ``predict`` does), **episode-aware** (``for_episode`` returns a predictor
  of the same name and layout that forecasts in shape), a **checkpoint round trip** (a
  predictor with ``to_checkpoint`` reloads to the same forecasts), and **determinism** (a
  second construction by ``rebuild`` forecasts the same, bit for bit).
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.data.layout import FeatureLayout, Windows
from phri_intent.data.windows import make_windows
from phri_intent.predict.base import EpisodeAware, Predictor, is_streaming
from phri_intent.robot import PAPER_DAMPING, PAPER_MASS

#: Largest distance (m) between a window's last position and the first forecast step: a
#: person moves at most a few m/s, so anything further is a unit or frame error.
MAX_FIRST_STEP_M = 1.0

#: How close a batched forecast must come to the same windows one by one (m; float32 models).
BATCH_ATOL = 1e-6

#: How close ``step`` over a window's k samples must come to ``predict`` (m; float32 models).
STEP_ATOL = 1e-6


class PredictorCheckError(ValueError):
    """A predictor does not meet the interface; the message names the predictor and the rule."""


def probe_episode(layout: FeatureLayout, *, seed: int = 0, windows: int = 6) -> Episode:
    """A smooth, plausible episode in ``layout`` to probe a predictor with.

    A sum of sines per axis (a few cm, about 1 Hz), its exact velocity, the force of the
    paper's impedance (10 kg, 100 Ns/m) moving along it and a nominal reference 1 cm off.
    Its metadata names a robot of 20 kg and 150 Ns/m, so that an episode-aware predictor
    (:class:`~phri_intent.predict.base.EpisodeAware`) has something to specialise to.

    Args:
        layout: The predictor's layout.
        seed: Seed of the sines' amplitudes, frequencies and phases.
        windows: How many windows (stride 4) the episode must hold, >= 1.
    """
    rng = np.random.default_rng(seed)
    k, n, d, dt = layout.window, layout.horizon, layout.dof, layout.dt
    length = k + n + 4 * windows
    t = np.arange(length) * dt
    amp = rng.uniform(0.02, 0.06, size=(3, d))
    w = 2 * np.pi * rng.uniform(0.5, 2.0, size=(3, d))
    phase = rng.uniform(0, 2 * np.pi, size=(3, d))
    arg = w[None] * t[:, None, None] + phase[None]  # (T, 3, d)
    x = (amp * np.sin(arg)).sum(1) + rng.uniform(-0.3, 0.3, size=d)
    xd = (amp * w * np.cos(arg)).sum(1)
    xdd = -(amp * w**2 * np.sin(arg)).sum(1)
    nan = np.full_like(x, np.nan)
    meta = EpisodeMeta("probe", source="sim", robot_mass=(20.0,) * d, robot_damping=(150.0,) * d)
    u_h = PAPER_MASS * xdd + PAPER_DAMPING * xd
    return Episode(t=t, x=x, xd=xd, u_h=u_h, u_r=nan, x_ref_r=x + 0.01, x_ref_h=nan, meta=meta)


def probe_windows(layout: FeatureLayout, *, seed: int = 0, windows: int = 6) -> Windows:
    """The windows (stride 4) of :func:`probe_episode`: features, target, ref_future (m)."""
    return make_windows([probe_episode(layout, seed=seed, windows=windows)], layout, stride=4)


def _fail(name: str, rule: str) -> PredictorCheckError:
    return PredictorCheckError(f"predictor {name!r}: {rule}")


def _check_members(predictor: object) -> str:
    name = getattr(predictor, "name", None)
    if not isinstance(name, str) or not name:
        raise PredictorCheckError(
            f"{type(predictor).__name__}: the protocol member 'name' must be a non-empty str, "
            f"got {name!r}"
        )
    layout = getattr(predictor, "layout", None)
    if not isinstance(layout, FeatureLayout):
        raise _fail(name, f"the protocol member 'layout' must be a FeatureLayout, got {layout!r}")
    if not callable(getattr(predictor, "predict", None)):
        raise _fail(name, "the protocol member 'predict' is missing or not callable")
    if not isinstance(predictor, Predictor):
        raise _fail(name, "is not a phri_intent.predict.base.Predictor")
    return name


def _check_forecast(name: str, layout: FeatureLayout, out: object, b: int, what: str) -> np.ndarray:
    n, d = layout.horizon, layout.dof
    if not isinstance(out, np.ndarray):
        raise _fail(name, f"{what} must return a numpy array, got {type(out).__name__}")
    if out.shape != (b, n, d):
        raise _fail(name, f"{what} must return shape (B, N, dof) = {(b, n, d)}, got {out.shape}")
    if out.dtype != np.float64:
        raise _fail(name, f"{what} must return float64 positions, got {out.dtype}")
    if not np.all(np.isfinite(out)):
        raise _fail(name, f"{what} returned NaN or inf on finite input")
    return out


def _close(name: str, a: np.ndarray, b: np.ndarray, atol: float, rule: str) -> None:
    gap = float(np.max(np.abs(a - b))) if a.size else 0.0
    if not gap <= atol:
        raise _fail(name, f"{rule} (largest difference {gap:.3g} m, tolerance {atol:g} m)")


def _check_streaming(predictor: object, name: str, w: Windows, full: np.ndarray) -> None:
    layout = w.layout
    predictor.reset(len(w))  # type: ignore[attr-defined]
    out: object = None
    for i in range(layout.window):
        out = predictor.step(w.features[:, i])  # type: ignore[attr-defined]
    got = _check_forecast(name, layout, out, len(w), "step")
    _close(name, got, full, STEP_ATOL, "step over a window's k samples differs from predict")


def _check_specialised(predictor: EpisodeAware, name: str, w: Windows) -> None:
    spec = predictor.for_episode(probe_episode(w.layout))
    if not isinstance(spec, Predictor) or spec.name != name or spec.layout != w.layout:
        raise _fail(
            name,
            "for_episode must return a Predictor with the same name and layout, got "
            f"{type(spec).__name__} {getattr(spec, 'name', None)!r}",
        )
    _check_forecast(name, w.layout, spec.predict(w.features), len(w), "for_episode(ep).predict")


def _check_round_trip(predictor: object, name: str, w: Windows, full: np.ndarray) -> None:
    from phri_intent.predict.checkpoint import (
        save_checkpoint,  # torch: only when there is a checkpoint
    )
    from phri_intent.predict.load import load_predictor

    with tempfile.TemporaryDirectory() as tmp:
        again = load_predictor(save_checkpoint(Path(tmp) / "round-trip.pt", predictor))  # type: ignore[arg-type]
    if type(again) is not type(predictor) or again.name != name:
        raise _fail(name, f"its checkpoint reloads as {type(again).__name__} {again.name!r}")
    if again.layout != w.layout:
        raise _fail(name, f"its checkpoint reloads with layout {again.layout}")
    if not np.array_equal(again.predict(w.features, w.ref_future), full):
        raise _fail(name, "its checkpoint reloads to other forecasts")


def check_predictor(
    predictor: object,
    windows: Windows | None = None,
    *,
    rebuild: Callable[[], object] | None = None,
    round_trip: bool = True,
) -> None:
    """Check that ``predictor`` meets the :class:`~phri_intent.predict.base.Predictor` rules.

    Args:
        predictor: Any object meant as a predictor.
        windows: Windows in the predictor's layout to probe it with (at least 2); None:
            :func:`probe_windows` of its layout.
        rebuild: Builds the same predictor again (same seeds); when given, its forecasts
            must equal ``predictor``'s bit for bit.
        round_trip: Save and reload a predictor that has ``to_checkpoint``.

    Raises:
        PredictorCheckError: The first rule it breaks (see the module docstring), with the
            predictor's name and what was expected.
    """
    name = _check_members(predictor)
    p: Predictor = predictor  # type: ignore[assignment]
    layout = p.layout
    w = probe_windows(layout) if windows is None else windows
    if w.layout != layout:
        raise _fail(name, f"layout {layout} differs from the probe windows' {w.layout}")
    if len(w) < 2:
        raise PredictorCheckError(f"check_predictor needs at least 2 windows, got {len(w)}")
    for b in (1, len(w)):
        for ref in (None, w.ref_future[:b]):
            what = f"predict(B = {b}, ref_future={'None' if ref is None else 'given'})"
            _check_forecast(name, layout, p.predict(w.features[:b], ref), b, what)
    full = p.predict(w.features, w.ref_future)
    single = np.concatenate(
        [p.predict(w.features[i : i + 1], w.ref_future[i : i + 1]) for i in range(len(w))]
    )
    _close(
        name,
        full,
        single,
        BATCH_ATOL,
        "a batch forecasts other than its windows one by one (hidden state?)",
    )
    if not np.array_equal(p.predict(w.features, w.ref_future), full):
        raise _fail(name, "a second predict call differs from the first (hidden state?)")
    jump = float(np.abs(full[:, 0] - w.features[:, -1, layout.group("x")]).max())
    if not jump < MAX_FIRST_STEP_M:
        raise _fail(
            name,
            f"the first forecast step lies {jump:.3g} from the last position; positions must be "
            f"absolute and in m (within {MAX_FIRST_STEP_M} m)",
        )
    bad = np.zeros((1, layout.window + 1, layout.n_features))
    try:
        p.predict(bad)
    except ValueError:
        pass
    else:
        raise _fail(name, f"predict accepted windows of shape {bad.shape}; expected a ValueError")
    if is_streaming(p):
        _check_streaming(p, name, w, full)
    if isinstance(p, EpisodeAware):
        _check_specialised(p, name, w)
    if round_trip and hasattr(p, "to_checkpoint"):
        _check_round_trip(p, name, w, full)
    if rebuild is not None:
        again = rebuild()
        if not np.array_equal(again.predict(w.features, w.ref_future), full):  # type: ignore[attr-defined]
            raise _fail(name, "a second construction (same seeds) forecasts otherwise")
