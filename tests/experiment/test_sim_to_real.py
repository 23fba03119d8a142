"""Sim-to-real procedure: folds, splits, configs and one tiny fold end to end."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.sim_to_real import (
    MEMORY_ROWS,
    RANDOM_ROBOTS,
    ROWS,
    RobotRanges,
    SimRobot,
    SimToRealConfig,
    fit_task_memory,
    person_folds,
    random_robots,
    run_fold,
    simulate_base,
    simulate_twins,
    split_validation,
    summarize,
)
from phri_intent.predict.evaluate import evaluate
from phri_intent.predict.model import LSTMPredictor, ModelConfig, Normalizer

TINY = FeatureLayout(dof=2, window=16, horizon=50, dt=0.008)


def _episode(name: str, subject: str, n: int = 300, seed: int = 0) -> Episode:
    """A wobbly planar motion with a force that leads it (enough to learn something)."""
    from phri_intent.data.episode import EpisodeMeta

    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.008
    phase = rng.uniform(0, 2 * np.pi)
    x = np.stack([0.1 * np.sin(2 * t + phase), 0.05 * np.cos(3 * t + phase)], axis=1)
    xd = np.gradient(x, t, axis=0)
    return Episode(
        t=t,
        x=x,
        xd=xd,
        u_h=10.0 * np.roll(xd, -5, axis=0),
        u_r=np.full_like(x, np.nan),
        x_ref_r=x + 0.01,
        x_ref_h=np.full_like(x, np.nan),
        meta=EpisodeMeta(episode_id=name, subject=subject, source="csv"),
    )


def test_person_folds_hold_out_each_trial_within_its_person() -> None:
    eps = [_episode(f"a/{i}", "a") for i in range(3)] + [_episode(f"b/{i}", "b") for i in range(2)]
    eps.append(_episode("c/0", "c"))  # a single trial gives no fold
    folds = person_folds(eps)
    assert [test.meta.episode_id for _, test in folds] == ["a/0", "a/1", "a/2", "b/0", "b/1"]
    for train, test in folds:
        ids = {e.meta.episode_id for e in train}
        assert test.meta.episode_id not in ids
        assert {e.meta.subject for e in train} == {test.meta.subject}
        assert len(train) == (2 if test.meta.subject == "a" else 1)


def test_split_validation_cuts_out_the_middle_block() -> None:
    ep = _episode("a/0", "a", n=400)
    train, val = split_validation([ep], 0.25, TINY)
    assert [len(e) for e in train] == [150, 150] and len(val[0]) == 100
    np.testing.assert_array_equal(np.concatenate([train[0].x, val[0].x, train[1].x]), ep.x)
    assert [e.meta.episode_id for e in train] == ["a/0[head]", "a/0[rest]"]
    assert val[0].meta.episode_id == "a/0[val]"
    with pytest.raises(ValueError, match=r"a/0.*too short"):
        split_validation([_episode("a/0", "a", n=200)], 0.25, TINY)
    # two blocks, centred at 1/4 and 3/4, 12.5 % each; three training pieces around them
    ep = _episode("a/0", "a", n=800)
    train, val = split_validation([ep], 0.25, TINY, blocks=2)
    assert [len(e) for e in val] == [100, 100] and [len(e) for e in train] == [150, 300, 150]
    np.testing.assert_array_equal(val[0].x, ep.x[150:250])
    np.testing.assert_array_equal(val[1].x, ep.x[550:650])
    np.testing.assert_array_equal(
        np.concatenate([train[0].x, val[0].x, train[1].x, val[1].x, train[2].x]), ep.x
    )
    assert [e.meta.episode_id for e in val] == ["a/0[val0]", "a/0[val1]"]
    with pytest.raises(ValueError, match="blocks must be"):
        split_validation([ep], 0.25, TINY, blocks=0)


def test_config_rejects_bad_values_naming_them() -> None:
    with pytest.raises(ValueError, match="eval"):
        SimToRealConfig(trajectories=("eval",))
    with pytest.raises(ValueError, match="val_fraction"):
        SimToRealConfig(val_fraction=0.7)
    with pytest.raises(ValueError, match="nobody"):
        SimToRealConfig(subjects=("nobody",))
    with pytest.raises(ValueError, match="controller"):
        SimRobot("x", controller="imp")
    with pytest.raises(ValueError, match="duplicate"):
        SimToRealConfig(robots=(SimRobot("x"), SimRobot("x")))
    with pytest.raises(ValueError, match="wide_fraction"):
        SimToRealConfig(wide_fraction=1.5)
    with pytest.raises(ValueError, match="wide_obstacle"):
        SimToRealConfig(wide_obstacle=(0.3, 0.1))


def test_real_pull_robot_pulls_like_the_fitted_robot() -> None:
    """R_r = 5e-5 gives the ~310 N/m pull docs/calibration.md fitted to davide's trials."""
    from phri_intent.control import CGTController
    from phri_intent.sim import SimConfig

    for r_r, pull in ((5e-5, 312.3), (5e-4, 89.4)):
        kw = SimRobot("cgt", "cgt", r_r=r_r).sim_kwargs()
        ctrl = SimConfig(trajectory="linear", subject="base", **kw).make_controller()
        assert isinstance(ctrl, CGTController)
        assert ctrl.K_r[0, 0] == pytest.approx(pull, abs=1.0)


