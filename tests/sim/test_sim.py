"""Closed-loop simulator: wiring checked against fakes, then a few runs with the real models."""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from phri_intent import tasks
from phri_intent.control import CGTConfig, IMPConfig, make_controller
from phri_intent.control.reference import reference_and_velocity
from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout
from phri_intent.data.windows import episode_features
from phri_intent.predict.base import Predictor
from phri_intent.sim import SimConfig, batch, simulate, simulate_many
from phri_intent.sim import config as sim_config

torch.set_num_threads(1)

K_WIN, N_HOR = 20, 8  # short window and horizon keep the fake-predictor tests fast


# ------------------------------------------------------------------ fakes
@dataclass(frozen=True)
class FakeSubject:
    name: str
    K_h: float = 300.0
    C_h: float = 30.0
    slowness: float = 0.0  # extra seconds the subject needs after the task ends


class FakeOperatorBatch:
    """Spring-damper person around the nominal path shifted by a random per-episode offset."""

    def __init__(self, subjects, tasks, rngs, obj):
        self.subjects = subjects
        offsets = np.stack([r.normal(0.0, 0.02, size=tasks[0].dof) for r in rngs])  # (B, d)
        # Noise drawn last and sequentially: a prefix does not depend on the padded length.
        self._noise = np.stack(
            [r.standard_normal((len(t), t.dof)) for r, t in zip(rngs, tasks, strict=True)]
        )
        self.x_ref_h = np.stack([t.x_ref_r for t in tasks]) + offsets[:, None, :]
        self.xd_ref_h = np.stack([t.xd_ref_r for t in tasks])
        self.mass = 0.0 if obj is None else obj.mass
        self.calls: list[int] = []

    @classmethod
    def create(cls, subjects, tasks, rngs, obj=None):
        assert len({len(t) for t in tasks}) == 1, "tasks must be padded to one length"
        FAKE.last = cls(subjects, tasks, rngs, obj)
        return FAKE.last

    def force(self, i, x, xd, xdd):
        self.calls.append(i)
        k = np.array([s.K_h for s in self.subjects])[:, None]
        c = np.array([s.C_h for s in self.subjects])[:, None]
        return (
            k * (self.x_ref_h[:, i] - x)
            + c * (self.xd_ref_h[:, i] - xd)
            - self.mass * xdd
            + 0.1 * self._noise[:, i]
        )


def _fake_get_subject(name):
    if name not in FAKE.SUBJECTS:
        raise ValueError(f"unknown subject {name!r}; allowed: {', '.join(FAKE.SUBJECTS)}")
    return FAKE.SUBJECTS[name]


def _fake_get_object(name):
    if name not in FAKE.OBJECTS:
        raise ValueError(f"unknown object {name!r}; allowed: {', '.join(FAKE.OBJECTS)}")
    return FAKE.OBJECTS[name]


FAKE = SimpleNamespace(
    SubjectProfile=FakeSubject,
    SUBJECTS={"base": FakeSubject("base"), "slow": FakeSubject("slow", slowness=1.0)},
    OBJECTS={"panel": SimpleNamespace(name="panel", mass=3.0)},
    get_subject=_fake_get_subject,
    get_object=_fake_get_object,
    OperatorBatch=FakeOperatorBatch,
    required_duration=lambda subject, task: task.duration + subject.slowness,
    last=None,
)


@pytest.fixture
def fake_operator(monkeypatch):
    monkeypatch.setattr(sim_config, "operator_model", FAKE)
    monkeypatch.setattr(batch, "operator_model", FAKE)
    return FAKE


class RecordingPredictor:
    """Predicts the current nominal reference, constant over the horizon; logs its inputs."""

    name = "fake-hold-ref"

    def __init__(self, layout: FeatureLayout, shift: float = 0.0):
        self.layout = layout
        self.shift = shift
        self.calls: list[tuple[np.ndarray, np.ndarray | None]] = []

    def predict(self, features, ref_future=None):
        self.calls.append(
            (np.array(features), None if ref_future is None else np.array(ref_future))
        )
        d = self.layout.dof
        cur = features[:, -1, 3 * d : 4 * d].astype(np.float64) + self.shift
        return np.repeat(cur[:, None, :], self.layout.horizon, axis=1)


