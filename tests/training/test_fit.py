"""The one fit interface: every built-in kind through ``fit``, and a toy kind added from here.

The toy kind shows what adding a predictor kind takes: its predictor, config and fit
function (here, in this file) and one ``register_kind`` call (plus ``register_loader`` to
save it). Nothing else in the library is touched, and the fitted predictor passes the
library's predictor checker, its checkpoint round trip included.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from predict_synth import TINY, TINY_MODEL, TINY_TRAIN, stream_episode, wavy_episode

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout
from phri_intent.data.windows import make_windows
from phri_intent.predict.base import check_windows
from phri_intent.predict.calibrate import calibrate_on_episodes
from phri_intent.predict.check import check_predictor
from phri_intent.predict.checkpoint import CheckpointError, checkpoint_payload, save_checkpoint
from phri_intent.predict.config import StreamingConfig
from phri_intent.predict.load import load_predictor, register_loader, unregister_loader
from phri_intent.predict.memory import TaskMemory, with_memory
from phri_intent.predict.ridge import RidgeConfig, fit_ridge
from phri_intent.training.fit import (
    KINDS,
    FinetuneFit,
    Fitted,
    KindRecipe,
    MemoryFit,
    RidgeFitConfig,
    StreamingFit,
    WindowFit,
    fit,
    register_kind,
    unregister_kind,
)
from phri_intent.training.streaming import train_streaming
from phri_intent.training.transfer import finetune
from phri_intent.training.window import train_model

torch.set_num_threads(1)

TRAIN = [wavy_episode(s) for s in range(3)]
VAL = [wavy_episode(10)]


# ---- a toy kind: everything it needs, in this file ----------------------------------------


@dataclass(frozen=True)
class DampedVelocityConfig:
    """The toy kind's config: how many training windows to read per episode at most."""

    stride: int = 2


class DampedVelocity:
    """x_T + g * xd_T * j * dt, with one gain g fitted by least squares."""

    kind = "damped-velocity"

    def __init__(self, layout: FeatureLayout, gain: float) -> None:
        self.name = "damped-velocity"
        self.layout = layout
        self.gain = gain

    def to_checkpoint(self) -> dict[str, Any]:
        return checkpoint_payload(
            kind=self.kind,
            config_dict={},
            state_dict={"gain": torch.tensor(self.gain, dtype=torch.float64)},
            normalizer_dict={},
            layout=self.layout,
        )

    @classmethod
    def from_checkpoint_dict(cls, d: dict[str, Any]) -> DampedVelocity:
        return cls(FeatureLayout.from_dict(d["layout"]), float(d["state_dict"]["gain"]))

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        f = check_windows(self.name, self.layout, features, np.float64)
        x_t, xd_t = f[:, -1, self.layout.group("x")], f[:, -1, self.layout.group("xd")]
        steps = np.arange(1, self.layout.horizon + 1) * self.layout.dt
        return x_t[:, None] + self.gain * xd_t[:, None] * steps[None, :, None]


def fit_damped_velocity(
    train: Sequence[Episode],
    val: Sequence[Episode],
    config: DampedVelocityConfig,
    layout: FeatureLayout | None,
) -> Fitted:
    layout = layout or FeatureLayout()
    w = make_windows(train, layout, stride=config.stride)
    x_t = w.features[:, -1, layout.group("x")].astype(np.float64)
    xd_t = w.features[:, -1, layout.group("xd")].astype(np.float64)
    steps = np.arange(1, layout.horizon + 1) * layout.dt
    lin = xd_t[:, None] * steps[None, :, None]  # (M, N, d)
    gain = float(np.sum(lin * (w.target - x_t[:, None])) / np.sum(lin * lin))
    return Fitted(DampedVelocity(layout, gain), {"windows": len(w)})


@pytest.fixture
def toy_kind() -> Iterator[str]:
    # The registration a new kind needs: its fit, and (to be saved) its checkpoint loader.
    register_kind("damped-velocity", DampedVelocityConfig, fit_damped_velocity)
    register_loader("damped-velocity", DampedVelocity.from_checkpoint_dict)
    yield "damped-velocity"
    unregister_kind("damped-velocity")
    unregister_loader("damped-velocity")


def test_a_new_kind_is_one_registration_and_passes_the_checker(
    toy_kind: str, tmp_path: Path
) -> None:
    fitted = fit(toy_kind, TRAIN, VAL, DampedVelocityConfig(stride=3), layout=TINY)
    p = fitted.predictor
    assert isinstance(p, DampedVelocity) and fitted.details == {
        "windows": fitted.details["windows"]
    }
    assert 0.0 < p.gain < 1.5  # a fitted number, not the constant-velocity 1
    check_predictor(p)  # with its checkpoint round trip (it has to_checkpoint)
    again = load_predictor(save_checkpoint(tmp_path / "toy.pt", p))
    assert isinstance(again, DampedVelocity) and again.gain == p.gain
    # A recipe over the kind is a row of any cross-validation protocol.
    row = KindRecipe("toy", toy_kind, DampedVelocityConfig())
    assert row.fit(TRAIN, VAL, TINY).predict(make_windows(VAL, TINY).features).shape[1:] == (8, 2)
    with pytest.raises(ValueError, match="already registered"):
        register_kind(toy_kind, DampedVelocityConfig, fit_damped_velocity)


def test_unregistered_kinds_are_gone(tmp_path: Path) -> None:
    assert "damped-velocity" not in KINDS
    with pytest.raises(CheckpointError, match="unknown checkpoint kind 'damped-velocity'"):
        save_checkpoint(tmp_path / "toy.pt", DampedVelocity(TINY, 0.5))


