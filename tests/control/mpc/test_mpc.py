import numpy as np
import pytest

from phri_intent.control import CGTConfig, CGTController, MPCConfig, MPCController, make_controller
from phri_intent.control.base import HorizonInput
from phri_intent.control.guard import EffortGuardConfig
from phri_intent.control.mpc.config import MPCConfigError, MPCInputError
from phri_intent.control.mpc.gains import discrete_game, mpc_gains
from phri_intent.robot import ImpedanceRobot
from phri_intent.sim import SimConfig, simulate


def _robot(dof=2):
    return ImpedanceRobot([10.0] * dof, [100.0] * dof, [0.0] * dof)


def _refs(rng, b, n, d, scale=0.05):
    """Random smooth references (B, N, d) x 4 around a random state."""
    base = rng.normal(size=(b, 1, d)) * 0.1
    t = np.linspace(0, 1, n)[None, :, None]
    x_r = base + scale * t * rng.normal(size=(b, 1, d))
    x_h = base + scale * np.sin(3 * t) * rng.normal(size=(b, 1, d))
    v_r = np.gradient(x_r, axis=1) / 0.008
    v_h = np.gradient(x_h, axis=1) / 0.008
    z = np.concatenate([base[:, 0], 0.01 * rng.normal(size=(b, d))], axis=1)
    return z, x_r, v_r, x_h, v_h


@pytest.mark.parametrize("dof", [1, 2])
def test_first_step_gain_tends_to_discretised_cgt_gain(dof):
    robot = _robot(dof)
    game = CGTConfig.paper(dof)
    k_d = discrete_game(robot, game)["K"][dof:]  # robot rows of the discrete game's gain
    errs = []
    for n in (25, 100, 400):
        g = mpc_gains(robot, game, n, "stage", "game")
        errs.append(np.max(np.abs(g.Lz - k_d)) / np.max(np.abs(k_d)))
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 5e-3 and errs[2] < 0.1 * errs[0]
    # With the Riccati tail the finite horizon is exact for any N.
    g = mpc_gains(robot, game, 10, "dare", "game")
    np.testing.assert_allclose(g.Lz, k_d, rtol=1e-8, atol=1e-8)
    # And the discretised gain is the continuous CGT gain up to O(dt).
    k_c = CGTController(robot, game).K_r
    np.testing.assert_allclose(k_d, k_c, rtol=0.01, atol=1e-9)


