import numpy as np
import pytest
from predict_synth import TINY, linear_episode, wavy_episode

from phri_intent.data.layout import FeatureLayout
from phri_intent.data.windows import make_windows
from phri_intent.predict.base import Predictor
from phri_intent.predict.baselines import ConstantVelocity
from phri_intent.predict.memory import (
    MemoryPredictor,
    StreamingMemoryPredictor,
    TaskMemory,
    with_memory,
)


def test_memory_recalls_the_exact_future_of_a_state_it_stored() -> None:
    ep = wavy_episode(0)
    hold_v = ConstantVelocity(TINY)
    mem = TaskMemory.fit(hold_v, [ep], stride=1, k=1, radius=1e6)
    w = make_windows([ep], TINY)
    pred = MemoryPredictor(hold_v, mem).predict(w.features)
    # k = 1 and the same states: the stored error is the whole error of constant velocity.
    np.testing.assert_allclose(pred, w.target, atol=1e-9)
    assert np.abs(hold_v.predict(w.features) - w.target).max() > 1e-4  # it had something to fix


def test_correction_fades_far_from_the_stored_states() -> None:
    hold_v = ConstantVelocity(TINY)
    mem = TaskMemory.fit(hold_v, [wavy_episode(0)], stride=1, k=5, radius=0.01)
    near = make_windows([wavy_episode(0)], TINY).features
    far = near.copy()
    far[:, :, TINY.group("x")] += 1.0  # the same motion 1.4 m away
    c_near, c_far = mem.correction(near), mem.correction(far)
    assert np.abs(c_near).max() > 1e-4
    assert np.abs(c_far).max() < 1e-12
    # A non-finite state gets no correction (and does not break the others).
    bad = near[:3].copy()
    bad[1, -1, 0] = np.nan
    c_bad = mem.correction(bad)
    assert np.all(c_bad[1] == 0.0)
    np.testing.assert_array_equal(c_bad[[0, 2]], c_near[[0, 2]])


def test_memory_helps_on_another_repetition_of_the_same_path() -> None:
    # The same path twice with a small offset: the memory of the first fixes the second.
    a, b = wavy_episode(3), wavy_episode(3)
    b.x[:] += 0.002
    b.x_ref_r[:] += 0.002
    hold_v = ConstantVelocity(TINY)
    mp = MemoryPredictor(hold_v, TaskMemory.fit(hold_v, [a], stride=1, k=1, radius=0.05))
    w = make_windows([b], TINY)
    err_vel = np.abs(hold_v.predict(w.features) - w.target).mean()
    err_mem = np.abs(mp.predict(w.features) - w.target).mean()
    assert err_mem < 0.1 * err_vel
    assert isinstance(mp, Predictor) and mp.name == "constant-velocity+memory"


def test_save_load_round_trip(tmp_path) -> None:
    mem = TaskMemory.fit(ConstantVelocity(TINY), [wavy_episode(1)], k=4, tau=0.5, radius=0.03)
    path = tmp_path / "mem.npz"
    mem.save(path)
    back = TaskMemory.load(path)
    assert (back.k, back.tau, back.radius, back.layout) == (4, 0.5, 0.03, TINY)
    f = make_windows([wavy_episode(2)], TINY).features
    np.testing.assert_array_equal(back.correction(f), mem.correction(f))
    assert not list(tmp_path.glob("*.tmp"))


def test_load_errors_name_the_file_and_field(tmp_path) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="bad.npz"):
        TaskMemory.load(bad)
    partial = tmp_path / "partial.npz"
    np.savez(partial, keys=np.zeros((3, 4)))
    with pytest.raises(ValueError, match="partial.npz.*'errors'|partial.npz.*lacks"):
        TaskMemory.load(partial)


def test_bad_shapes_and_settings_are_refused() -> None:
    n, d = TINY.horizon, TINY.dof
    ok_keys, ok_err = np.zeros((3, 2 * d)), np.zeros((3, n, d))
    with pytest.raises(ValueError, match="keys"):
        TaskMemory(TINY, np.zeros((3, 3)), ok_err)
    with pytest.raises(ValueError, match="errors"):
        TaskMemory(TINY, ok_keys, np.zeros((3, n + 1, d)))
    with pytest.raises(ValueError, match="NaN"):
        TaskMemory(TINY, np.full((3, 2 * d), np.nan), ok_err)
    with pytest.raises(ValueError, match="k must"):
        TaskMemory(TINY, ok_keys, ok_err, k=0)
    with pytest.raises(ValueError, match="positive"):
        TaskMemory(TINY, ok_keys, ok_err, radius=0.0)
    mem = TaskMemory(TINY, ok_keys, ok_err)
    with pytest.raises(ValueError, match="windows"):
        mem.correction(np.zeros((2, TINY.window, 3)))
    other = FeatureLayout(dof=2, window=TINY.window + 1, horizon=n, dt=TINY.dt)
    with pytest.raises(ValueError, match="does not match"):
        MemoryPredictor(ConstantVelocity(other), mem)


