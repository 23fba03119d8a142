"""The controller checker: hold any controller, yours included, to the ``Controller`` interface.

Library code, as Gymnasium ships ``check_env``: the conformance test runs it over every
registered controller, and a user runs it on their own subclass of
:class:`~phri_intent.control.base.Controller` before the simulator or the server uses it::

    from phri_intent.control.check import check_controller
    check_controller(MyController(robot))           # raises ControllerCheckError if not

What it holds a controller to:

* **protocol members**: a :class:`~phri_intent.control.base.Controller` with a non-empty
  ``name``, a ``robot`` (:class:`~phri_intent.robot.ImpedanceRobot`) whose ``dof`` is the
  controller's, a bool ``uses_human_reference``, an int ``reference_horizon`` >= 0 and
  :meth:`~phri_intent.control.base.Controller.diagnostics` returning
  :class:`~phri_intent.control.base.ControllerDiagnostics`;
* **shape and finiteness**: ``effort`` of (B, 2d) states returns a finite (B, d) effort (N);
  with a horizon, ``effort_trajectory`` too;
* **batched**: an episode's effort in a batch equals its effort alone;
* **units and sign**: at rest on agreeing references there is nothing to assist (u_r = 0),
  and the tip at rest on a fixed reference stays there in closed loop;
* **equilibrium**: None or three (B, d) arrays;
* **bad input**: a state of the wrong shape is refused with a ValueError.
"""

from __future__ import annotations

import numpy as np

from phri_intent.control.base import Controller, ControllerDiagnostics
from phri_intent.robot import ImpedanceRobot

#: Batch size of the probe states.
BATCH = 5

#: How close a batched effort must come to the same episode alone (N).
BATCH_ATOL = 1e-9

#: Largest effort (N) at rest on agreeing references, and largest drift (m) of the tip at
#: rest on a fixed reference after :data:`STILL_STEPS` closed-loop steps.
REST_ATOL = 1e-8
STILL_STEPS = 50


class ControllerCheckError(ValueError):
    """A controller does not meet the interface; the message names it and the rule."""


def _fail(name: object, rule: str) -> ControllerCheckError:
    return ControllerCheckError(f"controller {name!r}: {rule}")


def _check_members(controller: object) -> Controller:
    if not isinstance(controller, Controller):
        raise ControllerCheckError(
            f"{type(controller).__name__} is not a phri_intent.control.base.Controller "
            "(subclass it and implement _effort)"
        )
    name = getattr(controller, "name", None)
    if not isinstance(name, str) or not name:
        raise _fail(name, f"the member 'name' must be a non-empty str, got {name!r}")
    robot = getattr(controller, "robot", None)
    if not isinstance(robot, ImpedanceRobot):
        raise _fail(name, f"the member 'robot' must be an ImpedanceRobot, got {robot!r}")
    if not isinstance(controller.uses_human_reference, bool):
        raise _fail(name, "the member 'uses_human_reference' must be a bool")
    n = controller.reference_horizon
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise _fail(name, f"the member 'reference_horizon' must be an int >= 0, got {n!r}")
    if not isinstance(controller.diagnostics(), ControllerDiagnostics):
        raise _fail(name, "diagnostics() must return a ControllerDiagnostics")
    return controller


def _check_effort(name: str, u: np.ndarray, b: int, d: int, what: str) -> np.ndarray:
    u = np.asarray(u, dtype=np.float64)
    if u.shape != (b, d):
        raise _fail(name, f"{what} must return shape (B, dof) = {(b, d)}, got {u.shape}")
    if not np.all(np.isfinite(u)):
        raise _fail(name, f"{what} returned NaN or inf")
    return u


def check_controller(controller: object, *, seed: int = 0) -> None:
    """Check that ``controller`` meets the :class:`~phri_intent.control.base.Controller` rules.

    The controller is :meth:`~phri_intent.control.base.Controller.reset` before and after.

    Args:
        controller: Any object meant as a controller.
        seed: Seed of the random probe states and references.

    Raises:
        ControllerCheckError: The first rule it breaks (see the module docstring), with the
            controller's name and what was expected.
    """
    c = _check_members(controller)
    name, d = c.name, c.robot.dof
    rng = np.random.default_rng(seed)
    b = BATCH
    c.reset()
    z = rng.normal(size=(b, 2 * d))
    x_r, xd_r, xdd_r, x_h, xd_h = (rng.normal(size=(b, d)) for _ in range(5))
    u = _check_effort(name, c.effort(z, x_r, xd_r, x_h, xd_h), b, d, "effort")
    c.reset()
    one = c.effort(z[1:2], x_r[1:2], xd_r[1:2], x_h[1:2], xd_h[1:2])
    if not np.allclose(one[0], u[1], rtol=0.0, atol=BATCH_ATOL):
        raise _fail(name, "an episode's effort in a batch differs from its effort alone")
    c.reset()
    at_ref = c.effort(np.hstack([x_r, xd_r]), x_r, xd_r, x_r, xd_r)
    if not np.abs(at_ref).max() <= REST_ATOL:
        raise _fail(
            name,
            f"at rest on agreeing references the effort must be 0 N, got up to "
            f"{np.abs(at_ref).max():.3g} N",
        )
    eq = c.equilibrium(x_r, xd_r, xdd_r)
    if eq is not None and (len(eq) != 3 or any(np.shape(e) != (b, d) for e in eq)):
        raise _fail(name, "equilibrium must return None or three (B, dof) arrays")
    if c.reference_horizon > 0:
        n = c.reference_horizon
        c.reset()
        traj = [rng.normal(size=(b, n, d)) for _ in range(4)]
        ut = c.effort_trajectory(z, *traj, u_h=rng.normal(size=(b, d)))
        _check_effort(name, ut, b, d, "effort_trajectory")
    c.reset()
    x_fix = rng.normal(size=(1, d))
    still = np.zeros((1, d))
    zz = np.hstack([x_fix, still])
    for _ in range(STILL_STEPS):
        u_r = c.effort(zz, x_fix, still, x_fix, still)
        e = c.equilibrium(x_fix, still, still)
        zz = c.robot.step(zz, still, u_r, *(e or (None, None, None)))
    drift = float(np.abs(zz[0, :d] - x_fix[0]).max())
    if not drift <= REST_ATOL:
        raise _fail(
            name,
            f"the tip at rest on a fixed reference drifted {drift:.3g} m in {STILL_STEPS} steps",
        )
    try:
        c.effort(np.zeros((b, d)), x_r, xd_r, x_h)
    except ValueError:
        pass
    else:
        raise _fail(name, f"effort accepted a state of shape {(b, d)}; expected a ValueError")
    finally:
        c.reset()
