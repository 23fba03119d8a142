import numpy as np
import pytest
import scipy.linalg

from phri_intent.robot import ImpedanceParams, ImpedanceRobot


def test_default_params_are_the_papers():
    p = ImpedanceParams()
    assert p.dof == 2
    np.testing.assert_array_equal(p.M, np.diag([10.0, 10.0]))
    np.testing.assert_array_equal(p.C, np.diag([100.0, 100.0]))
    np.testing.assert_array_equal(p.K, np.zeros((2, 2)))
    p6 = ImpedanceParams.paper(6)
    assert p6.dof == 6
    np.testing.assert_array_equal(np.diag(p6.C), [100.0] * 6)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"M": [10.0, -1.0]}, "M .*positive definite"),
        ({"M": [10.0, 0.0]}, "M .*positive definite"),
        ({"C": [[100.0, 5.0], [0.0, 100.0]]}, "C .*symmetric"),
        ({"K": [-1.0, 0.0]}, "K .*semidefinite"),
        ({"C": [100.0, 100.0, 100.0]}, "C must be 2x2"),
        ({"M": [[1.0, 2.0, 3.0]]}, "M must be a diagonal"),
        ({"K": [0.0, np.nan]}, "K must be finite"),
    ],
)
def test_bad_params_are_rejected_with_the_field_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ImpedanceParams(**kwargs)


def test_bad_dt_rejected():
    with pytest.raises(ValueError, match="dt must be a positive"):
        ImpedanceRobot([10, 10], [100, 100], [0, 0], dt=0.0)


def test_state_space_matches_eq2():
    r = ImpedanceRobot([2.0, 4.0], [10.0, 20.0], [3.0, 0.0])
    m_inv = np.diag([0.5, 0.25])
    np.testing.assert_allclose(r.A[:2, 2:], np.eye(2))
    np.testing.assert_allclose(r.A[2:, :2], -m_inv @ np.diag([3.0, 0.0]))
    np.testing.assert_allclose(r.A[2:, 2:], -m_inv @ np.diag([10.0, 20.0]))
    np.testing.assert_allclose(r.B_h[2:], m_inv)
    np.testing.assert_array_equal(r.B_h, r.B_r)
    assert r.B.shape == (4, 4) and r.Bd.shape == (4, 4)
    np.testing.assert_allclose(r.Ad, scipy.linalg.expm(r.A * r.dt), rtol=1e-12, atol=1e-14)


def _fine_integration(r, z, force, steps):
    """RK4 with 200 substeps per period, the force held (ZOH)."""
    h = r.dt / 200

    def f(zz):
        return r.A @ zz + r.B_h @ force

    for _ in range(steps * 200):
        k1 = f(z)
        k2 = f(z + 0.5 * h * k1)
        k3 = f(z + 0.5 * h * k2)
        k4 = f(z + h * k3)
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return z


def test_zoh_matches_fine_integration_with_spring_and_equilibrium():
    r = ImpedanceRobot([[10.0, 1.0], [1.0, 8.0]], [60.0, 90.0], [200.0, 50.0])
    z0 = np.array([0.1, -0.2, 0.3, 0.05])
    u_h = np.array([5.0, -3.0])
    u_r = np.array([1.0, 2.0])
    x0 = np.array([0.05, 0.02])
    xd0 = np.array([0.1, 0.0])
    xdd0 = np.array([0.0, 0.3])
    w = r.M @ xdd0 + r.C @ xd0 + r.K @ x0
    z = z0[None]
    for _ in range(10):
        z = r.step(z, u_h[None], u_r[None], x0[None], xd0[None], xdd0[None])
    ref = _fine_integration(r, z0, u_h + u_r + w, 10)
    np.testing.assert_allclose(z[0], ref, rtol=1e-9, atol=1e-11)
    # A single explicit Euler step per period would be off by far more than that tolerance.
    euler = z0.copy()
    for _ in range(10):
        euler = euler + r.dt * (r.A @ euler + r.B_h @ (u_h + u_r + w))
    assert np.max(np.abs(euler - ref)) > 1e-6


def test_steady_velocity_is_force_over_damping_when_k_is_zero():
    r = ImpedanceRobot([10.0, 10.0], [100.0, 50.0], [0.0, 0.0])
    f = np.array([[20.0, -5.0]])
    z = np.zeros((1, 4))
    for _ in range(2000):  # 16 s, time constant M/C <= 0.2 s
        z = r.step(z, f, np.zeros((1, 2)))
    np.testing.assert_allclose(z[0, 2:], f[0] / np.array([100.0, 50.0]), rtol=1e-9)


def test_step_is_batched_and_matches_row_by_row():
    r = ImpedanceRobot.from_params(ImpedanceParams.paper(3))
    rng = np.random.default_rng(0)
    z = rng.normal(size=(5, 6))
    u_h = rng.normal(size=(5, 3))
    u_r = rng.normal(size=(5, 3))
    out = r.step(z, u_h, u_r)
    for b in range(5):
        np.testing.assert_allclose(out[b], r.Ad @ z[b] + r.Bd @ np.concatenate([u_h[b], u_r[b]]))
    acc = r.acceleration(z, out)
    np.testing.assert_allclose(acc, (out[:, 3:] - z[:, 3:]) / r.dt)


def test_equilibrium_spring_pulls_to_x0():
    r = ImpedanceRobot([10.0], [80.0], [200.0])
    z = np.zeros((1, 2))
    x0 = np.array([[0.3]])
    zero = np.zeros((1, 1))
    for _ in range(1500):
        z = r.step(z, zero, zero, x0=x0)
    np.testing.assert_allclose(z[0], [0.3, 0.0], atol=1e-9)


def test_with_added_mass_changes_translational_axes_only():
    r = ImpedanceRobot.from_params(ImpedanceParams.paper(6))
    heavy = r.with_added_mass(2.5)
    np.testing.assert_allclose(np.diag(heavy.M), [12.5, 12.5, 12.5, 10.0, 10.0, 10.0])
    np.testing.assert_array_equal(heavy.C, r.C)
    # Slower response: the same force accelerates the heavier tip less in one step.
    f = np.ones((1, 6))
    z = np.zeros((1, 12))
    assert np.all(heavy.step(z, f, 0 * f)[0, 6:9] < r.step(z, f, 0 * f)[0, 6:9])
    with pytest.raises(ValueError, match="added mass"):
        r.with_added_mass(-1.0)