def _cfg(**kw) -> SimConfig:
    base = dict(
        trajectory="linear",
        subject="base",
        controller="cgt",
        episodes=3,
        seed=7,
        window=K_WIN,
        horizon=N_HOR,
        reference_index=4,
    )
    base.update(kw)
    return SimConfig(**base)


def _same(a: list[Episode], b: list[Episode]) -> None:
    assert len(a) == len(b)
    for ea, eb in zip(a, b, strict=True):
        assert ea.meta == eb.meta
        for f in ("t", "x", "xd", "u_h", "u_r", "x_ref_r", "x_ref_h"):
            np.testing.assert_array_equal(getattr(ea, f), getattr(eb, f), err_msg=f)


# ------------------------------------------------------------------ wiring (fakes)
def test_recorded_states_obey_the_robot_model(fake_operator):
    for controller in ("cgt", "mg"):
        eps = simulate(_cfg(controller=controller, episodes=2))
        ctrl = make_controller(controller)
        for ep in eps:
            z = np.hstack([ep.x, ep.xd])
            np.testing.assert_allclose(
                ctrl.robot.step(z[:-1], ep.u_h[:-1], ep.u_r[:-1]), z[1:], rtol=0, atol=1e-12
            )
            assert np.all(np.isfinite(ep.u_r))
        if controller == "mg":
            assert all(np.all(ep.u_r == 0) for ep in eps)
        else:
            assert any(np.max(np.abs(ep.u_r)) > 0.1 for ep in eps)


def test_imp_runs_its_spring_towards_the_nominal_reference(fake_operator):
    cfg = _cfg(controller="imp", episodes=1, controller_config=IMPConfig(stiffness=[100, 150]))
    (ep,) = simulate(cfg)
    ctrl = cfg.make_controller()
    task = tasks.make_task("linear", batch.episode_rngs(7, 1)[0][0])
    z = np.hstack([ep.x, ep.xd])
    n = len(ep) - 1
    nxt = ctrl.robot.step(
        z[:-1], ep.u_h[:-1], ep.u_r[:-1], task.x_ref_r[:n], task.xd_ref_r[:n], task.xdd_ref_r[:n]
    )
    np.testing.assert_allclose(nxt, z[1:], atol=1e-12)
    np.testing.assert_array_equal(ep.u_r, 0.0)


def test_same_seed_same_arrays_and_other_seed_differs(fake_operator):
    _same(simulate(_cfg()), simulate(_cfg()))
    other = simulate(_cfg(seed=8))
    assert not np.array_equal(other[0].x, simulate(_cfg())[0].x)


def test_episode_does_not_depend_on_batch_size(fake_operator):
    small = simulate(_cfg(episodes=2))
    big = simulate(_cfg(episodes=5))
    for b in range(2):
        for f in ("x", "xd", "u_h", "u_r", "x_ref_r", "x_ref_h"):
            np.testing.assert_array_equal(getattr(small[b], f), getattr(big[b], f), err_msg=f)


def test_episodes_trimmed_to_own_length_and_meta(fake_operator):
    eps = simulate(_cfg(episodes=4))
    rngs = batch.episode_rngs(7, 4)
    for b, ep in enumerate(eps):
        task = tasks.make_task("linear", rngs[b][0])
        assert len(ep) == len(task)
        np.testing.assert_array_equal(ep.x_ref_r, task.x_ref_r)
        np.testing.assert_allclose(ep.t, np.arange(len(task)) * 0.008)
        assert ep.meta.episode_id == f"linear-base-cgt-s7-{b:03d}"
        assert (ep.meta.subject, ep.meta.trajectory, ep.meta.controller) == (
            "base",
            "linear",
            "cgt",
        )
        assert ep.meta.seed == 7 and ep.meta.source == "sim" and ep.meta.predictor == "none"
        assert ep.meta.obj is None
        np.testing.assert_array_equal(ep.x_ref_h, FAKE.last.x_ref_h[b, : len(ep)])
        # at rest on the reference at the start
        np.testing.assert_array_equal(ep.x[0], task.x_ref_r[0])
        np.testing.assert_array_equal(ep.xd[0], 0.0)
    assert len({len(ep) for ep in eps}) > 1  # lengths differ, so trimming was exercised
    T = max(len(ep) for ep in eps)
    assert FAKE.last.calls == list(range(T))  # force() called once per step, in order


