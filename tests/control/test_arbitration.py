from dataclasses import replace

import numpy as np
import pytest

from phri_intent.control import (
    ArbitratedController,
    ArbitrationConfig,
    CGTConfig,
    CGTController,
    MPCConfig,
    MPCController,
    make_controller,
)
from phri_intent.control.arbitration import GainSchedule
from phri_intent.control.guard import EffortGuardConfig
from phri_intent.robot import ImpedanceRobot
from phri_intent.sim import SimConfig, simulate


def _robot():
    return ImpedanceRobot([10.0, 10.0], [100.0, 100.0], [0.0, 0.0])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"policy": "vote"}, "policy must be one of fixed, force, confidence"),
        ({"alpha": 1.0}, r"alpha must be in the open interval \(0, 1\), got 1.0"),
        ({"alpha_min": 0.9, "alpha": 0.8}, "alpha_min <= alpha <= alpha_max"),
        ({"rate_per_s": 0.0}, "rate_per_s must be positive"),
        ({"max_force_step_n": -1.0}, "max_force_step_n must be positive"),
        ({"force_low_n": 5.0, "force_high_n": 5.0}, "force_low_n < force_high_n"),
        ({"error_lag": 0}, "error_lag must be an integer >= 1"),
        ({"grid_step": 0.0}, r"grid_step must be in \(0, 0.5\]"),
        ({"error_reference": "tip"}, "error_reference must be one of position, intention"),
        ({"intention_stiffness": 0.0}, "intention_stiffness must be positive"),
    ],
)
def test_bad_config_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ArbitrationConfig(**kwargs)


def test_schedule_at_a_grid_alpha_is_that_controller():
    robot = _robot()
    game = CGTConfig.paper(2)
    grid = np.array([0.6, 0.7, 0.8, 0.9])
    sch = GainSchedule("cgt", robot, grid, game)
    rng = np.random.default_rng(0)
    z = rng.normal(size=(3, 4))
    x_r, v_r, x_h, v_h = (rng.normal(size=(3, 2)) for _ in range(4))
    gu = sch.grid_efforts(z, x_r, v_r, x_h, v_h, None)
    for a in grid:
        cgt = CGTController(robot, CGTConfig.paper(2, alpha=float(a)))
        cgt.set_guard(EffortGuardConfig(max_force_n=1e9, max_force_step_n=1e9))  # the law alone
        ref = cgt.effort(z, x_r, v_r, x_h, v_h)
        np.testing.assert_allclose(sch.at(gu, np.full(3, a)), ref, rtol=1e-12, atol=1e-12)
    # Between two grid points: the linear interpolation of the two efforts.
    mid = sch.at(gu, np.full(3, 0.75))
    np.testing.assert_allclose(mid, 0.5 * (gu[:, 1] + gu[:, 2]), rtol=1e-12)


