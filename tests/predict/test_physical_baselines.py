"""The physical rollouts (constant acceleration, impedance) and the bases built on them."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from predict_synth import TINY, TINY_MODEL, wavy_episode

from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.data.windows import make_windows
from phri_intent.predict.baselines import (
    PhysicalRollout,
    RolloutRobot,
    make_baseline,
    rollout_coefficients,
)
from phri_intent.predict.checkpoint import read_checkpoint, save_checkpoint
from phri_intent.predict.config import ModelConfig
from phri_intent.predict.evaluate import evaluate
from phri_intent.predict.load import load_predictor
from phri_intent.predict.window import LSTMPredictor, fit_normalizer
from phri_intent.robot import ImpedanceRobot

torch.set_num_threads(1)

M, C = 10.0, 100.0


def _episode(x: np.ndarray, xd: np.ndarray, u_h: np.ndarray, dt: float, **meta: object) -> Episode:
    return Episode(
        t=np.arange(len(x)) * dt,
        x=x,
        xd=xd,
        u_h=u_h,
        u_r=np.full_like(x, np.nan),
        x_ref_r=x.copy(),
        x_ref_h=np.full_like(x, np.nan),
        meta=EpisodeMeta("synthetic", **meta),  # type: ignore[arg-type]
    )


def _constant_force_episode(force: np.ndarray, n: int = 60) -> Episode:
    """The impedance robot (exact ZOH) under a constant force from rest at the origin."""
    robot = ImpedanceRobot([M, M], [C, C], [0.0, 0.0], TINY.dt)
    z = np.zeros((1, 4))
    zs = []
    for _ in range(n):
        zs.append(z[0].copy())
        z = robot.step(z, force[None, :], np.zeros((1, 2)))
    zz = np.array(zs)
    return _episode(zz[:, :2], zz[:, 2:], np.tile(force, (n, 1)), TINY.dt)


def test_impedance_coefficients_match_the_closed_form() -> None:
    # x(t) = x0 + F/C t + (v0 - F/C) tau (1 - e^{-t/tau}) with F = M a0 + C v0.
    x0, v0, a0 = np.array([0.1, -0.2]), np.array([0.05, -0.03]), np.array([0.4, 0.1])
    g, c = rollout_coefficients("impedance", TINY, robot=RolloutRobot((M,), (C,)))
    t = np.arange(1, TINY.horizon + 1)[:, None] * TINY.dt
    tau, f_over_c = M / C, (M * a0 + C * v0) / C
    expected = x0 + f_over_c * t + (v0 - f_over_c) * tau * (1 - np.exp(-t / tau))
    np.testing.assert_allclose(x0 + v0 * g + a0 * c, expected, atol=1e-15)
    # The velocity it implies tends to F / C (eq. 1 with K = 0: steady velocity F / C).
    g_long, c_long = rollout_coefficients(
        "impedance", replace(TINY, horizon=2000), robot=RolloutRobot((M,), (C,))
    )
    v_end = v0 + a0 * (c_long[-1] - c_long[-2]) / TINY.dt
    np.testing.assert_allclose(v_end, f_over_c, rtol=1e-3)


def test_impedance_rollout_reproduces_the_robot_under_a_constant_force() -> None:
    # With the acceleration estimated by a one-sample difference of the exact ZOH motion
    # (the mean over the last step, not the instantaneous value), the kinematic rollout is
    # within a few per cent of constant velocity's error; the true future is the rollout.
    ep = _constant_force_episode(np.array([12.0, -5.0]))
    w = make_windows([ep], TINY)
    kinematic = PhysicalRollout("impedance", TINY, acc_samples=1).predict(w.features)
    cv = make_baseline("constant-velocity", TINY).predict(w.features)
    assert np.abs(kinematic - w.target).max() < 0.05 * np.abs(cv - w.target).max()
    # The human-force variant knows F exactly: exact to float32 rounding.
    human = PhysicalRollout("impedance", TINY, force="human")
    np.testing.assert_allclose(human.predict(w.features), w.target, atol=2e-7)
    # ... and a wrong robot is visibly wrong.
    heavy = PhysicalRollout("impedance", TINY, robot=RolloutRobot((40.0,), (C,)), force="human")
    assert np.abs(heavy.predict(w.features) - w.target).max() > 1e-5


def test_constant_acceleration_is_exact_on_constant_acceleration_motion() -> None:
    dt, n = TINY.dt, 60
    t = np.arange(n) * dt
    a, v0 = np.array([0.3, -0.2]), np.array([0.01, 0.02])
    x = v0 * t[:, None] + 0.5 * a * t[:, None] ** 2
    ep = _episode(x, v0 + a * t[:, None], np.zeros_like(x), dt)
    w = make_windows([ep], TINY)
    for lag in (1, 3, 5):
        pred = PhysicalRollout("constant-acceleration", TINY, acc_samples=lag).predict(w.features)
        np.testing.assert_allclose(pred, w.target, atol=1e-6)


@pytest.mark.parametrize("name", ["constant-acceleration", "impedance"])
def test_streaming_equals_window(name: str) -> None:
    ep = wavy_episode(2)
    w = make_windows([ep], TINY)
    window = make_baseline(name, TINY)
    stream = make_baseline(name, TINY)
    assert isinstance(stream, PhysicalRollout)
    stream.reset(1)
    feats = w.features[:, -1, :]  # the last sample of each window = sample T
    first = int(w.step[0])
    from phri_intent.data.windows import episode_features

    all_feats = episode_features(ep).astype(np.float32)
    outs = {}
    for i in range(len(ep)):
        outs[i] = stream.step(all_feats[i : i + 1])
    expected = window.predict(w.features)
    got = np.stack([outs[int(s)][0] for s in w.step])
    np.testing.assert_allclose(got, expected, atol=1e-12)
    assert first >= 3 and feats.shape[1] == TINY.n_features


def test_episode_robot_is_used_by_evaluation() -> None:
    light = _constant_force_episode(np.array([8.0, 3.0]))
    ep = Episode(
        **{k: getattr(light, k) for k in ("t", "x", "xd", "u_h", "u_r", "x_ref_r", "x_ref_h")},
        meta=EpisodeMeta("with-robot", robot_mass=(M, M), robot_damping=(C, C)),
    )
    pr = PhysicalRollout("impedance", TINY, robot=RolloutRobot((30.0,), (C,)), force="human")
    assert pr.for_episode(ep).robot == RolloutRobot((M, M), (C, C))
    h = (TINY.horizon,)
    own = evaluate(pr, [ep], horizons=h).pooled_e_rms_mm[TINY.horizon]
    configured = evaluate(pr, [light], horizons=h).pooled_e_rms_mm[TINY.horizon]  # no robot
    assert own < 1e-3 < configured


def test_bad_robot_and_settings_are_named() -> None:
    with pytest.raises(ValueError, match="robot.mass must be positive"):
        RolloutRobot((0.0,), (C,))
    with pytest.raises(ValueError, match="robot.damping must be positive"):
        RolloutRobot((M,), (-1.0,))
    with pytest.raises(ValueError, match="model.base_damping must be positive"):
        ModelConfig(base="impedance", base_damping=0.0)
    with pytest.raises(ValueError, match="acc_samples must be in"):
        PhysicalRollout("impedance", TINY, acc_samples=TINY.window)
    with pytest.raises(ValueError, match="meta.robot_mass must be positive"):
        EpisodeMeta("e", robot_mass=(0.0, 1.0))
    with pytest.raises(ValueError, match=r"features must have shape \(B, 16, 8\)"):
        make_baseline("impedance", TINY).predict(np.zeros((2, 16, 6)))


@pytest.mark.parametrize("base", ["impedance", "constant-acceleration"])
def test_untrained_residual_model_is_its_base(base: str) -> None:
    cfg = replace(TINY_MODEL, base=base)
    w = make_windows([wavy_episode(0), wavy_episode(1)], TINY, stride=3)
    model = LSTMPredictor(cfg, TINY, fit_normalizer(w.features, w.target, TINY, cfg))
    np.testing.assert_allclose(
        model.predict(w.features), make_baseline(base, TINY).predict(w.features), atol=1e-6
    )


def test_checkpoint_of_an_older_base_loads_and_predicts_as_before(tmp_path: Path) -> None:
    cfg = replace(TINY_MODEL, zero_init_head=False)
    w = make_windows([wavy_episode(0)], TINY, stride=3)
    torch.manual_seed(0)
    model = LSTMPredictor(cfg, TINY, fit_normalizer(w.features, w.target, TINY, cfg))
    before = model.predict(w.features)
    path = save_checkpoint(tmp_path / "m.pt", model)
    payload = read_checkpoint(path)
    for key in ("base_mass", "base_damping", "acc_samples"):  # what an older release wrote
        del payload["config"][key]
    torch.save(payload, tmp_path / "old.pt")
    old = load_predictor(tmp_path / "old.pt")
    np.testing.assert_array_equal(old.predict(w.features), before)


def _stream_model(base: str, *, zero_head: bool) -> "StreamingLSTMPredictor":  # noqa: F821
    from phri_intent.predict.config import StreamingConfig
    from phri_intent.predict.streaming import StreamingLSTMPredictor
    from phri_intent.training.streaming import fit_stream_normalizer

    cfg = StreamingConfig(hidden=8, layers=1, fc=(8,), base=base, zero_init_head=zero_head)
    torch.manual_seed(0)
    eps = [wavy_episode(0), wavy_episode(1)]
    return StreamingLSTMPredictor(cfg, TINY, fit_stream_normalizer(eps, TINY, cfg))


@pytest.mark.parametrize("base", ["impedance", "constant-acceleration"])
def test_untrained_streaming_model_is_its_streaming_base(base: str) -> None:
    from phri_intent.data.windows import episode_features

    model = _stream_model(base, zero_head=True)
    feats = episode_features(wavy_episode(4)).astype(np.float32)
    roll = make_baseline(base, TINY)
    assert isinstance(roll, PhysicalRollout)
    roll.reset(1)
    model.reset(1)
    for i in range(40):
        np.testing.assert_allclose(
            model.step(feats[i : i + 1]), roll.step(feats[i : i + 1]), atol=2e-6
        )


def test_streaming_rollout_state_carries_across_calls() -> None:
    from phri_intent.data.windows import episode_features

    model = _stream_model("impedance", zero_head=False)
    feats = torch.as_tensor(episode_features(wavy_episode(5)).astype(np.float32))[None]
    whole, _ = model.module(feats, None)
    first, state = model.module(feats[:, :37], None)
    second, _ = model.module(feats[:, 37:], state)
    np.testing.assert_allclose(
        torch.cat([first, second], 1).detach().numpy(), whole.detach().numpy(), atol=1e-6
    )
    stepped = []
    model.reset(1)
    for i in range(feats.shape[1]):
        stepped.append(model.step(feats[0, i : i + 1].numpy()))
    np.testing.assert_allclose(np.concatenate(stepped), whole[0].detach().numpy(), atol=1e-6)


def test_onnx_streaming_model_with_the_impedance_base(tmp_path: Path) -> None:
    pytest.importorskip("onnxruntime", reason="onnxruntime not installed (extra 'onnx')")
    pytest.importorskip("onnx", reason="onnx not installed (extra 'onnx')")
    from phri_intent.data.windows import episode_features
    from phri_intent.runtime.onnx_backend import OnnxStreamingPredictor, export_onnx

    model = _stream_model("impedance", zero_head=False)
    onnx_model = OnnxStreamingPredictor(export_onnx(model, tmp_path / "s.onnx"))
    feats = episode_features(wavy_episode(6)).astype(np.float32)
    model.reset(1)
    onnx_model.reset(1)
    for i in range(30):
        np.testing.assert_allclose(
            onnx_model.step(feats[i : i + 1]), model.step(feats[i : i + 1]), atol=1e-5
        )
