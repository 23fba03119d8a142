"""One conformance test over every registered controller (Gymnasium's check_env spirit).

The rules live in the library (:func:`phri_intent.control.check.check_controller`), so a
user runs the same checker on their own controller; this test runs it over every registered
one and shows that it names what a broken controller gets wrong.
"""

import numpy as np
import pytest

from phri_intent.control import CONTROLLERS, ArbitrationConfig, make_controller
from phri_intent.control.base import Controller, PointInput
from phri_intent.control.check import ControllerCheckError, check_controller
from phri_intent.robot import ImpedanceParams, ImpedanceRobot


@pytest.mark.parametrize("dof", [2, 6])
@pytest.mark.parametrize("name", CONTROLLERS)
def test_controller_conformance(name, dof):
    c = make_controller(name, dof=dof)
    assert c.name == name and c.dof == dof
    check_controller(c)


def test_arbitrated_controller_conforms():
    # (An arbitrated MPC's point interface holds the reference position over its horizon
    # while its velocity moves, so it is not "at rest" there: it is driven through
    # effort_trajectory, tests/control/test_arbitration.py.)
    check_controller(make_controller("cgt", arbitration=ArbitrationConfig(policy="force")))


class _Pusher(Controller):
    """Pushes 1 N on every axis whatever the state: breaks the rest rule."""

    name = "pusher"

    def __init__(self, dof: int = 2) -> None:
        self.robot = ImpedanceRobot.from_params(ImpedanceParams.paper(dof), 0.008)

    def _effort(self, z: np.ndarray, ref: PointInput) -> np.ndarray:
        b = ref.check(z, self.dof)
        return np.ones((b, self.dof))


class _Transposed(_Pusher):
    name = "transposed"

    def _effort(self, z: np.ndarray, ref: PointInput) -> np.ndarray:
        b = ref.check(z, self.dof)
        return np.zeros((self.dof, b))


class _Coupled(_Pusher):
    """Mixes the episodes of a batch: breaks the batched rule."""

    name = "coupled"

    def _effort(self, z: np.ndarray, ref: PointInput) -> np.ndarray:
        ref.check(z, self.dof)
        e = ref.x_ref_r - z[:, : self.dof]
        return e + e.mean(axis=0, keepdims=True)


class _Unnamed(_Pusher):
    name = ""


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (_Pusher(), "at rest on agreeing references"),
        (_Transposed(), r"shape \(B, dof\)"),
        (_Coupled(), "in a batch differs"),
        (_Unnamed(), "'name' must be a non-empty str"),
        (object(), "is not a phri_intent.control.base.Controller"),
    ],
)
def test_checker_names_what_is_wrong(bad, match):
    with pytest.raises(ControllerCheckError, match=match):
        check_controller(bad)


def test_diagnostics_are_declared_copies():
    # An online alpha reports the alpha of every step; the dict is a copy, not the live one.
    c = make_controller("cgt", arbitration=ArbitrationConfig(policy="force"))
    assert c.diagnostics().alpha is None
    z = np.zeros((3, 4))
    ref = np.zeros((3, c.reference_horizon, 2))
    for _ in range(4):
        c.effort_trajectory(z, ref, ref, ref, ref, u_h=np.full((3, 2), 5.0))
    diag = c.diagnostics()
    assert diag.alpha is not None and diag.alpha.shape == (4, 3)
    assert diag.stats["steps"] == 12
    diag.stats["steps"] = -1  # type: ignore[index]
    assert c.diagnostics().stats["steps"] == 12
    assert make_controller("imp").diagnostics().stats == {}


def test_arbitrated_controller_names_its_inner_controller():
    c = make_controller("cgt", arbitration=ArbitrationConfig())
    assert c.inner.name == "cgt" and c.inner is not c
    with pytest.warns(DeprecationWarning, match="use ArbitratedController.inner"):
        assert c.base is c.inner