def test_fit_refuses_no_episode() -> None:
    with pytest.raises(ValueError, match="at least one episode"):
        TaskMemory.fit(ConstantVelocity(TINY), [])
    with pytest.raises(ValueError):
        TaskMemory.fit(ConstantVelocity(TINY), [linear_episode(n=10)])


def test_streaming_base_stays_streaming_and_adds_the_same_correction() -> None:
    import torch

    from phri_intent.data.windows import episode_features
    from phri_intent.predict.config import StreamingConfig
    from phri_intent.predict.normalizer import Normalizer
    from phri_intent.predict.streaming import StreamingLSTMPredictor
    from phri_intent.runtime.online import OnlinePredictor

    torch.manual_seed(0)
    norm = Normalizer(np.zeros(8), np.full(8, 0.3), np.zeros(2), np.full(2, 0.01))
    cfg = StreamingConfig(hidden=8, layers=1, fc=(8,), zero_init_head=False)
    base = StreamingLSTMPredictor(cfg, TINY, norm)
    ep = wavy_episode(4)
    mem = TaskMemory.fit(ConstantVelocity(TINY), [ep], k=3, radius=0.1)
    mp = with_memory(base, mem)
    assert isinstance(mp, StreamingMemoryPredictor)
    assert not isinstance(with_memory(ConstantVelocity(TINY), mem), StreamingMemoryPredictor)
    feats = episode_features(ep)
    mp.reset(1)
    base_copy = StreamingLSTMPredictor(cfg, TINY, norm)
    base_copy.module.load_state_dict(base.module.state_dict())
    base_copy.reset(1)
    for i in range(40):
        got = mp.step(feats[i : i + 1])
        want = base_copy.step(feats[i : i + 1]) + mem.correction_at(feats[i : i + 1])
        np.testing.assert_allclose(got, want, atol=1e-12)
    assert np.abs(mem.correction_at(feats[:40])).max() > 1e-5  # the memory did something
    online = OnlinePredictor(with_memory(base, mem), reference_index=3)
    assert online.streaming
    base_copy.reset(1)
    last, want = None, None
    for i in range(TINY.window + 5):
        x, xd, u, r = np.split(feats[i].astype(np.float64), 4)
        last = online.step(ep.t[i], x, xd, u, r)
        want = base_copy.step(feats[i : i + 1]) + mem.correction_at(feats[i : i + 1])
    assert last is not None and want is not None and last.source == "model"
    np.testing.assert_allclose(last.horizon, want[0], atol=1e-6)


def test_memory_passes_for_episode_on_to_its_inner_predictor() -> None:
    # A memory over the impedance rollout rolls an episode out with the episode's own
    # robot (its metadata), as the bare rollout does: it used to keep the default robot.
    from dataclasses import replace

    from phri_intent.predict.base import for_episode
    from phri_intent.predict.baselines import make_baseline

    rollout = make_baseline("impedance", TINY)
    heavy = wavy_episode(2)
    heavy = replace(
        heavy, meta=replace(heavy.meta, robot_mass=(40.0, 40.0), robot_damping=(90.0, 90.0))
    )
    mp = with_memory(rollout, TaskMemory.fit(rollout, [wavy_episode(0)], stride=2))
    w = make_windows([heavy], TINY, stride=5)
    own = for_episode(rollout, heavy)
    assert own is not rollout
    spec = for_episode(mp, heavy)
    assert spec.name == mp.name and spec is not mp
    expected = own.predict(w.features) + mp.memory.correction(w.features)
    np.testing.assert_allclose(spec.predict(w.features), expected, atol=1e-12)
    assert np.abs(spec.predict(w.features) - mp.predict(w.features)).max() > 1e-6
    # Streaming stays streaming; a window model (not episode-aware) gives the same object.
    assert isinstance(spec, StreamingMemoryPredictor)
    plain = MemoryPredictor(ConstantVelocity(TINY), mp.memory)
    assert for_episode(plain, heavy) is plain
    with pytest.warns(DeprecationWarning, match="inner"):
        assert mp.base is rollout
    # The stored errors are those of the rollout each episode is evaluated with: a memory
    # fitted on the heavy robot's episode recalls its exact future (k = 1, same states).
    mem = TaskMemory.fit(rollout, [heavy], stride=1, k=1, radius=1e6)
    w1 = make_windows([heavy], TINY)
    recalled = for_episode(with_memory(rollout, mem), heavy).predict(w1.features)
    np.testing.assert_allclose(recalled, w1.target, atol=1e-9)
