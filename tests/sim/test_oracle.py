"""The intention oracle hands the controller exactly the simulated person's intention."""

from __future__ import annotations

import numpy as np
import pytest

from phri_intent.control.base import HorizonInput
from phri_intent.control.mpc import MPCController
from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.paper.forecast_value import COMPARISON_MPC
from phri_intent.operator import OperatorBatch, get_subject
from phri_intent.sim import SimConfig
from phri_intent.sim.loop import IntentionOracle, OracleError, closed_loop
from phri_intent.tasks.draw import make_task
from phri_intent.tasks.instance import pad_task


class _Spy(MPCController):
    """The MPC, recording the human trajectory it is handed each step."""

    seen: list[np.ndarray]

    def _effort_trajectory(self, z: np.ndarray, ref: HorizonInput) -> np.ndarray:
        self.seen.append(np.array(ref.x_ref_h_traj, copy=True))
        return super()._effort_trajectory(z, ref)


def test_oracle_equals_the_simulators_intention() -> None:
    cfg = SimConfig(
        trajectory="linear", subject="cautious", controller="mpc", controller_config=COMPARISON_MPC
    )
    ctrl = _Spy(cfg.make_controller().robot, COMPARISON_MPC)
    ctrl.seen = []
    rngs = [np.random.default_rng(s) for s in (1, 2)]
    tasks = [make_task("linear", np.random.default_rng(s)) for s in (3, 4)]
    T = max(len(t) for t in tasks)
    padded = [pad_task(t, T) for t in tasks]
    ops = OperatorBatch.create([get_subject("cautious")] * 2, padded, rngs, None)
    lay = FeatureLayout()
    closed_loop(ctrl, ops, padded, predictor=IntentionOracle(lay))
    k, n = lay.window, lay.horizon
    assert len(ctrl.seen) == T
    held = np.concatenate([ops.x_ref_h, np.repeat(ops.x_ref_h[:, -1:], n, axis=1)], axis=1)
    for i in (k - 1, k + 200, T - 10, T - 1):
        np.testing.assert_array_equal(ctrl.seen[i], held[:, i + 1 : i + n + 1])
    # Before k samples exist no predictor is consulted: the nominal reference is used.
    ref = np.stack([p.x_ref_r for p in padded])
    np.testing.assert_array_equal(ctrl.seen[0][:, 0], ref[:, 1])


def test_oracle_refuses_recorded_windows() -> None:
    lay = FeatureLayout()
    with pytest.raises(OracleError, match="only inside the simulator"):
        IntentionOracle(lay).predict(np.zeros((1, lay.window, lay.n_features)))
