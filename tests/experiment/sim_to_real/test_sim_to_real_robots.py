"""The base dataset's robots: the real-pull CGT, random draws, the force logged early."""

from __future__ import annotations

import numpy as np
import pytest
from s2r_synth import synthetic_trial

from phri_intent.control import CGTController
from phri_intent.experiment.protocols.sim_to_real import RANDOM_ROBOTS
from phri_intent.sim.config import SimConfig
from phri_intent.sim.robots import RobotRanges, SimRobot, random_robots


def test_real_pull_robot_pulls_like_the_fitted_robot() -> None:
    """R_r = 5e-5 gives the ~310 N/m pull docs/calibration.md fitted to davide's trials."""
    for r_r, pull in ((5e-5, 312.3), (5e-4, 89.4)):
        kw = SimRobot("cgt", "cgt", r_r=r_r).sim_kwargs()
        ctrl = SimConfig(trajectory="linear", subject="base", **kw).make_controller()
        assert isinstance(ctrl, CGTController)
        assert ctrl.K_r[0, 0] == pytest.approx(pull, abs=1.0)


def test_random_robots_are_seeded_and_stay_in_their_ranges() -> None:
    r = RobotRanges()
    a, b = random_robots(40, seed=3), random_robots(40, seed=3)
    assert a == b and a != random_robots(40, seed=4)
    assert len({x.name for x in a}) == 40
    for robot in a:
        assert r.M[0] - 0.01 <= robot.M <= r.M[1] + 0.01
        assert r.C[0] - 0.01 <= robot.C <= r.C[1] + 0.01
        assert r.r_r[0] * 0.99 <= robot.r_r <= r.r_r[1] * 1.01
        assert robot.force_lead_s == 0.0 or r.lead_s[0] <= robot.force_lead_s <= r.lead_s[1]
    kinds = {x.controller for x in a}
    assert kinds == {"cgt", "mg"}
    assert 0 < sum(x.force_lead_s > 0 for x in a) < 40
    # the first robots do not change when more are drawn
    assert random_robots(5, seed=3) == a[:5]
    # the default set is a documented draw, not a hand-picked one
    assert RANDOM_ROBOTS == random_robots(36, seed=0)
    none = random_robots(10, seed=0, ranges=RobotRanges(mg_fraction=0.0, lead_fraction=0.0))
    assert all(x.controller == "cgt" and x.force_lead_s == 0.0 for x in none)
    with pytest.raises(ValueError, match="RobotRanges.M"):
        RobotRanges(M=(5.0, 1.0))
    with pytest.raises(ValueError, match="lead_fraction"):
        RobotRanges(lead_fraction=1.5)
    with pytest.raises(ValueError, match="n must be"):
        random_robots(0)


def test_force_lead_logs_the_force_early() -> None:
    ep = synthetic_trial("s/0", "base", n=300)
    out = SimRobot("lagged", "mg", force_lead_s=0.08).log(ep)  # 10 samples of 8 ms
    assert len(out) == 290
    np.testing.assert_array_equal(out.u_h, ep.u_h[10:])
    np.testing.assert_array_equal(out.x, ep.x[:290])
    assert SimRobot("plain", "mg").log(ep) is ep
    with pytest.raises(ValueError, match="force_lead_s"):
        SimRobot("bad", "mg", force_lead_s=-0.1)
