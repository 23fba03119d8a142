import numpy as np
import pytest
import scipy.linalg

from phri_intent.control import CGTConfig, CGTController, make_controller, solve_lqr
from phri_intent.control.guard import EffortGuardConfig
from phri_intent.robot import ImpedanceParams, ImpedanceRobot


def _random_psd(rng, n, rank=None):
    a = rng.normal(size=(n, rank or n))
    return a @ a.T


def _riccati_residual(c: CGTController) -> float:
    A, B, P = c.robot.A, c.robot.B, c.P
    res = A.T @ P + P @ A - P @ B @ np.linalg.solve(c.R_c, B.T) @ P + c.Q_c
    return float(np.max(np.abs(res)))


@pytest.mark.parametrize("dof", [1, 2, 6])
def test_riccati_residual_is_zero_and_loop_is_stable(dof):
    c = make_controller("cgt", dof=dof)
    assert isinstance(c, CGTController)
    assert _riccati_residual(c) < 1e-9 * max(1.0, float(np.max(np.abs(c.P))))
    np.testing.assert_allclose(c.P, c.P.T)
    assert np.all(np.linalg.eigvalsh(c.P) > 0)
    A_cl = c.robot.A - c.robot.B @ c.K_gt
    assert np.max(np.linalg.eigvals(A_cl).real) < 0
    np.testing.assert_allclose(
        np.sort(c.closed_loop_eigenvalues.real), np.sort(np.linalg.eigvals(A_cl).real)
    )
    # eq. 11 gain
    np.testing.assert_allclose(c.K_gt, np.linalg.solve(c.R_c, c.robot.B.T @ c.P))
    assert c.K_gt.shape == (2 * dof, 2 * dof) and c.K_r.shape == (dof, 2 * dof)


def test_scalar_lqr_matches_analytic_gain():
    a, b, q, r = 0.7, 2.0, 3.0, 0.5
    K, P, eig = solve_lqr(np.array([[a]]), np.array([[b]]), np.array([[q]]), np.array([[r]]))
    p = r * (a + np.sqrt(a**2 + b**2 * q / r)) / b**2
    assert P[0, 0] == pytest.approx(p, rel=1e-10)
    assert K[0, 0] == pytest.approx(b * p / r, rel=1e-10)
    assert eig[0].real == pytest.approx(-np.sqrt(a**2 + b**2 * q / r), rel=1e-10)


def test_one_dof_game_matches_closed_form_gain():
    # 1-DoF mass-damper, A = [[0, 1], [0, -c/m]], B_h = B_r = [0, 1/m]. Both players push
    # through the same channel, so the game's Riccati equation is the single-input one with
    # 1/r_eff = 1/(alpha r_h) + 1/((1 - alpha) r_r); its solution is in closed form.
    m, c_d, alpha, r_h, r_r, q1, q2 = 10.0, 100.0, 0.8, 5e-4, 2e-4, 1.0, 1e-4
    robot = ImpedanceRobot([m], [c_d], [0.0])
    cfg = CGTConfig(
        Q_hh=[q1, q2], Q_hr=[0, 0], Q_rh=[0, 0], Q_rr=[q1, q2], R_h=[r_h], R_r=[r_r], alpha=alpha
    )
    ctrl = CGTController(robot, cfg)
    a, b = c_d / m, 1.0 / m
    r_eff = 1.0 / (1.0 / (alpha * r_h) + 1.0 / ((1 - alpha) * r_r))
    # Q_c = alpha Q_hh + (1 - alpha) Q_rr = diag(q1, q2) here.
    p2 = np.sqrt(q1 * r_eff) / b
    p3 = r_eff * (-a + np.sqrt(a**2 + (b**2 / r_eff) * (2 * p2 + q2))) / b**2
    p1 = a * p2 + b**2 * p2 * p3 / r_eff
    np.testing.assert_allclose(ctrl.P, [[p1, p2], [p2, p3]], rtol=1e-9)
    np.testing.assert_allclose(ctrl.K_gt[0], b / (alpha * r_h) * np.array([p2, p3]), rtol=1e-9)
    np.testing.assert_allclose(
        ctrl.K_gt[1], b / ((1 - alpha) * r_r) * np.array([p2, p3]), rtol=1e-9
    )


