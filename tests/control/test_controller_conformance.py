"""One conformance test over every registered controller (Gymnasium's check_env spirit)."""

import numpy as np
import pytest

from phri_intent.control import CONTROLLERS, Controller, make_controller
from phri_intent.robot import ImpedanceRobot


@pytest.mark.parametrize("dof", [2, 6])
@pytest.mark.parametrize("name", CONTROLLERS)
def test_controller_conformance(name, dof):
    c = make_controller(name, dof=dof)
    assert isinstance(c, Controller)
    assert c.name == name
    assert isinstance(c.robot, ImpedanceRobot) and c.robot.dof == dof == c.dof
    assert isinstance(c.uses_human_reference, bool)
    rng = np.random.default_rng(0)
    b = 5
    z = rng.normal(size=(b, 2 * dof))
    x_r, xd_r, xdd_r, x_h, xd_h = (rng.normal(size=(b, dof)) for _ in range(5))
    u = c.effort(z, x_r, xd_r, x_h, xd_h)
    assert u.shape == (b, dof) and np.all(np.isfinite(u))
    # Batched: row b of the batch equals the effort computed alone.
    one = c.effort(z[1:2], x_r[1:2], xd_r[1:2], x_h[1:2], xd_h[1:2])
    np.testing.assert_allclose(one[0], u[1], atol=1e-12)
    # At rest on agreeing references there is nothing to assist.
    at_ref = c.effort(np.hstack([x_r, xd_r]), x_r, xd_r, x_r, xd_r)
    np.testing.assert_allclose(at_ref, 0.0, atol=1e-10)
    eq = c.equilibrium(x_r, xd_r, xdd_r)
    assert eq is None or (len(eq) == 3 and all(np.shape(e) == (b, dof) for e in eq))
    # Closed loop without a person: the tip at rest on a fixed reference stays there.
    x_fix = rng.normal(size=(1, dof))
    still = np.zeros((1, dof))
    zz = np.hstack([x_fix, still])
    for _ in range(50):
        u_r = c.effort(zz, x_fix, still, x_fix, still)
        e = c.equilibrium(x_fix, still, still)
        zz = c.robot.step(zz, still, u_r, *(e or (None, None, None)))
    np.testing.assert_allclose(zz[0, :dof], x_fix[0], atol=1e-10)
    with pytest.raises(ValueError, match="z must have shape"):
        c.effort(np.zeros((b, dof)), x_r, xd_r, x_h)