def test_slow_subject_gets_time_to_finish(fake_operator):
    eps = simulate(_cfg(subject="slow", episodes=2))
    rngs = batch.episode_rngs(7, 2)
    for b, ep in enumerate(eps):
        task = tasks.make_task("linear", rngs[b][0])
        assert len(ep) == len(task) + 125  # 1 s more, the reference held at its end
        np.testing.assert_array_equal(ep.x_ref_r[len(task) :], task.x_ref_r[-1:].repeat(125, 0))


def test_predictor_called_once_per_step_with_the_rolling_window(fake_operator):
    layout = FeatureLayout(window=K_WIN, horizon=N_HOR)
    pred = RecordingPredictor(layout)
    assert isinstance(pred, Predictor)
    cfg = _cfg(episodes=2)
    eps = simulate(cfg, pred)
    T = max(len(ep) for ep in eps)
    assert len(pred.calls) == T - K_WIN + 1
    assert all(ep.meta.predictor == "fake-hold-ref" for ep in eps)
    ctrl = cfg.make_controller()
    for step in (K_WIN - 1, K_WIN + 13, min(len(ep) for ep in eps) - 1):
        feats, ref_future = pred.calls[step - K_WIN + 1]
        assert feats.shape == (2, K_WIN, 8) and feats.dtype == np.float32
        assert ref_future is not None and ref_future.shape == (2, N_HOR, 2)
        for b, ep in enumerate(eps):
            want = episode_features(ep)[step - K_WIN + 1 : step + 1].astype(np.float32)
            np.testing.assert_array_equal(feats[b], want)
            idx = np.minimum(np.arange(step + 1, step + N_HOR + 1), len(ep) - 1)
            if step + N_HOR < len(ep):
                np.testing.assert_array_equal(ref_future[b], ep.x_ref_r[idx])
    # The effort used the forecast's reference_index-th point (here the current nominal, at
    # rest) once the window is full, and the nominal reference with its velocity before.
    rngs = batch.episode_rngs(7, 2)
    for b, ep in enumerate(eps):
        task = tasks.pad_task(tasks.make_task("linear", rngs[b][0]), len(ep))
        z = np.hstack([ep.x, ep.xd])
        x_r, xd_r = task.x_ref_r, task.xd_ref_r
        early = ctrl.effort(
            z[: K_WIN - 1], x_r[: K_WIN - 1], xd_r[: K_WIN - 1], x_r[: K_WIN - 1], xd_r[: K_WIN - 1]
        )
        np.testing.assert_allclose(ep.u_r[: K_WIN - 1], early, atol=1e-12)
        x_h = x_r.astype(np.float32).astype(np.float64)  # the forecast went through float32
        late = ctrl.effort(
            z[K_WIN - 1 :],
            x_r[K_WIN - 1 :],
            xd_r[K_WIN - 1 :],
            x_h[K_WIN - 1 :],
            np.zeros_like(x_r[K_WIN - 1 :]),
        )
        np.testing.assert_allclose(ep.u_r[K_WIN - 1 :], late, atol=1e-9)


def test_predictor_moves_the_robot(fake_operator):
    layout = FeatureLayout(window=K_WIN, horizon=N_HOR)
    plain = simulate(_cfg(episodes=1))
    shifted = simulate(_cfg(episodes=1), RecordingPredictor(layout, shift=0.05))
    # A human reference 5 cm beyond the nominal (on both axes) pulls the tip that way.
    gap = np.mean(shifted[0].x[200:] - plain[0].x[200:], axis=0)
    assert np.all(gap > 0.005)


