"""The F/T driver's low-pass (SubjectProfile.sensor_lowpass_hz) and its use in the base data."""

import dataclasses

import numpy as np
import pytest
import scipy.signal

from phri_intent.experiment.protocols.sim_to_real import (
    SimDataConfig,
    SimToRealConfig,
    simulate_base,
)
from phri_intent.operator import SUBJECTS, OperatorBatch, SubjectProfile, get_subject
from phri_intent.sim import SimConfig, simulate
from phri_intent.sim.robots import SimRobot
from phri_intent.tasks import make_task, pad_task


def _forces(profile: SubjectProfile, seed: int = 3) -> np.ndarray:
    """(T, 1, 2) measured forces of one person on a still robot at the task's start."""
    task = make_task("linear", np.random.default_rng(seed))
    task = pad_task(task, len(task))
    ops = OperatorBatch.create([profile], [task], [np.random.default_rng(seed)])
    x = task.x_ref_r[:1].copy()  # (1, 2)
    z = np.zeros((1, 2))
    return np.stack([ops.force(i, x, z, z) for i in range(len(task))])


def test_lowpass_is_the_first_order_filter_of_the_unfiltered_force() -> None:
    base = get_subject("base")  # noisy: sensor and motor noise
    f_c = 12.7
    raw = _forces(base)
    filtered = _forces(dataclasses.replace(base, sensor_lowpass_hz=f_c))
    pole = np.exp(-2.0 * np.pi * f_c * 0.008)
    assert pole == pytest.approx(0.529, abs=1e-3)  # the real recordings' pole per 8 ms
    expected = scipy.signal.lfilter([1.0 - pole], [1.0, -pole], raw, axis=0)  # from rest
    np.testing.assert_allclose(filtered, expected, rtol=0, atol=1e-12)
    # on white sensor noise the increments shrink by sqrt((1 - pole) / (1 + pole)) = 0.56
    ratio = np.std(np.diff(filtered[:, 0], axis=0)) / np.std(np.diff(raw[:, 0], axis=0))
    assert ratio < 0.6


def test_lowpass_defaults_off_and_is_validated() -> None:
    assert all(s.sensor_lowpass_hz == 0.0 for s in SUBJECTS.values())
    assert "sensor_lowpass_hz" in SubjectProfile.optional_keys()
    with pytest.raises(ValueError, match=r"sensor_lowpass_hz must be in \[0, 1000\] Hz"):
        dataclasses.replace(get_subject("base"), sensor_lowpass_hz=-1.0)
    with pytest.raises(ValueError, match="SimDataConfig.sensor_lowpass_hz"):
        SimDataConfig(sensor_lowpass_hz=-2.0)
    with pytest.raises(ValueError, match="SimDataConfig.motor_noise_hz_scale"):
        SimDataConfig(motor_noise_hz_scale=0.0)
    with pytest.raises(ValueError, match="SimDataConfig.motor_noise_hz_scale"):
        SimDataConfig(motor_noise_hz_scale=True)


def test_base_data_uses_the_filter_seeded_and_off_gives_the_plain_subjects() -> None:
    robot = SimRobot("p", "cgt", r_r=5e-4)
    cfg = SimToRealConfig(
        sim=SimDataConfig(
            trajectories=("linear",),
            subjects=("base",),
            robots=(robot,),
            intermittent_fraction=0.0,
            wide_fraction=0.0,
        )
    )
    assert (cfg.sim.sensor_lowpass_hz, cfg.sim.motor_noise_hz_scale) == (12.7, 0.5)
    a, b = simulate_base(cfg), simulate_base(cfg)
    np.testing.assert_array_equal(a[0].u_h, b[0].u_h)
    np.testing.assert_array_equal(a[0].xd, b[0].xd)
    # 0 Hz, a scale of 1, no held sensor: the registered subject, as before the options
    plain_sim = dataclasses.replace(
        cfg.sim, sensor_lowpass_hz=0.0, motor_noise_hz_scale=1.0, sensor_rate_hz=0.0
    )
    off = simulate_base(dataclasses.replace(cfg, sim=plain_sim))
    plain = simulate(SimConfig(trajectory="linear", subject="base", seed=0, **robot.sim_kwargs()))
    np.testing.assert_array_equal(off[0].u_h, plain[0].u_h)
    assert a[0].meta.episode_id == off[0].meta.episode_id
    # the filtered force driving the admittance leaves a smoother velocity
    rough = [float(np.std(np.diff(e.xd[:, 0], n=2))) for e in (a[0], off[0])]
    assert rough[0] < 0.6 * rough[1]