def test_random_robots_are_seeded_and_stay_in_their_ranges() -> None:
    r = RobotRanges()
    a, b = random_robots(40, seed=3), random_robots(40, seed=3)
    assert a == b and a != random_robots(40, seed=4)
    assert len({x.name for x in a}) == 40
    for robot in a:
        assert r.M[0] - 0.01 <= robot.M <= r.M[1] + 0.01
        assert r.C[0] - 0.01 <= robot.C <= r.C[1] + 0.01
        assert r.r_r[0] * 0.99 <= robot.r_r <= r.r_r[1] * 1.01
        assert robot.force_lead_s == 0.0 or r.lead_s[0] <= robot.force_lead_s <= r.lead_s[1]
    kinds = {x.controller for x in a}
    assert kinds == {"cgt", "mg"}
    assert 0 < sum(x.force_lead_s > 0 for x in a) < 40
    # the first robots do not change when more are drawn
    assert random_robots(5, seed=3) == a[:5]
    # the default set is a documented draw, not a hand-picked one
    assert RANDOM_ROBOTS == random_robots(36, seed=0)
    none = random_robots(10, seed=0, ranges=RobotRanges(mg_fraction=0.0, lead_fraction=0.0))
    assert all(x.controller == "cgt" and x.force_lead_s == 0.0 for x in none)
    with pytest.raises(ValueError, match="RobotRanges.M"):
        RobotRanges(M=(5.0, 1.0))
    with pytest.raises(ValueError, match="lead_fraction"):
        RobotRanges(lead_fraction=1.5)
    with pytest.raises(ValueError, match="n must be"):
        random_robots(0)


def test_simulate_base_is_seeded_and_has_unique_ids() -> None:
    cfg = SimToRealConfig(
        trajectories=("linear",),
        subjects=("base",),
        robots=(SimRobot("p", "cgt", r_r=5e-4), SimRobot("m", "mg", M=3.0, C=60.0)),
        episodes=2,
    )
    a, b = simulate_base(cfg), simulate_base(cfg)
    assert len(a) == 4
    assert len({e.meta.episode_id for e in a}) == 4
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.x, y.x)
    # The light mass-damper has no pull: its episodes stray further from the reference.
    dev = [float(np.abs(e.x - e.x_ref_r).max()) for e in a]
    assert max(dev[2:]) > max(dev[:2])


def test_wide_obstacles_take_the_operators_further_off_the_reference() -> None:
    """wide_fraction draws from its own stream: 0 leaves the dataset as it was."""
    cfg = SimToRealConfig(
        trajectories=("linear", "sine"),
        subjects=("base", "gentle"),
        robots=(SimRobot("m", "mg", M=3.0, C=60.0),),
        wide_fraction=0.0,
    )
    plain = simulate_base(cfg)
    off = simulate_base(replace(cfg, wide_fraction=0.0, wide_obstacle=(0.2, 0.3)))
    wide = simulate_base(replace(cfg, wide_fraction=1.0, wide_obstacle=(0.2, 0.3)))
    for a, b in zip(plain, off, strict=True):
        np.testing.assert_array_equal(a.x, b.x)
    dev = [
        [float(np.linalg.norm(e.x[:, :2] - e.x_ref_r[:, :2], axis=1).max()) for e in eps]
        for eps in (plain, wide)
    ]
    assert max(dev[0]) < 0.2 < min(dev[1])
    assert SimToRealConfig().to_dict()["wide_obstacle"] == [0.05, 0.4]