def test_predictor_not_consulted_by_controllers_that_ignore_it(fake_operator):
    pred = RecordingPredictor(FeatureLayout(window=K_WIN, horizon=N_HOR))
    for controller in ("imp", "mg"):
        eps = simulate(_cfg(controller=controller, episodes=1), pred)
        assert eps[0].meta.predictor == "none"
    assert pred.calls == []


def test_progress_reports_steps(fake_operator):
    seen: list[tuple[int, int]] = []
    eps = simulate(_cfg(episodes=2), progress=lambda d, t: seen.append((d, t)))
    T = max(len(ep) for ep in eps)
    assert seen[-1] == (T, T)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen) and len(seen) > 2


def test_simulate_many_concatenates(fake_operator):
    cfgs = [_cfg(episodes=1), _cfg(trajectory="sine", episodes=2, seed=1)]
    eps = simulate_many(cfgs)
    assert [e.meta.trajectory for e in eps] == ["linear", "sine", "sine"]
    _same(eps[1:], simulate(cfgs[1]))


def test_object_name_passed_to_operator(fake_operator):
    (ep,) = simulate(_cfg(obj="panel", episodes=1))
    assert ep.meta.obj == "panel" and FAKE.last.mass == 3.0


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"trajectory": "zigzag"}, r"unknown trajectory 'zigzag'; allowed: linear, curved"),
        ({"subject": "nobody"}, r"unknown subject 'nobody'; allowed: base"),
        ({"controller": "pid"}, r"unknown controller 'pid'; allowed: cgt, imp, mg"),
        ({"obj": "sofa"}, r"unknown object 'sofa'; allowed: panel"),
        ({"episodes": 0}, "episodes must be >= 1"),
        ({"episodes": 2.0}, "episodes must be an integer"),
        ({"seed": -1}, "seed must be >= 0"),
        ({"reference_index": N_HOR}, r"reference_index must be in \[0, horizon=8\)"),
        ({"dt": 0.0}, "dt must be a positive"),
        ({"controller": "imp", "controller_config": CGTConfig()}, "takes a IMPConfig"),
        ({"controller": "mg", "controller_config": IMPConfig()}, "takes no config"),
        (
            {
                "controller_config": CGTConfig(
                    alpha=0.5,
                    R_h=[1e-3] * 3,
                    R_r=[1e-3] * 3,
                    Q_hh=[1.0] * 6,
                    Q_hr=[0.0] * 6,
                    Q_rh=[0.0] * 6,
                    Q_rr=[1.0] * 6,
                )
            },
            "CGTConfig is for 3 DoF",
        ),
        ({"subject": 3}, "subject must be a subject name or a SubjectProfile"),
        ({"obstacle_size": (0.3, 0.1)}, r"SimConfig.obstacle_size must be \(low, high\)"),
        ({"round_trip": "yes"}, "SimConfig.round_trip must be true or false"),
    ],
)
def test_bad_config_rejected(fake_operator, kw, match):
    with pytest.raises(ValueError, match=match):
        _cfg(**kw)


def test_bad_predictor_rejected(fake_operator):
    with pytest.raises(ValueError, match=r"layout \(dof=2, window=125, horizon=50.*needs"):
        simulate(_cfg(), RecordingPredictor(FeatureLayout()))

    class WrongShape(RecordingPredictor):
        def predict(self, features, ref_future=None):
            return np.zeros((features.shape[0], 3, 2))

    with pytest.raises(ValueError, match=r"returned shape \(3, 3, 2\), expected"):
        simulate(_cfg(), WrongShape(FeatureLayout(window=K_WIN, horizon=N_HOR)))
    with pytest.raises(ValueError, match="must implement"):
        simulate(_cfg(), object())  # type: ignore[arg-type]


def test_reference_velocity_from_forecast():
    pred = np.cumsum(np.ones((2, 6, 3)), axis=1) * 0.01  # 1 cm per step on every axis
    x = np.zeros((2, 3))
    x_h, xd_h = reference_and_velocity(pred, x, 2, 0.01)
    np.testing.assert_allclose(x_h, 0.03)
    np.testing.assert_allclose(xd_h, 1.0)
    _, xd_end = reference_and_velocity(pred, x, 5, 0.01)
    np.testing.assert_allclose(xd_end, 1.0)
    _, xd_first = reference_and_velocity(pred, x, 0, 0.01)
    np.testing.assert_allclose(xd_first, 1.0)


