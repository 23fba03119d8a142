import numpy as np
import pytest

from phri_intent.control import (
    CGTConfig,
    IMPConfig,
    IMPController,
    MGController,
    make_controller,
)
from phri_intent.control.impedance import critical_damping
from phri_intent.robot import ImpedanceParams, ImpedanceRobot


def test_imp_runs_spring_with_90_percent_critical_damping():
    c = make_controller("imp")
    assert isinstance(c, IMPController)
    np.testing.assert_allclose(np.diag(c.robot.K), [200.0, 200.0])
    np.testing.assert_allclose(np.diag(c.robot.C), 0.9 * 2 * np.sqrt(200.0 * 10.0) * np.ones(2))
    np.testing.assert_allclose(np.diag(c.robot.M), [10.0, 10.0])
    # Underdamped by 10 %: complex eigenvalues with damping ratio 0.9.
    eig = np.linalg.eigvals(c.robot.A)
    zeta = -eig.real / np.abs(eig)
    np.testing.assert_allclose(zeta, 0.9, rtol=1e-9)


def test_critical_damping_general_matrices():
    M = np.array([[10.0, 2.0], [2.0, 6.0]])
    K = np.array([[200.0, -30.0], [-30.0, 120.0]])
    C = critical_damping(M, K)
    np.testing.assert_allclose(C, C.T)
    # Every mode is critically damped: eigenvalues of A come in equal (real) pairs.
    r = ImpedanceRobot(M, C, K)
    eig = np.sort(np.linalg.eigvals(r.A).real)
    np.testing.assert_allclose(eig[0], eig[1], rtol=1e-4)
    np.testing.assert_allclose(eig[2], eig[3], rtol=1e-4)
    np.testing.assert_allclose(
        critical_damping(np.diag([4.0, 9.0]), np.diag([1.0, 4.0])), np.diag([4.0, 12.0])
    )


def test_imp_tracks_a_moving_reference_without_a_person():
    c = make_controller("imp")
    t = np.arange(600) * c.robot.dt
    v = np.array([0.1, -0.05])
    x_ref = t[:, None] * v
    z = np.zeros((1, 4))  # starts on the reference at rest: must catch up with its velocity
    zero = np.zeros((1, 2))
    for i in range(600):
        eq = c.equilibrium(x_ref[i][None], v[None], zero)
        assert eq is not None
        u_r = c.effort(z, x_ref[i][None], v[None], x_ref[i][None])
        np.testing.assert_array_equal(u_r, 0.0)
        z = c.robot.step(z, zero, u_r, *eq)
    # The equilibrium is held over each period (ZOH), which delays it by half a period.
    np.testing.assert_allclose(z[0, :2], x_ref[-1] + v * c.robot.dt / 2, atol=1e-6)
    # The sampled velocity carries a small periodic ripple from the held equilibrium.
    np.testing.assert_allclose(z[0, 2:], v, atol=5e-5)


def test_mg_is_plain_mass_damper():
    c = make_controller("mg")
    assert isinstance(c, MGController)
    np.testing.assert_array_equal(c.robot.K, 0)
    np.testing.assert_allclose(np.diag(c.robot.C), [100.0, 100.0])
    assert c.equilibrium(np.ones((1, 2)), np.ones((1, 2)), np.ones((1, 2))) is None
    np.testing.assert_array_equal(c.effort(np.ones((4, 4)), *(np.ones((4, 2)),) * 3), 0)


def test_stiff_base_rejected_for_imp_and_mg():
    stiff = ImpedanceParams(K=[10.0, 10.0])
    with pytest.raises(ValueError, match="MG is a plain mass-damper"):
        make_controller("mg", impedance=stiff)
    with pytest.raises(ValueError, match="IMP sets its own stiffness"):
        make_controller("imp", impedance=stiff)
    with pytest.raises(ValueError, match="stiffness .*positive definite"):
        IMPConfig(stiffness=[200.0, 0.0])
    with pytest.raises(ValueError, match="damping_ratio"):
        IMPConfig(damping_ratio=-0.1)


def test_make_controller_errors():
    with pytest.raises(ValueError, match=r"unknown controller 'pid'; allowed: cgt, imp, mg"):
        make_controller("pid")
    with pytest.raises(
        ValueError, match="controller 'imp' takes a IMPConfig or None, got a CGTConfig"
    ):
        make_controller("imp", config=CGTConfig())
    with pytest.raises(ValueError, match="'mg' takes no config"):
        make_controller("mg", config=IMPConfig())
    with pytest.raises(ValueError, match="impedance has 2 DoF, but dof=6"):
        make_controller("cgt", dof=6, impedance=ImpedanceParams())
    with pytest.raises(ValueError, match="IMPConfig is for 2 DoF"):
        make_controller("imp", dof=3, config=IMPConfig())


def test_make_controller_passes_configs_and_impedance():
    c = make_controller(
        "imp",
        config=IMPConfig(stiffness=[50.0, 80.0], damping_ratio=1.0),
        impedance=ImpedanceParams(M=[4.0, 4.0]),
    )
    np.testing.assert_allclose(np.diag(c.robot.C), 2 * np.sqrt(np.array([50.0, 80.0]) * 4.0))
    g = make_controller("cgt", config=CGTConfig(alpha=0.5), dt=0.004)
    assert g.robot.dt == 0.004
    assert g.config.alpha == 0.5  # type: ignore[attr-defined]