def test_fixed_alpha_reproduces_the_plain_controllers():
    from phri_intent.data.layout import FeatureLayout
    from phri_intent.predict.baselines import make_baseline

    pred = make_baseline("constant-velocity", FeatureLayout())
    base = dict(trajectory="curved", subject="hasty", episodes=2, seed=2)
    fixed = ArbitrationConfig(policy="fixed")
    for name in ("cgt", "mpc"):
        plain = simulate(SimConfig(controller=name, **base), pred)
        arb = simulate(SimConfig(controller=name, arbitration=fixed, **base), pred)
        for a, b in zip(plain, arb, strict=True):
            np.testing.assert_allclose(a.u_r, b.u_r, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("controller", ["cgt", "mpc"])
@pytest.mark.parametrize("policy", ["force", "confidence"])
def test_alpha_is_bounded_rate_limited_and_bumpless_at_every_step(controller, policy):
    cfg = ArbitrationConfig(
        policy=policy,
        max_force_step_n=0.005,
        rate_per_s=5.0,
        force_low_n=0.5,
        force_high_n=5.0,
        error_low_m=0.0005,
        error_high_m=0.005,
    )
    log: list = []
    sim = SimConfig(
        trajectory="sine",
        subject="firm",
        controller=controller,
        episodes=2,
        seed=5,
        arbitration=cfg,
    )
    simulate(sim, controller_log=log)
    alpha = log[0]["alpha"]  # (T, B)
    stats = log[0]["stats"]
    assert alpha.shape[1] == 2
    assert np.all(alpha >= cfg.alpha_min - 1e-12) and np.all(alpha <= cfg.alpha_max + 1e-12)
    steps = np.abs(np.diff(alpha, axis=0))
    assert steps.max() <= cfg.rate_per_s * 0.008 + 1e-12
    assert np.ptp(alpha) > 0.02  # the policy did move alpha
    assert stats["max_alpha_force_step_n"] <= cfg.max_force_step_n + 1e-9
    assert stats["shortened"] > 0  # the bound was needed, and held


def test_force_step_bound_checked_against_the_gains_at_every_step():
    # Recompute, step by step, the force change alpha alone made, from the schedule itself.
    robot = _robot()
    base = MPCController(robot, MPCConfig(horizon=10, game=CGTConfig.paper(2)))
    cfg = ArbitrationConfig(policy="force", max_force_step_n=0.2, force_low_n=0.0)
    c = ArbitratedController(base, cfg)
    rng = np.random.default_rng(1)
    z = np.zeros((1, 4))
    prev = None
    for i in range(200):
        x_h = np.cumsum(np.full((1, 10, 2), 0.001), axis=1) + 0.01 * i
        v_h = np.full((1, 10, 2), 0.125)
        x_r = np.zeros((1, 10, 2))
        v_r = np.zeros((1, 10, 2))
        u_h = np.array([[20.0 * np.sin(i / 10.0) ** 2, 0.0]]) + rng.normal(size=(1, 2))
        a_before = c.alpha.copy() if c.alpha is not None else np.full(1, cfg.alpha)
        u = c.effort_trajectory(z, x_r, v_r, x_h, v_h, u_h=u_h)
        gu = c.schedule.grid_efforts(z, x_r, v_r, x_h, v_h, u_h)
        step = np.linalg.norm(c.schedule.at(gu, c.alpha) - c.schedule.at(gu, a_before))
        assert step <= cfg.max_force_step_n + 1e-9
        np.testing.assert_allclose(u, c.schedule.at(gu, c.alpha))
        z = robot.step(z, u_h, u)
        prev = c.alpha
    assert prev is not None and prev[0] > cfg.alpha  # the force raised alpha


def test_confidence_policy_tracks_the_forecast_error():
    robot = _robot()
    cfg = ArbitrationConfig(policy="confidence", error_lag=5, rate_per_s=100.0, smoothing_s=0.0)
    c = make_controller("cgt", arbitration=cfg, reference_index=3)
    assert isinstance(c, ArbitratedController) and c.reference_horizon == 5
    z = np.zeros((1, 4))
    ref = np.zeros((1, 5, 2))
    for _ in range(40):  # a forecast that comes true: alpha rises to alpha_max
        c.effort_trajectory(z, ref, ref, ref, ref)
    assert c.alpha is not None and c.alpha[0] == pytest.approx(cfg.alpha_max)
    wrong = np.full((1, 5, 2), 0.1)  # forecasts 14 cm off what happens: alpha falls
    for _ in range(200):
        c.effort_trajectory(z, ref, ref, wrong, ref)
    assert c.alpha[0] == pytest.approx(cfg.alpha_min)
    del robot


def test_intention_check_distrusts_a_forecast_the_person_pushes_against():
    from phri_intent.control.arbitration import INTENTION_ARBITRATION

    cfg = replace(INTENTION_ARBITRATION, rate_per_s=100.0, smoothing_s=0.0)
    assert cfg.alpha_max > 0.95  # the re-tuned bound may go above the old 0.95
    k = cfg.intention_stiffness
    z = np.zeros((1, 4))
    ref = np.zeros((1, 50, 2))
    # The tip sits where the (wrong) forecast says: a position check trusts it; the person
    # pulls 20 mm back towards where they want to be, and the intention check does not.
    wrong = np.full((1, 50, 2), 0.02)
    z_at = np.concatenate([wrong[:, 0], np.zeros((1, 2))], axis=1)
    pull = np.full((1, 2), -0.02 * k)
    for reference, expect in (("position", cfg.alpha_max), ("intention_now", cfg.alpha_min)):
        c = make_controller("mpc", arbitration=replace(cfg, error_reference=reference))
        for _ in range(60):
            c.effort_trajectory(z_at, wrong, ref, wrong, ref, u_h=pull)
        assert c.alpha is not None and c.alpha[0] == pytest.approx(expect), reference
    # A forecast that agrees with the force keeps alpha at its bound.
    c = make_controller("mpc", arbitration=cfg)
    for _ in range(60):
        c.effort_trajectory(z, ref, ref, ref, ref, u_h=np.zeros((1, 2)))
    assert c.alpha[0] == pytest.approx(cfg.alpha_max)


def test_arbitration_refused_where_it_cannot_apply():
    with pytest.raises(ValueError, match="controller 'mg' has no alpha to arbitrate"):
        make_controller("mg", arbitration=ArbitrationConfig())
    with pytest.raises(ValueError, match="not supported with a constrained MPC"):
        make_controller("mpc", config=MPCConfig(force_limit=5.0), arbitration=ArbitrationConfig())
    with pytest.raises(ValueError, match="SimConfig.arbitration must be an ArbitrationConfig"):
        SimConfig(
            trajectory="linear", subject="base", controller="imp", arbitration=ArbitrationConfig()
        )