# ------------------------------------------------------------------ real models
@pytest.mark.parametrize("controller", ["cgt", "imp", "mg"])
def test_real_models_closed_loop(controller):
    cfg = SimConfig(trajectory="sine", subject="base", controller=controller, episodes=2, seed=3)
    eps = simulate(cfg)
    for ep in eps:
        ep.check_finite(("x", "xd", "u_h", "u_r", "x_ref_r", "x_ref_h"))
        # The tip goes where the person wants it, to within a few centimetres on average.
        err = np.linalg.norm(ep.x - ep.x_ref_h, axis=1)
        assert np.mean(err) < 0.05, (controller, np.mean(err))
        assert np.max(np.abs(ep.u_h)) < 200
    _same(eps, simulate(cfg))


def test_real_models_with_panel_and_predictor_and_6dof():
    from phri_intent.predict.baselines import make_baseline

    layout = FeatureLayout()
    pred = make_baseline("constant-velocity", layout)
    eps = simulate(
        SimConfig(
            trajectory="linear", subject="base", controller="cgt", obj="panel", episodes=2, seed=1
        ),
        pred,
    )
    assert all(ep.meta.predictor == pred.name and ep.meta.obj == "panel" for ep in eps)
    for ep in eps:
        ep.check_finite(("x", "xd", "u_h", "u_r"))
    (ep6,) = simulate(
        SimConfig(trajectory="curved", subject="base", controller="cgt", episodes=1, seed=2, dof=6)
    )
    assert ep6.dof == 6
    ep6.check_finite(("x", "xd", "u_h", "u_r"))
    # Axes beyond the plane stay where the reference holds them.
    np.testing.assert_allclose(ep6.x[:, 2:], ep6.x_ref_r[:, 2:], atol=1e-2)


def test_real_episode_does_not_depend_on_batch_size():
    one = simulate(SimConfig(trajectory="sine", subject="base", controller="cgt", episodes=1))
    four = simulate(SimConfig(trajectory="sine", subject="base", controller="cgt", episodes=4))
    assert len(four[0]) < max(len(e) for e in four)  # episode 0 was padded in the batch of 4
    np.testing.assert_array_equal(one[0].x_ref_h, four[0].x_ref_h)
    # Matrix products over a different batch size round differently (~1e-15 N).
    np.testing.assert_allclose(one[0].u_h, four[0].u_h, rtol=0, atol=1e-9)


def test_simulate_many_matches_separate_runs():
    configs = [
        SimConfig(trajectory="linear", subject="base", controller="cgt", episodes=2, seed=3),
        SimConfig(trajectory="sine", subject="gentle", controller="cgt", episodes=1, seed=4),
        SimConfig(trajectory="curved", subject="base", controller="mg", episodes=1, seed=5),
    ]
    pooled = simulate_many(configs)
    separate = [ep for c in configs for ep in simulate(c)]
    assert [e.meta.episode_id for e in pooled] == [e.meta.episode_id for e in separate]
    for a, b in zip(pooled, separate, strict=True):
        assert len(a) == len(b)
        np.testing.assert_array_equal(a.x_ref_h, b.x_ref_h)
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.u_h, b.u_h, rtol=0, atol=1e-9)


