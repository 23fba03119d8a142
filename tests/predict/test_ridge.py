"""The linear residual over the rollout: closed-form fit, its floor, checkpoints, clipping."""

from pathlib import Path

import numpy as np
import pytest
from predict_synth import TINY, wavy_episode

from phri_intent.data.windows import make_windows
from phri_intent.metrics import horizon_errors
from phri_intent.predict.baselines import make_baseline
from phri_intent.predict.checkpoint import CheckpointError, save_checkpoint
from phri_intent.predict.load import load_predictor
from phri_intent.predict.normalizer import Normalizer
from phri_intent.predict.ridge import RidgeConfig, RidgeResidual, fit_ridge

CFG = RidgeConfig(history=12, every=3)


def _eps(seeds: range) -> list:
    return [wavy_episode(s, n=240) for s in seeds]


def test_zero_weights_are_the_rollout() -> None:
    w = make_windows(_eps(range(2)), TINY, stride=5)
    model = RidgeResidual(CFG, TINY, Normalizer.identity(2))
    np.testing.assert_allclose(
        model.predict(w.features), make_baseline("impedance", TINY).predict(w.features), atol=1e-12
    )


def test_fit_improves_on_its_base_and_picks_alpha_on_validation() -> None:
    # The wavy motion's force is exactly M a + C v, but it is not held: the rollout misses
    # the future change of force, which the history predicts (smooth sines).
    train, val = _eps(range(6)), _eps(range(6, 8))
    fit = fit_ridge(train, val, model_config=CFG, layout=TINY, alphas=(1e-6, 1e-2, 10.0), stride=2)
    scores = fit.val_e_rms_mm
    assert set(scores) == {1e-6, 1e-2, 10.0}
    assert fit.predictor.config.alpha == min(scores, key=lambda a: scores[a])
    n = TINY.horizon
    assert fit.val_horizons_mm[n] < 0.5 * fit.base_val_e_rms_mm[n]
    vw = make_windows(val, TINY)
    base = horizon_errors(make_baseline("impedance", TINY).predict(vw.features), vw.target, (n,))
    assert fit.val_horizons_mm[n] == pytest.approx(
        horizon_errors(fit.predictor.predict(vw.features), vw.target, (n,))[n][0] * 1000
    )
    assert base[n][0] * 1000 == pytest.approx(fit.base_val_e_rms_mm[n])


def test_checkpoint_round_trip_is_exact(tmp_path: Path) -> None:
    fit = fit_ridge(_eps(range(3)), None, model_config=CFG, layout=TINY)
    path = save_checkpoint(tmp_path / "ridge.pt", fit.predictor)
    back = load_predictor(path)
    assert isinstance(back, RidgeResidual) and back.config == CFG
    w = make_windows(_eps(range(5, 6)), TINY, stride=3)
    np.testing.assert_array_equal(back.predict(w.features), fit.predictor.predict(w.features))


def test_out_of_range_inputs_are_clipped_to_the_training_range() -> None:
    fit = fit_ridge(_eps(range(3)), None, model_config=CFG, layout=TINY)
    w = make_windows(_eps(range(4, 5)), TINY, stride=4)
    f = w.features.astype(np.float64).copy()
    f[:, :, TINY.group("u_h")] *= 1e6  # a force far outside anything seen in training
    correction = fit.predictor.predict(f) - make_baseline("impedance", TINY).predict(f)
    assert np.all(np.isfinite(correction))
    assert np.abs(correction).max() < 0.05  # m: bounded by the trained range, not 1e6 times


def test_bad_config_and_bad_checkpoints_are_named(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="ridge.base must be one of"):
        RidgeConfig(base="kalman")
    with pytest.raises(ValueError, match="ridge.alpha must be positive"):
        RidgeConfig(alpha=0.0)
    with pytest.raises(ValueError, match="ridge.every"):
        RidgeConfig(history=4, every=5)
    with pytest.raises(ValueError, match="exceeds the window"):
        RidgeResidual(RidgeConfig(history=50), TINY, Normalizer.identity(2))
    with pytest.raises(ValueError, match="weight must have shape"):
        RidgeResidual(CFG, TINY, Normalizer.identity(2), np.zeros((3, 3)))
    fit = fit_ridge(_eps(range(2)), None, model_config=CFG, layout=TINY)
    path = save_checkpoint(tmp_path / "r.pt", fit.predictor)
    import torch

    payload = torch.load(path, weights_only=True)
    del payload["state_dict"]["bounds"]
    torch.save(payload, tmp_path / "broken.pt")
    with pytest.raises(CheckpointError, match="broken.pt.*'weight' and 'bounds'"):
        load_predictor(tmp_path / "broken.pt")
