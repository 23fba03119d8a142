"""Cooperative LQ model-predictive control over the whole forecast (beyond the paper).

Modules: :mod:`.config` (``MPCConfig`` and its errors), :mod:`.gains` (the closed-form
horizon gains of the unconstrained game), :mod:`.qp` (the constrained step as an OSQP QP),
:mod:`.controller` (``MPCController``: the receding horizon and its counted fallbacks; the
method is described there).
"""

from phri_intent.control.mpc.config import (
    HUMAN_FORCE,
    TERMINALS,
    Limit,
    MPCConfig,
    MPCConfigError,
    MPCInputError,
    robot_limits,
)
from phri_intent.control.mpc.controller import MPCController
from phri_intent.control.mpc.gains import (
    MPCGains,
    apply_gains,
    condensed,
    discrete_game,
    mpc_gains,
)
from phri_intent.control.mpc.qp import CondensedQP

__all__ = [
    "HUMAN_FORCE",
    "TERMINALS",
    "CondensedQP",
    "Limit",
    "MPCConfig",
    "MPCConfigError",
    "MPCController",
    "MPCGains",
    "MPCInputError",
    "apply_gains",
    "condensed",
    "discrete_game",
    "mpc_gains",
    "robot_limits",
]