def test_q_blocks_and_alpha_combine_as_eq_6_to_8():
    rng = np.random.default_rng(3)
    q = {k: _random_psd(rng, 4) for k in ("Q_hh", "Q_hr", "Q_rh", "Q_rr")}
    alpha = 0.65
    cfg = CGTConfig(**q, R_h=[1e-3, 2e-3], R_r=[3e-3, 1e-3], alpha=alpha)
    q_h, q_r, q_c, r_c = cfg.combined()
    np.testing.assert_allclose(
        q_c, alpha * (q["Q_hh"] + q["Q_hr"]) + (1 - alpha) * (q["Q_rh"] + q["Q_rr"])
    )
    np.testing.assert_allclose(q_h + q_r, q_c)
    np.testing.assert_allclose(
        r_c,
        scipy.linalg.block_diag(alpha * np.diag([1e-3, 2e-3]), (1 - alpha) * np.diag([3e-3, 1e-3])),
    )
    ctrl = CGTController(ImpedanceRobot.from_params(ImpedanceParams()), cfg)
    z_h, z_r = rng.normal(size=4), rng.normal(size=4)
    z_ref = ctrl.shared_reference(z_h[None], z_r[None])[0]
    np.testing.assert_allclose(z_ref, np.linalg.solve(q_c, q_h @ z_h + q_r @ z_r))

    # eq. 5: alpha J_h + (1 - alpha) J_r equals (z - z_ref)^T Q_c (z - z_ref) up to a
    # constant that does not depend on z (so both costs have the same minimiser in z).
    def stage_cost(z):
        def quad(w, e):
            return e @ w @ e

        j_h = quad(q["Q_hh"], z - z_h) + quad(q["Q_hr"], z - z_r)
        j_r = quad(q["Q_rr"], z - z_r) + quad(q["Q_rh"], z - z_h)
        return alpha * j_h + (1 - alpha) * j_r - quad(q_c, z - z_ref)

    consts = [stage_cost(rng.normal(size=4) * 3) for _ in range(4)]
    np.testing.assert_allclose(consts, consts[0], rtol=1e-9, atol=1e-9)

    # With agreeing references the shared one is that reference.
    np.testing.assert_allclose(ctrl.shared_reference(z_h[None], z_h[None])[0], z_h)


def test_paper_defaults_give_weighted_mean_of_references():
    c = make_controller("cgt")
    assert isinstance(c, CGTController)
    np.testing.assert_allclose(c.W_h, 0.8 * np.eye(4))
    np.testing.assert_allclose(c.W_r, 0.2 * np.eye(4))
    np.testing.assert_allclose(np.diag(c.Q_c), [1, 1, 1e-4, 1e-4])
    np.testing.assert_allclose(np.diag(c.R_c), [0.8 * 5e-4] * 2 + [0.2 * 5e-4] * 2)


def test_game_with_one_player_reduces_to_plain_lqr():
    # A robot whose effort is prohibitively expensive leaves the human alone: the human
    # rows of K_gt become the plain LQR gain of (A, B_h, Q_c, alpha R_h), the robot rows vanish.
    robot = ImpedanceRobot.from_params(ImpedanceParams())
    cfg = CGTConfig(R_r=[1e12, 1e12])
    game = CGTController(robot, cfg)
    K_lqr, P_lqr, _ = solve_lqr(robot.A, robot.B_h, game.Q_c, 0.8 * np.diag([5e-4, 5e-4]))
    np.testing.assert_allclose(game.K_gt[:2], K_lqr, rtol=1e-6)
    np.testing.assert_allclose(game.P, P_lqr, rtol=1e-6)
    assert np.max(np.abs(game.K_gt[2:])) < 1e-9 * np.max(np.abs(K_lqr))
    # And in general, with B_h = B_r, the game's P is the single-input LQR's P with the
    # parallel combination of the two players' effort weights.
    paper = make_controller("cgt")
    r_eff = np.linalg.inv(np.linalg.inv(paper.R_c[:2, :2]) + np.linalg.inv(paper.R_c[2:, 2:]))
    _, P1, _ = solve_lqr(robot.A, robot.B_h, paper.Q_c, r_eff)
    np.testing.assert_allclose(paper.P, P1, rtol=1e-9)


