"""The simulated base dataset: seeded, and each randomisation drawn from its own stream."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from phri_intent.experiment.protocols.sim_to_real import (
    SimDataConfig,
    SimToRealConfig,
    simulate_base,
)
from phri_intent.sim.robots import SimRobot


def _cfg(**sim: object) -> SimToRealConfig:
    return SimToRealConfig(sim=SimDataConfig(**sim))  # type: ignore[arg-type]


def _with(cfg: SimToRealConfig, **sim: object) -> SimToRealConfig:
    return replace(cfg, sim=replace(cfg.sim, **sim))  # type: ignore[arg-type]


def test_simulate_base_is_seeded_and_has_unique_ids() -> None:
    cfg = _cfg(
        trajectories=("linear",),
        subjects=("base",),
        robots=(SimRobot("p", "cgt", r_r=5e-4), SimRobot("m", "mg", M=3.0, C=60.0)),
        episodes=2,
    )
    a, b = simulate_base(cfg), simulate_base(cfg)
    assert len(a) == 4
    assert len({e.meta.episode_id for e in a}) == 4
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.x, y.x)
    # The light mass-damper has no pull: its episodes stray further from the reference.
    dev = [float(np.abs(e.x - e.x_ref_r).max()) for e in a]
    assert max(dev[2:]) > max(dev[:2])


def test_wide_obstacles_take_the_operators_further_off_the_reference() -> None:
    """wide_fraction draws from its own stream: 0 leaves the dataset as it was."""
    cfg = _cfg(
        trajectories=("linear", "sine"),
        subjects=("base", "gentle"),
        robots=(SimRobot("m", "mg", M=3.0, C=60.0),),
        wide_fraction=0.0,
    )
    plain = simulate_base(cfg)
    off = simulate_base(_with(cfg, wide_fraction=0.0, wide_obstacle=(0.2, 0.3)))
    wide = simulate_base(_with(cfg, wide_fraction=1.0, wide_obstacle=(0.2, 0.3)))
    for a, b in zip(plain, off, strict=True):
        np.testing.assert_array_equal(a.x, b.x)
    dev = [
        [float(np.linalg.norm(e.x[:, :2] - e.x_ref_r[:, :2], axis=1).max()) for e in eps]
        for eps in (plain, wide)
    ]
    assert max(dev[0]) < 0.2 < min(dev[1])
    assert SimToRealConfig().to_dict()["wide_obstacle"] == [0.05, 0.4]


def test_pace_randomisation_slows_the_subjects_down() -> None:
    """pace_fraction scales speed_factor from its own stream: 0 leaves the dataset as it was."""
    cfg = _cfg(
        trajectories=("linear",),
        subjects=("base", "hasty"),
        robots=(SimRobot("p", "cgt", r_r=5e-4),),
        wide_fraction=0.0,
        pace_fraction=0.0,
    )
    plain = simulate_base(cfg)
    same = simulate_base(_with(cfg, pace=(0.3, 0.3)))
    slow = simulate_base(_with(cfg, pace_fraction=1.0, pace=(0.5, 0.5)))
    for a, b in zip(plain, same, strict=True):
        np.testing.assert_array_equal(a.x, b.x)
    for a, b in zip(plain, slow, strict=True):
        # half the speed: the person needs longer, and the episode runs on until they arrive
        assert b.duration > a.duration + 3.0
        speed = [float(np.percentile(np.linalg.norm(e.xd[:, :2], axis=1), 95)) for e in (a, b)]
        assert speed[1] < 0.8 * speed[0]
    with pytest.raises(ValueError, match="pace_fraction"):
        SimDataConfig(pace_fraction=-0.1)
    with pytest.raises(ValueError, match="pace"):
        SimDataConfig(pace=(0.1, 1.0))


def test_round_trips_come_from_their_own_stream() -> None:
    """round_trip_fraction: 0 leaves the dataset as it was; 1 makes every task a round trip."""
    cfg = _cfg(
        trajectories=("linear",),
        subjects=("base", "laggard"),
        robots=(SimRobot("m", "mg", M=3.0, C=60.0),),
        wide_fraction=0.0,
    )
    plain = simulate_base(cfg)
    trips = simulate_base(_with(cfg, round_trip_fraction=1.0))
    for a, b in zip(plain, simulate_base(_with(cfg, round_trip_fraction=0.0)), strict=True):
        np.testing.assert_array_equal(a.x, b.x)
    for a, b in zip(plain, trips, strict=True):
        # one-way: the person ends ~0.5 m from the start; a round trip brings them back
        assert abs(a.x[-1, 0] - a.x[0, 0]) > 0.4
        assert abs(b.x[-1, 0] - b.x[0, 0]) < 0.05 and b.x[:, 0].max() - b.x[0, 0] > 0.4
    with pytest.raises(ValueError, match="round_trip_fraction"):
        SimDataConfig(round_trip_fraction=2.0)