def test_reference_gains_sum_to_state_gain():
    # K = 0: shifting the state and every reference by the same offset changes nothing.
    robot = _robot(2)
    g = mpc_gains(robot, CGTConfig.paper(2), 30, "stage", "game")
    d = 2
    total = g.Gx_h.reshape(30, d, d).sum(0) + g.Gx_r.reshape(30, d, d).sum(0)
    np.testing.assert_allclose(total.T, g.Lz[:, :d], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("human_force", ["game", "measured"])
def test_qp_and_closed_form_agree_when_no_constraint_is_active(human_force):
    robot = _robot(2)
    loose = MPCConfig(
        horizon=20,
        human_force=human_force,
        force_limit=1e4,
        speed_limit=100.0,
        workspace_lo=[-50.0, -50.0],
        workspace_hi=[50.0, 50.0],
        qp_eps=1e-9,
        qp_max_iter=200000,
        qp_time_budget_s=5.0,
    )
    c = MPCController(robot, loose)
    rng = np.random.default_rng(1)
    z, x_r, v_r, x_h, v_h = _refs(rng, 4, 20, 2)
    u_h = rng.normal(size=(4, 2))
    u_qp = c.effort_trajectory(z, x_r, v_r, x_h, v_h, u_h=u_h)
    u_cf = c.unconstrained_effort(z, HorizonInput(x_r, v_r, x_h, v_h, u_h=u_h))
    assert c.stats["qp_solves"] == 4 and c.stats["fallback_qp_cgt"] == 0
    assert c.stats["active_force"] == c.stats["active_speed"] == c.stats["active_workspace"] == 0
    np.testing.assert_allclose(u_qp, u_cf, rtol=1e-4, atol=1e-4 * np.max(np.abs(u_cf)))
    # The unconstrained controller is the same closed form.
    free = MPCController(robot, MPCConfig(horizon=20, human_force=human_force))
    np.testing.assert_allclose(free.effort_trajectory(z, x_r, v_r, x_h, v_h, u_h=u_h), u_cf)


def test_force_limit_is_reported_active_and_never_exceeded():
    robot = _robot(2)
    c = MPCController(robot, MPCConfig(horizon=20, force_limit=2.0, qp_time_budget_s=1.0))
    rng = np.random.default_rng(2)
    z, x_r, v_r, x_h, v_h = _refs(rng, 3, 20, 2, scale=0.5)
    u_free = c.unconstrained_effort(z, HorizonInput(x_r, v_r, x_h, v_h))
    assert np.max(np.abs(u_free)) > 2.0  # the limit binds
    u = c.effort_trajectory(z, x_r, v_r, x_h, v_h)
    assert np.max(np.abs(u)) <= 2.0
    assert c.stats["active_force"] >= 1 and c.stats["active_first_force"] >= 1


def _max_speed_and_extent(eps):
    v = max(float(np.max(np.abs(e.xd))) for e in eps)
    lo = np.min([e.x.min(axis=0) for e in eps], axis=0)
    hi = np.max([e.x.max(axis=0) for e in eps], axis=0)
    return v, lo, hi


@pytest.mark.parametrize("state_every", [1, 5])
def test_no_simulated_step_violates_the_constraints(state_every):
    base = dict(trajectory="linear", subject="base", controller="mpc", episodes=2, seed=4)
    free = simulate(SimConfig(**base, controller_config=MPCConfig(horizon=20)))
    v_free, lo_free, hi_free = _max_speed_and_extent(free)
    f_lim = 60.0
    v_lim = 0.8 * v_free
    lo, hi = lo_free - 0.002, hi_free + 0.002
    # The box cuts off the last 10 % of the path along its main axis.
    ax = int(np.argmax(hi - lo))
    if abs(free[0].x[-1, ax] - hi[ax]) < abs(free[0].x[-1, ax] - lo[ax]):
        hi[ax] -= 0.1 * (hi[ax] - lo[ax])
    else:
        lo[ax] += 0.1 * (hi[ax] - lo[ax])
    cfg = MPCConfig(
        horizon=20,
        human_force="measured",
        force_limit=f_lim,
        speed_limit=v_lim,
        workspace_lo=lo.tolist(),
        workspace_hi=hi.tolist(),
        qp_time_budget_s=0.5,
        state_every=state_every,
    )
    log: list = []
    eps = simulate(SimConfig(**base, controller_config=cfg), controller_log=log)
    stats = log[0]["stats"]
    assert stats["fallback_qp_cgt"] == 0 and stats["fallback_qp_shift"] == 0
    assert stats["active_speed"] > 0 and stats["active_workspace"] > 0
    tol = 1e-4  # OSQP's tolerance on the state bounds
    for e in eps:
        assert np.max(np.abs(e.u_r)) <= f_lim
        assert np.max(np.abs(e.xd)) <= v_lim + tol
        assert np.all(e.x >= lo - tol) and np.all(e.x <= hi + tol)


def test_bad_configuration_gets_named_errors():
    with pytest.raises(ValueError, match="alpha must be a number in the open interval"):
        MPCConfig(game=CGTConfig(alpha=1.0))
    with pytest.raises(MPCConfigError, match="horizon must be an integer >= 1"):
        MPCConfig(horizon=0)
    with pytest.raises(MPCConfigError, match="workspace box is infeasible"):
        MPCConfig(workspace_lo=[0.0, 0.0], workspace_hi=[1.0, -1.0])
    with pytest.raises(MPCConfigError, match="force_limit must be a positive"):
        MPCConfig(force_limit=-1.0)
    with pytest.raises(
        MPCConfigError, match=r"state_every must be an integer in \[1, horizon=50\]"
    ):
        MPCConfig(state_every=51)
    with pytest.raises(MPCConfigError, match="given together"):
        MPCConfig(workspace_lo=[0.0, 0.0])
    with pytest.raises(MPCConfigError, match="time budget"):
        MPCController(_robot(2), MPCConfig(force_limit=5.0, qp_time_budget_s=1e-9))
    with pytest.raises(MPCConfigError, match="3 values; the robot has 2"):
        MPCController(_robot(2), MPCConfig(speed_limit=[1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="longer than the forecast, SimConfig.horizon = 50"):
        SimConfig(
            trajectory="linear",
            subject="base",
            controller="mpc",
            controller_config=MPCConfig(horizon=60),
        )


def test_bad_input_in_the_loop_falls_back_and_is_counted():
    robot = _robot(2)
    c = MPCController(robot, MPCConfig(horizon=20))
    rng = np.random.default_rng(3)
    z, x_r, v_r, x_h, v_h = _refs(rng, 3, 20, 2)
    with pytest.raises(MPCInputError, match="shorter than the MPC horizon 20"):
        c.effort_trajectory(z, x_r[:, :10], v_r[:, :10], x_h[:, :10], v_h[:, :10])
    x_bad = x_h.copy()
    x_bad[1, 5, 0] = np.nan
    with pytest.raises(MPCInputError, match=r"NaN or inf for episodes \[1\]"):
        c.effort_trajectory(z, x_r, v_r, x_bad, v_h, strict=True)
    u = c.effort_trajectory(z, x_r, v_r, x_bad, v_h)
    assert c.stats["fallback_nan"] == 1 and np.all(np.isfinite(u))
    cgt = c.fallback.effort(z[1:2], x_r[1:2, 0], v_r[1:2, 0], x_r[1:2, 0], v_r[1:2, 0])
    np.testing.assert_allclose(u[1], cgt[0])
    good = c.effort_trajectory(z, x_r, v_r, x_h, v_h)
    np.testing.assert_allclose(u[[0, 2]], good[[0, 2]])


def test_failed_qp_serves_the_last_plan_shifted_then_the_cgt():
    robot = _robot(2)
    c = MPCController(robot, MPCConfig(horizon=3, force_limit=50.0, qp_time_budget_s=1.0))
    c.set_guard(EffortGuardConfig(max_force_step_n=1e9))  # the plans' steps, not the rate bound
    rng = np.random.default_rng(4)
    z, x_r, v_r, x_h, v_h = _refs(rng, 1, 3, 2)
    c.effort_trajectory(z, x_r, v_r, x_h, v_h)
    plan = c._plans[0][0].copy()  # type: ignore[index]
    assert c._qp is not None
    c._qp.budget = 0.0  # every later solve is over budget
    u1 = c.effort_trajectory(z, x_r, v_r, x_h, v_h)
    u2 = c.effort_trajectory(z, x_r, v_r, x_h, v_h)
    np.testing.assert_allclose(u1[0], plan[1])
    np.testing.assert_allclose(u2[0], plan[2])
    u3 = c.effort_trajectory(z, x_r, v_r, x_h, v_h)  # plan used up: the CGT
    cgt = c.fallback.effort(z, x_r[:, 0], v_r[:, 0], x_r[:, 0], v_r[:, 0])
    np.testing.assert_allclose(u3, np.clip(cgt, -50.0, 50.0))
    assert c.stats["fallback_qp_shift"] == 2 and c.stats["fallback_qp_cgt"] == 1


def test_six_dof_and_batch_rows_are_independent():
    c = make_controller("mpc", dof=6)
    assert isinstance(c, MPCController) and c.reference_horizon == 50
    rng = np.random.default_rng(5)
    z, x_r, v_r, x_h, v_h = _refs(rng, 4, 50, 6)
    u = c.effort_trajectory(z, x_r, v_r, x_h, v_h)
    one = c.effort_trajectory(z[2:3], x_r[2:3], v_r[2:3], x_h[2:3], v_h[2:3])
    assert u.shape == (4, 6)
    np.testing.assert_allclose(one[0], u[2], atol=1e-12)


def test_simulation_with_mpc_is_deterministic_and_reads_the_forecast():
    from phri_intent.data.layout import FeatureLayout
    from phri_intent.predict.baselines import make_baseline

    cfg = SimConfig(trajectory="curved", subject="gentle", controller="mpc", episodes=2, seed=1)
    pred = make_baseline("constant-velocity", FeatureLayout())
    a = simulate(cfg, pred)
    b = simulate(cfg, pred)
    for ea, eb in zip(a, b, strict=True):
        np.testing.assert_array_equal(ea.u_r, eb.u_r)
        np.testing.assert_array_equal(ea.x, eb.x)
    # Without a forecast the MPC runs on the nominal path: a different effort.
    c = simulate(cfg)
    assert not np.allclose(a[0].u_r[200:300], c[0].u_r[200:300])


def test_measured_force_qp_has_only_the_robot_inputs_as_variables():
    cfg = MPCConfig(human_force="measured", force_limit=8.0, speed_limit=0.2, state_every=5)
    c = MPCController(_robot(2), cfg)
    assert c._qp is not None
    # 2 DoF, N = 50: 100 robot inputs; rows: 100 force + 2 x 2 x 11 knots (1, 5, ..., 50).
    assert c._qp.P.shape == (100, 100)
    assert c._qp.A.shape == (100 + 2 * 11, 100)