# ---- the built-in kinds: fit() gives what their own trainers give ---------------------------


def test_window_kind_is_train_model() -> None:
    got = fit("window", TRAIN, VAL, WindowFit(TINY_MODEL, TINY_TRAIN), layout=TINY)
    ref = train_model(TRAIN, VAL, model_config=TINY_MODEL, train_config=TINY_TRAIN, layout=TINY)
    w = make_windows(VAL, TINY, stride=3)
    np.testing.assert_array_equal(
        got.predictor.predict(w.features), ref.predictor.predict(w.features)
    )
    assert got.details.best_epoch == ref.best_epoch
    # Continuing from a model: its own config and layout.
    cont = fit("window", TRAIN, VAL, WindowFit(None, TINY_TRAIN, init=ref.predictor))
    with pytest.raises(ValueError, match="differs from the initial model's config"):
        fit("window", TRAIN, VAL, WindowFit(init=ref.predictor))  # the default architecture
    assert cont.predictor.layout == TINY and cont.predictor.provenance["mode"] == "continue"


def test_streaming_kind_is_train_streaming() -> None:
    from predict_synth import STREAM_LAYOUT

    train = [stream_episode(120, s, f"t{s}") for s in range(2)]
    val = [stream_episode(120, 9, "v")]
    cfg = StreamingConfig(hidden=8, layers=1, fc=(8,), chunk=40, warmup=5, max_segment=60)
    tc = replace(TINY_TRAIN, epochs=1)
    got = fit("streaming", train, val, StreamingFit(cfg, tc), layout=STREAM_LAYOUT)
    ref = train_streaming(train, val, model_config=cfg, train_config=tc, layout=STREAM_LAYOUT)
    w = make_windows(val, STREAM_LAYOUT, stride=9)
    np.testing.assert_array_equal(
        got.predictor.predict(w.features), ref.predictor.predict(w.features)
    )


def test_ridge_kind_with_the_calibration_step() -> None:
    cfg = RidgeFitConfig(RidgeConfig(history=12, every=3), alphas=(1e-3, 1e-1))
    got = fit("ridge", TRAIN, VAL, cfg, layout=TINY, calibrate=True)
    ref = fit_ridge(TRAIN, VAL, model_config=cfg.model, layout=TINY, alphas=cfg.alphas)
    cal_ref, cal = calibrate_on_episodes(ref.predictor, VAL)
    w = make_windows(VAL, TINY, stride=3)
    np.testing.assert_array_equal(got.predictor.predict(w.features), cal_ref.predict(w.features))
    assert got.calibration is not None and cal is not None
    np.testing.assert_array_equal(got.calibration.gain, cal.gain)
    # Without the step the model is the plain fit (no per-step weights).
    plain = fit("ridge", TRAIN, VAL, cfg, layout=TINY).predictor
    assert plain.config.residual_gain == () and got.predictor.config.residual_gain != ()


def test_finetune_and_memory_kinds() -> None:
    base = train_model(TRAIN, VAL, model_config=TINY_MODEL, train_config=TINY_TRAIN, layout=TINY)
    new, val = [wavy_episode(20)], [wavy_episode(21)]
    tc = replace(TINY_TRAIN, epochs=1)
    got = fit("finetune", new, val, FinetuneFit(base.predictor, tc, freeze="none"))
    ref = finetune(base.predictor, new, val, train_config=tc, freeze="none")
    w = make_windows(val, TINY, stride=3)
    np.testing.assert_array_equal(
        got.predictor.predict(w.features), ref.predictor.predict(w.features)
    )
    mem = fit("memory", new, (), MemoryFit(ref.predictor, k=5, radius=0.2))
    direct = with_memory(
        ref.predictor, TaskMemory.fit(ref.predictor, new, stride=2, k=5, radius=0.2)
    )
    np.testing.assert_array_equal(mem.predictor.predict(w.features), direct.predict(w.features))
    assert mem.details is None  # no cross-fitted score without cross_fit
    with pytest.raises(ValueError, match="layout"):
        fit("memory", new, (), MemoryFit(ref.predictor), layout=replace(TINY, horizon=4))
    with pytest.raises(ValueError, match="either given or cross-fitted"):
        MemoryFit(ref.predictor, radius=0.1, cross_fit=True)


def test_fit_refuses_unknown_kinds_and_foreign_configs() -> None:
    assert {"window", "streaming", "ridge", "finetune", "memory"} <= set(KINDS)
    with pytest.raises(ValueError, match="unknown predictor kind 'lasso'; registered: window"):
        fit("lasso", TRAIN)
    with pytest.raises(ValueError, match="takes a RidgeFitConfig config, got a WindowFit"):
        fit("ridge", TRAIN, VAL, WindowFit())


def test_old_keyword_names_still_work_with_a_warning() -> None:
    cfg = RidgeConfig(history=12, every=3)
    with pytest.warns(DeprecationWarning, match=r"fit_ridge\(config=...\) is deprecated"):
        old = fit_ridge(TRAIN, None, config=cfg, layout=TINY)  # type: ignore[call-arg]
    new = fit_ridge(TRAIN, None, model_config=cfg, layout=TINY)
    np.testing.assert_array_equal(old.predictor.weight, new.predictor.weight)
    with pytest.raises(TypeError, match="both config= .deprecated. and model_config="):
        fit_ridge(TRAIN, None, config=cfg, model_config=cfg, layout=TINY)  # type: ignore[call-arg]