def test_a_given_task_is_run_by_every_episode_with_the_recorded_path_as_intent():
    from phri_intent.operator import follow_recording, get_subject
    from phri_intent.tasks import make_task, task_from_episode

    drawn = simulate(SimConfig(trajectory="curved", subject="base", controller="mg", seed=1))[0]
    task = task_from_episode(drawn)  # a "recording" whose path bends around its obstacle
    cfg = SimConfig(
        trajectory="curved",
        subject=follow_recording(get_subject("base")),
        controller="mg",
        episodes=2,
        seed=2,
        task=task,
    )
    eps = simulate(cfg)
    for ep in eps:
        n = min(len(ep), len(task))
        np.testing.assert_allclose(ep.x_ref_r[:n], task.x_ref_r[:n])
        # the twin means to go where the recorded person went: its intent follows the path
        # (give or take the arm's timing jitter and wander), not the reference
        off_path = np.linalg.norm(ep.x_ref_h[:n, :2] - task.x_path[:n, :2], axis=1)
        off_ref = np.linalg.norm(drawn.x_ref_h[:n, :2] - drawn.x_ref_r[:n, :2], axis=1)
        assert np.percentile(off_path, 90) < 0.3 * off_ref.max()
    assert not np.array_equal(eps[0].x, eps[1].x)  # each episode its own person's draws
    other = make_task("curved", np.random.default_rng(0))
    with pytest.raises(ValueError, match="'curved' task"):
        SimConfig(trajectory="linear", subject="base", controller="mg", task=task)
    with pytest.raises(ValueError, match="sampled every"):
        SimConfig(
            trajectory="curved",
            subject="base",
            controller="mg",
            task=task_from_episode(drawn, dt=0.004),
        )
    with pytest.raises(ValueError, match="TaskInstance or None"):
        SimConfig(trajectory="curved", subject="base", controller="mg", task="curved")  # type: ignore[arg-type]
    assert other.x_path is None


def test_a_given_task_refuses_the_fields_that_only_draw_tasks():
    from phri_intent.sim.config import TASK_DRAW_FIELDS
    from phri_intent.tasks import make_task

    task = make_task("curved", np.random.default_rng(0))
    assert TASK_DRAW_FIELDS == ("obstacle", "obstacle_size", "round_trip")
    for name, value in [("obstacle", False), ("obstacle_size", (0.05, 0.4)), ("round_trip", True)]:
        with pytest.raises(ValueError, match=f"SimConfig.{name} = .* not read when a task"):
            SimConfig(
                trajectory="curved", subject="base", controller="mg", task=task, **{name: value}
            )
    # the defaults, written out, are accepted
    SimConfig(
        trajectory="curved",
        subject="base",
        controller="mg",
        task=task,
        obstacle=True,
        obstacle_size=(0.02, 0.04),
        round_trip=False,
    )


def test_padding_after_an_episode_is_not_forecast() -> None:
    """With ``lengths`` the predictor skips finished episodes; kept steps are unchanged."""
    from phri_intent.operator import OperatorBatch, get_subject
    from phri_intent.predict.baselines import ConstantVelocity
    from phri_intent.sim.loop import closed_loop
    from phri_intent.tasks.draw import make_task
    from phri_intent.tasks.instance import pad_task

    class Counting(ConstantVelocity):
        rows: list[int]

        def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
            self.rows.append(features.shape[0])
            return super().predict(features, ref_future)

    tasks = [make_task("linear", np.random.default_rng(s)) for s in (3, 4, 5)]
    lengths = [len(t) for t in tasks]
    T = max(lengths)
    assert min(lengths) < T  # some padding to skip
    padded = [pad_task(t, T) for t in tasks]
    ctrl = SimConfig(trajectory="linear", subject="base", controller="cgt").make_controller()
    lay = FeatureLayout()
    traces, calls = [], []
    for given in (None, lengths):
        ops = OperatorBatch.create(
            [get_subject("base")] * 3, padded, [np.random.default_rng(s) for s in (1, 2, 6)], None
        )
        pred = Counting(lay)
        pred.rows = []
        traces.append(closed_loop(ctrl, ops, padded, predictor=pred, lengths=given))
        calls.append(pred.rows)
    assert sum(calls[1]) == sum(max(0, n - lay.window + 1) for n in lengths)
    assert sum(calls[1]) < sum(calls[0]) == 3 * (T - lay.window + 1)
    for b, n in enumerate(lengths):  # a row-wise predictor: the kept steps are identical
        np.testing.assert_array_equal(traces[1].x[:n, b], traces[0].x[:n, b])
        np.testing.assert_array_equal(traces[1].u_r[:n, b], traces[0].u_r[:n, b])
