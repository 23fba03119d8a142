"""Assistive controllers behind one interface: LQ-CGT (the paper's), IMP and MG (comparisons).

Use :func:`make_controller` to build one by name::

    from phri_intent.control import make_controller
    ctrl = make_controller("cgt", dof=2)
    u_r = ctrl.effort(z, x_ref_r, xd_ref_r, x_ref_h)
"""

from __future__ import annotations

from phri_intent import DT
from phri_intent.control.arbitration import ArbitratedController, ArbitrationConfig
from phri_intent.control.base import Controller, ControllerDiagnostics, HorizonInput, PointInput
from phri_intent.control.cgt import PAPER_ALPHA, CGTConfig, CGTController, solve_lqr
from phri_intent.control.impedance import IMPConfig, IMPController, MGController
from phri_intent.control.mpc.config import MPCConfig, MPCConfigError
from phri_intent.control.mpc.controller import MPCController
from phri_intent.predict.base import REFERENCE_INDEX
from phri_intent.robot import ImpedanceParams, ImpedanceRobot

#: Registered controller names.
CONTROLLERS: tuple[str, ...] = ("cgt", "imp", "mg", "mpc")

#: Config class each controller accepts (None: it takes none).
CONFIG_TYPES: dict[str, type | None] = {
    "cgt": CGTConfig,
    "imp": IMPConfig,
    "mg": None,
    "mpc": MPCConfig,
}

#: Controllers whose alpha an :class:`ArbitrationConfig` may set online.
ARBITRATED: tuple[str, ...] = ("cgt", "mpc")

__all__ = [
    "ARBITRATED",
    "CONFIG_TYPES",
    "CONTROLLERS",
    "PAPER_ALPHA",
    "ArbitratedController",
    "ArbitrationConfig",
    "CGTConfig",
    "CGTController",
    "Controller",
    "ControllerDiagnostics",
    "HorizonInput",
    "IMPConfig",
    "IMPController",
    "MGController",
    "MPCConfig",
    "MPCConfigError",
    "MPCController",
    "PointInput",
    "check_controller_name",
    "make_controller",
    "solve_lqr",
]


def check_controller_name(name: str) -> str:
    """Return ``name`` if it is a registered controller, else raise ValueError listing them."""
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(CONTROLLERS)}")
    return name


def make_controller(
    name: str,
    dof: int = 2,
    *,
    config: CGTConfig | IMPConfig | MPCConfig | None = None,
    impedance: ImpedanceParams | None = None,
    dt: float = DT,
    arbitration: ArbitrationConfig | None = None,
    reference_index: int = REFERENCE_INDEX,
) -> Controller:
    """Build a registered controller with its impedance model.

    Args:
        name: ``cgt``, ``imp``, ``mg`` or ``mpc``.
        dof: Cartesian degrees of freedom (2 in the paper's x-y experiments, 6 for full poses).
        config: The controller's own config (:class:`CGTConfig` for ``cgt``,
            :class:`IMPConfig` for ``imp``, :class:`MPCConfig` for ``mpc``; ``mg`` takes
            none); None for the paper's values.
        impedance: Base inertia and damping (K must be zero for ``imp`` and ``mg``); None for
            :meth:`ImpedanceParams.paper` at ``dof``.
        dt: Control period (s).
        arbitration: An online alpha for ``cgt`` or ``mpc`` (None: the config's fixed alpha).
        reference_index: Forecast point (0-based) an arbitrated CGT takes as the human
            reference (the simulator's ``reference_index``).

    Returns:
        The controller; its ``robot`` is the impedance model the simulator must run.

    Raises:
        ValueError: Unknown name, a config of the wrong type or dof, or an impedance whose dof
            differs from ``dof``.
    """
    check_controller_name(name)
    params = ImpedanceParams.paper(dof) if impedance is None else impedance
    if params.dof != dof:
        raise ValueError(f"impedance has {params.dof} DoF, but dof={dof} was asked for")
    expected = CONFIG_TYPES[name]
    if config is not None and (expected is None or not isinstance(config, expected)):
        allowed = "no config" if expected is None else f"a {expected.__name__} or None"
        raise ValueError(f"controller {name!r} takes {allowed}, got a {type(config).__name__}")
    if arbitration is not None and name not in ARBITRATED:
        raise ValueError(
            f"controller {name!r} has no alpha to arbitrate; arbitration applies to "
            f"{', '.join(ARBITRATED)}"
        )
    robot = ImpedanceRobot.from_params(params, dt)
    if name in ARBITRATED:
        inner: CGTController | MPCController
        if name == "cgt":
            assert config is None or isinstance(config, CGTConfig)
            inner = CGTController(robot, config)
        else:
            assert config is None or isinstance(config, MPCConfig)
            inner = MPCController(robot, config)
        if arbitration is None:
            return inner
        return ArbitratedController(inner, arbitration, reference_index=reference_index)
    if name == "imp":
        assert config is None or isinstance(config, IMPConfig)
        return IMPController(robot, config)
    return MGController(robot)
