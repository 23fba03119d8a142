"""The calibration protocol (experiment.protocols.calibration) from Python, in seconds."""

from __future__ import annotations

import numpy as np
import pytest

from phri_intent.control.fitted import FittedAdmittance, admittance_fit
from phri_intent.experiment.protocols import calibration as cal
from phri_intent.operator import OperatorBatch, get_subject
from phri_intent.report.calibration import markdown
from phri_intent.robot import ImpedanceRobot
from phri_intent.sim import episode_rngs
from phri_intent.tasks import make_task, pad_task

FIT = {"M": 9.0, "C": 95.0, "k_p": 300.0, "k_v": 0.0, "r2": 1.0}


def _inline_replay(traj: str, subject: str, episodes: int, seed: int) -> np.ndarray:
    """The loop bench/calibration.py wrote out by hand before the redesign (issue 17)."""
    robot = ImpedanceRobot([FIT["M"]] * 2, [FIT["C"]] * 2, [0.0, 0.0])
    rngs = episode_rngs(seed, episodes)
    task_list = [make_task(traj, r_task) for r_task, _ in rngs]
    T = max(len(tk) for tk in task_list)
    padded = [pad_task(tk, T) for tk in task_list]
    ops = OperatorBatch.create([get_subject(subject)] * episodes, padded, [r for _, r in rngs])
    ref = np.stack([tk.x_ref_r for tk in padded], axis=1)
    ref_d = np.stack([tk.xd_ref_r for tk in padded], axis=1)
    z = np.concatenate([ref[0], np.zeros((episodes, 2))], axis=1)
    xdd = np.zeros((episodes, 2))
    rec = np.empty((3, T, episodes, 2))
    for i in range(T):
        x, xd = z[:, :2], z[:, 2:]
        u_h = ops.force(i, x, xd, xdd)
        u_r = FIT["k_p"] * (ref[i] - x) + FIT["k_v"] * (ref_d[i] - xd)
        rec[0, i], rec[1, i], rec[2, i] = x, xd, u_h
        z_next = robot.step(z, u_h, u_r)
        xdd = (z_next[:, 2:] - xd) / robot.dt
        z = z_next
    return rec


def test_fitted_robot_in_the_closed_loop_replays_the_old_hand_written_loop_bit_for_bit():
    eps, speed = cal.replay_fitted_robot([("linear", "base", 2)], FIT, seed=4)
    rec = _inline_replay("linear", "base", 2, seed=4)
    assert len(eps) == 2 and speed > 0
    for b, ep in enumerate(eps):
        n = len(ep)
        np.testing.assert_array_equal(ep.x, rec[0, :n, b])
        np.testing.assert_array_equal(ep.xd, rec[1, :n, b])
        np.testing.assert_array_equal(ep.u_h, rec[2, :n, b])
        assert np.all(np.isnan(ep.u_r)) and ep.meta.episode_id == f"replay-linear-base-{b}"


def test_fitted_admittance_pulls_with_its_gains_and_reads_no_human_reference():
    ctrl = FittedAdmittance(9.0, 95.0, 300.0, 20.0)
    z = np.array([[0.1, 0.2, 0.05, -0.1]])
    ref, ref_d = np.array([[0.3, 0.2]]), np.array([[0.0, 0.1]])
    u = ctrl.effort(z, ref, ref_d, np.full((1, 2), 1e3))
    np.testing.assert_allclose(u, [[300.0 * 0.2 - 20.0 * 0.05, 20.0 * 0.2]])
    assert not ctrl.uses_human_reference and ctrl.reference_horizon == 0
    np.testing.assert_array_equal(np.diag(ctrl.robot.K), [0.0, 0.0])


def test_admittance_fit_recovers_the_robot_a_replay_ran_on():
    eps, _ = cal.replay_fitted_robot([("linear", "base", 2), ("sine", "base", 1)], FIT, seed=0)
    fit = admittance_fit(eps)
    assert fit["r2"] > 0.98
    assert fit["M"] == pytest.approx(FIT["M"], rel=0.15)
    assert fit["C"] == pytest.approx(FIT["C"], rel=0.05)
    assert fit["k_p"] == pytest.approx(FIT["k_p"], rel=0.05)


def test_distribution_gaps_and_page_from_simulated_groups():
    sim, _ = cal.simulate_group([("linear", "base", 2)], seed=1)
    replay, _ = cal.replay_fitted_robot([("linear", "base", 2)], FIT, seed=1)
    d = cal.distribution(sim, motion_only=True)
    assert d["episodes"] == 2 and d["samples"] < sum(len(e) for e in sim)
    for q in cal.QUANTITIES:
        assert d[q]["p5"] <= d[q]["p50"] <= d[q]["p95"] <= d[q]["max"]
    groups = {}
    for name, eps in [
        ("real davide", replay),
        ("sim base, paper CGT", sim),
        ("sim base, fitted robot", replay),
        ("real adriano", sim),
        ("sim laggard, paper CGT", sim),
    ]:
        groups[name] = {
            "motion": cal.distribution(eps, motion_only=True),
            "whole": cal.distribution(eps, motion_only=False),
            "realtime_factor": None,
        }
    results = {"admittance_fit": {"davide": FIT}, "groups": groups}
    results["gap"] = cal.gaps(results)
    assert results["gap"]["sim base, fitted robot"]["force"]["p50"] == 1.0
    assert results["gap"]["sim laggard, paper CGT"]["speed"]["p95"] == 1.0
    page = markdown(results, "python bench/calibration.py")
    assert "| sim base, fitted robot | 2 |" in page and "| davide | 9.0 | 95.0 | 300 |" in page


def test_ratio_gap_divides_each_simulated_row_by_each_person() -> None:
    rows = {
        "real a": {"ratio": {"imp": {"10": 2.0, "50": 4.0}}},
        "sim": {"ratio": {"imp": {"10": 2.0, "50": 2.0}}},
        "real b": {"ratio": {"imp": {"10": 1.0, "50": 2.0}}},
    }
    gap = cal.ratio_gap(rows, ("a", "b"))
    assert gap == {
        "sim": {"a": {"imp": {"10": 1.0, "50": 0.5}}, "b": {"imp": {"10": 2.0, "50": 1.0}}}
    }