def test_pace_randomisation_slows_the_subjects_down() -> None:
    """pace_fraction scales speed_factor from its own stream: 0 leaves the dataset as it was."""
    cfg = SimToRealConfig(
        trajectories=("linear",),
        subjects=("base", "hasty"),
        robots=(SimRobot("p", "cgt", r_r=5e-4),),
        wide_fraction=0.0,
        pace_fraction=0.0,
    )
    plain = simulate_base(cfg)
    same = simulate_base(replace(cfg, pace=(0.3, 0.3)))
    slow = simulate_base(replace(cfg, pace_fraction=1.0, pace=(0.5, 0.5)))
    for a, b in zip(plain, same, strict=True):
        np.testing.assert_array_equal(a.x, b.x)
    for a, b in zip(plain, slow, strict=True):
        # half the speed: the person needs longer, and the episode runs on until they arrive
        assert b.duration > a.duration + 3.0
        speed = [float(np.percentile(np.linalg.norm(e.xd[:, :2], axis=1), 95)) for e in (a, b)]
        assert speed[1] < 0.8 * speed[0]
    with pytest.raises(ValueError, match="pace_fraction"):
        SimToRealConfig(pace_fraction=-0.1)
    with pytest.raises(ValueError, match="pace"):
        SimToRealConfig(pace=(0.1, 1.0))


def test_round_trips_come_from_their_own_stream() -> None:
    """round_trip_fraction: 0 leaves the dataset as it was; 1 makes every task a round trip."""
    cfg = SimToRealConfig(
        trajectories=("linear",),
        subjects=("base", "laggard"),
        robots=(SimRobot("m", "mg", M=3.0, C=60.0),),
        wide_fraction=0.0,
    )
    plain = simulate_base(cfg)
    trips = simulate_base(replace(cfg, round_trip_fraction=1.0))
    for a, b in zip(plain, simulate_base(replace(cfg, round_trip_fraction=0.0)), strict=True):
        np.testing.assert_array_equal(a.x, b.x)
    for a, b in zip(plain, trips, strict=True):
        # one-way: the person ends ~0.5 m from the start; a round trip brings them back
        assert abs(a.x[-1, 0] - a.x[0, 0]) > 0.4
        assert abs(b.x[-1, 0] - b.x[0, 0]) < 0.05 and b.x[:, 0].max() - b.x[0, 0] > 0.4
    with pytest.raises(ValueError, match="round_trip_fraction"):
        SimToRealConfig(round_trip_fraction=2.0)


def test_run_fold_scores_every_row_and_untrained_model_equals_constant_velocity(
    tmp_path: Path,
) -> None:
    torch.set_num_threads(1)
    preset = tmp_path / "tiny.toml"
    preset.write_text(
        "[model]\nhidden = 8\nlayers = 1\nfc = [8]\n\n"
        "[train]\nepochs = 2\nbatch_size = 32\nlr = 3e-3\nstride = 2\nseed = 0\n"
    )
    cfg = SimToRealConfig(
        preset=str(preset),
        finetune_epochs=2,
        scratch_epochs=2,
        real_stride=2,
        eval_stride=2,
        twins=2,
        twin_epochs=1,
        twin_force_ratio=50.0,  # the synthetic trials' forces are no arm's
    )
    model_config, _ = cfg.configs()
    assert model_config == ModelConfig(hidden=8, layers=1, fc=(8,))
    # Zero-initialised residual head: the untrained model is constant velocity exactly.
    base = LSTMPredictor(model_config, TINY, Normalizer.identity(2), name="sim")
    trials = [_episode(f"p/{i}", "p", n=700, seed=i) for i in range(3)]
    fold = run_fold(base, trials[:2], trials[2], cfg)
    assert fold.test == "p/2" and fold.train == ["p/0", "p/1"]
    assert set(fold.scores) == set(ROWS)
    cv = fold.scores["constant-velocity"].trials[0].e_rms_mm
    assert fold.scores["sim-only"].trials[0].e_rms_mm == pytest.approx(cv, rel=1e-5)
    assert all(np.isfinite(v) for v in fold.val_e_rms_h50_mm.values())
    # Epoch 0 (the base model) is a candidate: a fine-tuned row is never worse than the base
    # model on the validation blocks it was selected by.
    val = fold.val_e_rms_h50_mm
    assert val["sim+ft-fc"] <= val["sim-only"] * (1 + 1e-5)
    assert val["sim+ft-all"] <= val["sim-only"] * (1 + 1e-5)
    assert set(fold.best_epoch) == {"sim+ft-fc", "sim+ft-all", "sim+twin", "real-only"}
    assert fold.best_epoch["sim+twin"] == cfg.twin_epochs  # the last epoch is kept
    assert fold.wall_s["twins"] > 0
    # Each memory row keeps one of the configured radii and is scored like the others.
    assert set(fold.memory_radius) == {f"{r}+mem" for r in MEMORY_ROWS}
    assert all(r in cfg.memory_radii for r in fold.memory_radius.values())
    for row in MEMORY_ROWS:
        assert np.isfinite(val[f"{row}+mem"])
    with pytest.raises(ValueError, match="also a training trial"):
        run_fold(base, trials, trials[0], cfg)

    s = summarize([fold, replace(fold, test="p/3")])
    assert set(s) == {"p", "pooled"} and s["pooled"]["n_trials"] == 2
    a = s["p"]["rows"]["sim+ft-fc"]["50"]["e_rms_mm"]
    c = s["p"]["rows"]["constant-velocity"]["50"]["e_rms_mm"]
    assert s["p"]["gain_h50"]["vs_constant_velocity"] == pytest.approx(1 - a / c)
    f = s["p"]["rows"]["sim+twin"]["50"]["e_rms_mm"]
    assert s["p"]["gain_h50"]["twin_vs_constant_velocity"] == pytest.approx(1 - f / c)


