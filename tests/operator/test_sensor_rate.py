"""The F/T sensor at its own rate (SubjectProfile.sensor_rate_hz), held into the loop."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

from phri_intent.operator import OperatorBatch, get_subject
from phri_intent.operator.sensor import fresh_samples, repeat_stats
from phri_intent.sim import SimConfig, simulate
from phri_intent.tasks import make_task, pad_task

REPO = Path(__file__).resolve().parents[2]


def test_a_100_hz_sensor_in_the_125_hz_loop_repeats_every_fifth_sample() -> None:
    fresh = fresh_samples(1000, 0.008, 100.0)
    assert fresh[0] and (~fresh).mean() == pytest.approx(0.2, abs=0.002)
    np.testing.assert_array_equal(np.diff(np.flatnonzero(~fresh)), 5)
    assert fresh_samples(100, 0.008, 0.0).all() and fresh_samples(100, 0.008, 1000.0).all()
    # a 1 kHz sensor sampled into the loop: never a repeat; 62.5 Hz: every other step
    assert (~fresh_samples(1000, 0.008, 62.5)).mean() == pytest.approx(0.5, abs=0.002)
    with pytest.raises(ValueError, match="rate_hz"):
        fresh_samples(10, 0.008, -1.0)
    with pytest.raises(ValueError, match=r"sensor_rate_hz must be in \[0, 10000\] Hz"):
        dataclasses.replace(get_subject("base"), sensor_rate_hz=-5.0)


def _forces(profile, seed: int = 3) -> np.ndarray:
    task = make_task("linear", np.random.default_rng(seed))
    task = pad_task(task, len(task))
    ops = OperatorBatch.create([profile], [task], [np.random.default_rng(seed)])
    x = task.x_ref_r[:1].copy()
    z = np.zeros((1, 2))
    return np.stack([ops.force(i, x, z, z)[0] for i in range(len(task))])


def test_the_held_force_is_the_plain_force_on_fresh_steps_and_repeats_otherwise() -> None:
    base = get_subject("base")
    plain = _forces(base)
    held = _forces(dataclasses.replace(base, sensor_rate_hz=100.0))
    fresh = fresh_samples(len(plain), 0.008, 100.0)
    np.testing.assert_array_equal(held[fresh], plain[fresh])
    np.testing.assert_array_equal(held[1:][~fresh[1:]], held[:-1][~fresh[1:]])
    stats = repeat_stats(held, in_contact=True)  # before the grasp the force is exactly 0
    assert stats.period_samples == 5 and stats.fraction == pytest.approx(0.2, abs=0.01)
    assert repeat_stats(held).fraction > stats.fraction
    assert repeat_stats(plain, in_contact=True).fraction < 0.01  # noisy force: no repeats


def _pooled(stats) -> float:
    return sum(r.fraction * r.n_samples for r in stats) / sum(r.n_samples for r in stats)


def _logs(in_contact: bool) -> float:
    from phri_intent.data.csv_logs import read_trial

    root = Path(os.environ.get("PHRI_SHARED_DATA", REPO.parent / "shared" / "data")) / "real"
    trials = sorted(root.glob("*/trial_*"))
    if not trials:
        pytest.skip(f"no shared recordings under {root}")
    reps = [repeat_stats(read_trial(t)[0].u_h, in_contact=in_contact) for t in trials]
    assert all(r.period_samples == 5 for r in reps)
    return _pooled(reps)


def test_simulated_repeats_match_the_logs_within_two_points() -> None:
    # While in contact: the stretches of exactly 0 N repeat at any sensor rate, and the
    # simulator has more of them (before the grasp: 17.5 % of the samples here) than the
    # recordings (their deadband), so over all samples the fractions differ by that.
    in_contact = True
    logs = _logs(in_contact)  # read with the same readers as training data
    assert 0.19 < logs < 0.25
    subject = dataclasses.replace(get_subject("base"), sensor_rate_hz=100.0)
    cfg = SimConfig(trajectory="linear", controller="cgt", subject=subject, seed=0, episodes=3)
    sims = [repeat_stats(e.u_h, in_contact=in_contact) for e in simulate(cfg)]
    assert abs(_pooled(sims) - logs) <= 0.02, (_pooled(sims), logs)
    assert all(s.period_samples == 5 for s in sims)
    # the default (no sensor rate) never holds while in contact
    off = dataclasses.replace(cfg, subject="base", episodes=1)
    assert repeat_stats(simulate(off)[0].u_h, in_contact=True).fraction < 0.01


def test_the_comparison_protocol_reports_logs_and_simulation(tmp_path) -> None:
    from phri_intent.experiment.protocols.sensor_rate import sensor_rate_comparison

    root = Path(os.environ.get("PHRI_SHARED_DATA", REPO.parent / "shared" / "data")) / "real"
    if not any(root.glob("*/trial_*")):
        pytest.skip(f"no shared recordings under {root}")
    out = sensor_rate_comparison(root, episodes=1)
    real, sim = out["rows"]["real"], out["rows"]["sim base, sensor 100 Hz held"]
    assert real["period_samples"] == [5] and sim["period_samples"] == [5]
    assert abs(out["gap_points_in_contact"]) <= 2.0
    assert out["rows"]["sim base"]["fraction_in_contact"] == 0.0
    with pytest.raises(FileNotFoundError, match="trial_"):
        sensor_rate_comparison(tmp_path)


def test_sim_base_holds_a_100_hz_sensor_by_default() -> None:
    from phri_intent.experiment.protocols.sim_to_real.base import simulate_base
    from phri_intent.experiment.protocols.sim_to_real.config import SimDataConfig, SimToRealConfig
    from phri_intent.experiment.protocols.sim_to_real.robot_sets import RANDOM_ROBOTS

    assert SimDataConfig().sensor_rate_hz == 100.0
    with pytest.raises(ValueError, match=r"sensor_rate_hz must be in \[0, 10000\] Hz"):
        SimDataConfig(sensor_rate_hz=-1.0)
    sim = SimDataConfig(
        trajectories=("linear",), subjects=("base",), robots=RANDOM_ROBOTS[:1], wide_fraction=0.0
    )
    held = simulate_base(SimToRealConfig(sim=sim))[0]
    fresh = simulate_base(SimToRealConfig(sim=dataclasses.replace(sim, sensor_rate_hz=0.0)))[0]
    assert repeat_stats(held.u_h, in_contact=True).fraction == pytest.approx(0.2, abs=0.02)
    assert repeat_stats(fresh.u_h, in_contact=True).fraction < 0.01
    assert held.meta.episode_id == fresh.meta.episode_id  # the same draws, only held