def test_effort_is_robot_slice_of_eq_11():
    c = make_controller("cgt")
    assert isinstance(c, CGTController)
    c.set_guard(EffortGuardConfig(max_force_n=1e9, max_force_step_n=1e9))  # the law, unbounded
    rng = np.random.default_rng(1)
    z = rng.normal(size=(7, 4))
    x_r, xd_r, x_h, xd_h = (rng.normal(size=(7, 2)) for _ in range(4))
    z_ref = c.shared_reference(np.hstack([x_h, xd_h]), np.hstack([x_r, xd_r]))
    full = c.effort_full(z, z_ref)
    np.testing.assert_allclose(c.effort(z, x_r, xd_r, x_h, xd_h), full[:, 2:], atol=1e-12)
    np.testing.assert_allclose(full, -(z - z_ref) @ c.K_gt.T)
    # xd_ref_h=None means a human reference at rest.
    z_ref0 = c.shared_reference(np.hstack([x_h, 0 * xd_h]), np.hstack([x_r, xd_r]))
    np.testing.assert_allclose(c.effort(z, x_r, xd_r, x_h), c.effort_full(z, z_ref0)[:, 2:])
    # Tip on the shared reference: no effort. Tip behind the human's reference: pushed on.
    np.testing.assert_allclose(
        c.effort(np.hstack([x_r, xd_r]), x_r, xd_r, x_r, xd_r), 0, atol=1e-12
    )
    ahead = c.effort(
        np.zeros((1, 4)), np.zeros((1, 2)), np.zeros((1, 2)), np.array([[0.01, -0.02]])
    )
    assert ahead[0, 0] > 0 and ahead[0, 1] < 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"alpha": 1.0}, r"alpha must be a number in the open interval \(0, 1\), got 1.0"),
        ({"alpha": 0}, "alpha"),
        ({"alpha": -0.2}, "alpha"),
        ({"alpha": True}, "alpha"),
        ({"R_h": [5e-4, 0.0]}, "R_h must be positive definite"),
        (
            {"Q_hh": [[1, 0.5, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]},
            "Q_hh must be symmetric",
        ),
        ({"Q_rr": [1, -1, 0, 0]}, "Q_rr must be positive semidefinite"),
        ({"Q_hr": [0, 0, 0]}, r"Q_hr must be 4x4"),
    ],
)
def test_bad_config_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CGTConfig(**kwargs)


def test_singular_q_c_and_unstabilisable_riccati_rejected():
    robot = ImpedanceRobot.from_params(ImpedanceParams())
    no_vel = CGTConfig(Q_hh=[1, 1, 0, 0], Q_rr=[1, 1, 0, 0])
    with pytest.raises(ValueError, match="Q_c .* must be positive definite"):
        CGTController(robot, no_vel)
    with pytest.raises(ValueError, match="no stabilising solution|not stabilising"):
        solve_lqr(np.array([[1.0]]), np.array([[0.0]]), np.array([[1.0]]), np.array([[1.0]]))
    with pytest.raises(ValueError, match="CGTConfig is for 2 DoF"):
        CGTController(ImpedanceRobot.from_params(ImpedanceParams.paper(3)), CGTConfig())


def test_effort_shape_errors_name_the_field():
    c = make_controller("cgt")
    z = np.zeros((3, 4))
    ok = np.zeros((3, 2))
    with pytest.raises(ValueError, match=r"z must have shape \(B, 4\)"):
        c.effort(np.zeros((3, 2)), ok, ok, ok)
    with pytest.raises(ValueError, match="x_ref_h must have shape"):
        c.effort(z, ok, ok, np.zeros((2, 2)))