def test_twins_run_the_trials_reference_at_about_its_force_and_are_reproducible() -> None:
    from phri_intent.data.episode import EpisodeMeta
    from phri_intent.sim import SimConfig, simulate

    cfg = SimToRealConfig(twins=3)
    # A "recording" by an arm the twins' arms are like (the synthetic trials' are no arm's).
    rec = simulate(SimConfig(trajectory="linear", subject="base", controller="mg", seed=1))[0]
    trial = replace(rec, meta=EpisodeMeta("p/7", subject="p", trajectory="linear", source="csv"))
    twins = simulate_twins(trial, cfg)
    assert [e.meta.episode_id for e in twins] == [f"p/7/twin-{k:03d}" for k in range(3)]
    force = np.mean(np.linalg.norm(trial.u_h, axis=1))
    for ep in twins:
        n = min(len(ep), len(trial))
        np.testing.assert_allclose(ep.x_ref_r[:n], trial.x_ref_r[:n], atol=1e-3)
        ratio = np.mean(np.linalg.norm(ep.u_h, axis=1)) / force
        assert 1 / cfg.twin_force_ratio <= ratio <= cfg.twin_force_ratio
    again = simulate_twins(trial, cfg)  # a trial has the same twins in every fold
    for a, b in zip(twins, again, strict=True):
        np.testing.assert_array_equal(a.x, b.x)
    strong = replace(trial, u_h=1e4 * trial.u_h)  # no arm pushes that hard
    with pytest.raises(ValueError, match=r"no simulated twin of trial 'p/7'"):
        simulate_twins(strong, replace(cfg, twins=1))
    with pytest.raises(ValueError, match="twin_force_ratio"):
        SimToRealConfig(twin_force_ratio=1.0)
    with pytest.raises(ValueError, match="twin_lead_s"):
        SimToRealConfig(twin_lead_s=(0.2, 0.1))
    with pytest.raises(ValueError, match="twins must be an integer"):
        SimToRealConfig(twins=0)


def test_force_lead_logs_the_force_early() -> None:
    ep = _episode("s/0", "base", n=300)
    out = SimRobot("lagged", "mg", force_lead_s=0.08).log(ep)  # 10 samples of 8 ms
    assert len(out) == 290
    np.testing.assert_array_equal(out.u_h, ep.u_h[10:])
    np.testing.assert_array_equal(out.x, ep.x[:290])
    assert SimRobot("plain", "mg").log(ep) is ep
    with pytest.raises(ValueError, match="force_lead_s"):
        SimRobot("bad", "mg", force_lead_s=-0.1)


def test_task_memory_radius_is_cross_fitted_on_the_other_trials() -> None:
    from phri_intent.predict.baselines import ConstantVelocity

    cfg = SimToRealConfig(real_stride=2, memory_radii=(0.001, 1.0))
    cv = ConstantVelocity(TINY)
    # Three repetitions of one path: each trial's future is in the other trials, so the
    # memory helps and the wide radius (no fading) must win the cross-fit.
    trials = [_episode(f"p/{i}", "p", n=700, seed=0) for i in range(3)]
    _, blocks = split_validation(trials, cfg.val_fraction, TINY, cfg.val_blocks)
    mp, radius, val = fit_task_memory(cv, trials, blocks, cfg)
    assert radius == 1.0 and len(mp.memory) > 0
    plain = evaluate(cv, blocks, horizons=(50,), stride=2).e_rms(50)[0]
    assert val < 0.5 * plain
    # One training trial: nothing to cross-fit; the first radius and no score.
    _, radius1, val1 = fit_task_memory(cv, trials[:1], blocks[:2], cfg)
    assert radius1 == 0.001 and np.isnan(val1)
