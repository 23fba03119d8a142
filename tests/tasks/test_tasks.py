import numpy as np
import pytest

from phri_intent.data.episode import Episode, EpisodeError, EpisodeMeta
from phri_intent.tasks import (
    EXTRA_AXES,
    OBSTACLE_SIZE,
    RECORDED,
    ROUND_TRIP_HOLD,
    ROUND_TRIP_SPEED,
    ROUND_TRIP_STRETCH,
    TRAJECTORIES,
    WIDE_OBSTACLE_SIZE,
    TaskInstance,
    make_task,
    minimum_jerk,
    pad_task,
    smooth_trapezoid,
    task_from_episode,
)


def _task(name: str, seed: int = 0, **kw) -> TaskInstance:
    return make_task(name, np.random.default_rng(seed), **kw)


@pytest.mark.parametrize("name", TRAJECTORIES)
def test_shapes_timing_and_extent_like_the_recordings(name):
    for seed in range(4):
        task = _task(name, seed)
        n = len(task)
        assert task.name == name
        assert task.t.shape == (n,) and task.t[0] == 0.0
        np.testing.assert_allclose(np.diff(task.t), 0.008)
        for a in (task.x_ref_r, task.xd_ref_r, task.xdd_ref_r):
            assert a.shape == (n, 2)
        assert 0.5 <= task.start_pause <= 2.0
        assert 10.0 - 1e-9 <= task.motion_end - task.start_pause <= 16.0 + 1e-9
        assert 1.0 - 0.01 <= task.duration - task.motion_end <= 3.0 + 0.01
        x = task.x_ref_r
        assert 0.44 <= x[-1, 0] - x[0, 0] <= 0.56  # ~0.5 m along +x
        assert -0.13 <= x[0, 0] <= -0.07 and -0.64 <= x[0, 1] <= -0.59
        # at rest during the start pause and the still end
        pause = task.t < task.start_pause
        still = task.t > task.motion_end
        assert np.all(task.xd_ref_r[pause] == 0.0) and np.all(task.xd_ref_r[still] == 0.0)
        np.testing.assert_allclose(x[pause], np.broadcast_to(x[0], x[pause].shape))
        np.testing.assert_allclose(x[still], np.broadcast_to(x[-1], x[still].shape), atol=1e-9)
        # peak speed of the order of davide's (0.08-0.12 m/s)
        assert 0.06 < np.linalg.norm(task.xd_ref_r, axis=1).max() < 0.16


@pytest.mark.parametrize("name", TRAJECTORIES)
def test_derivatives_match_the_positions(name):
    task = _task(name, 3)
    v_num = np.gradient(task.x_ref_r, task.t, axis=0)
    a_num = np.gradient(task.xd_ref_r, task.t, axis=0)
    vmax = np.abs(task.xd_ref_r).max()
    amax = np.abs(task.xdd_ref_r).max()
    assert np.abs(v_num - task.xd_ref_r).max() < 0.01 * vmax
    assert np.abs(a_num - task.xdd_ref_r).max() < 0.05 * amax


def test_shapes_of_each_trajectory():
    lin = _task("linear", 1).x_ref_r
    np.testing.assert_allclose(lin[:, 1], lin[0, 1])  # straight along x
    for seed in range(6):
        cur = _task("curved", seed).x_ref_r
        bulge = np.abs(cur[:, 1] - cur[0, 1]).max()
        assert 0.045 <= bulge <= 0.155
        sine = _task("sine", seed).x_ref_r
        dy = sine[:, 1] - sine[0, 1]
        assert 0.12 <= dy.max() <= 0.18 and 0.12 <= -dy.min() <= 0.18  # S: both ways
        zz = _task("eval", seed)
        dz = zz.x_ref_r[:, 1] - zz.x_ref_r[0, 1]
        assert dz.max() > 0.05 and dz.min() < -0.05
        # the zig-zag stops at its two corners: the speed falls to ~0 inside the motion
        moving = (zz.t > zz.start_pause + 1.0) & (zz.t < zz.motion_end - 1.0)
        speed = np.linalg.norm(zz.xd_ref_r[moving], axis=1)
        assert speed.min() < 1e-3 and speed.max() > 0.05
    # the eval path leaves the straight line between its end points (unlike linear)
    ev = _task("eval", 0).x_ref_r
    assert np.abs(ev[:, 1] - ev[0, 1]).max() > 0.05


def test_random_but_deterministic():
    a, b, c = _task("sine", 7), _task("sine", 7), _task("sine", 8)
    for f in ("t", "x_ref_r", "xd_ref_r", "xdd_ref_r"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    np.testing.assert_array_equal(a.obstacle.center, b.obstacle.center)
    assert a.obstacle.t_appear == b.obstacle.t_appear
    assert len(a) != len(c) or not np.array_equal(a.x_ref_r, c.x_ref_r)


def test_unknown_name_lists_the_allowed_ones():
    with pytest.raises(
        ValueError, match=r"unknown trajectory 'zigzag'.*linear, curved, sine, eval"
    ):
        _task("zigzag")
    with pytest.raises(ValueError, match="dof"):
        _task("linear", dof=1)
    with pytest.raises(ValueError, match="dt"):
        _task("linear", dt=0.0)


@pytest.mark.parametrize("dof", [3, 6])
def test_extra_axes_stay_constant(dof):
    task = _task("curved", 2, dof=dof)
    assert task.x_ref_r.shape[1] == dof
    np.testing.assert_array_equal(
        task.x_ref_r[:, 2:], np.broadcast_to(EXTRA_AXES[: dof - 2], (len(task), dof - 2))
    )
    assert np.all(task.xd_ref_r[:, 2:] == 0) and np.all(task.xdd_ref_r[:, 2:] == 0)
    assert task.obstacle.center.shape == (dof,) and np.all(task.obstacle.normal[2:] == 0)
    np.testing.assert_allclose(task.x_ref_r[:, :2], _task("curved", 2).x_ref_r)


@pytest.mark.parametrize("name", TRAJECTORIES)
def test_obstacle_on_the_path_seen_before_it_is_reached(name):
    for seed in range(8):
        task = _task(name, seed)
        obs = task.obstacle
        assert obs is not None
        assert task.start_pause <= obs.t_appear <= obs.t_pass - 1.0
        assert task.start_pause < obs.t_pass < task.motion_end
        i = int(round(obs.t_pass / task.dt))
        on_path = task.x_ref_r[i]
        assert np.linalg.norm(obs.center - on_path) <= 0.0101
        np.testing.assert_allclose(obs.center, on_path + obs.offset * obs.normal, atol=1e-12)
        # normal is across the direction of motion
        v = task.xd_ref_r[i]
        assert abs(v @ obs.normal) < 1e-9 * max(1.0, np.linalg.norm(v)) + 1e-12
        assert 0.02 <= obs.half_size <= 0.04
    assert _task("linear", 0, obstacle=False).obstacle is None
    # obstacles appear at different times and places
    times = {round(_task("linear", s).obstacle.t_pass, 2) for s in range(8)}
    assert len(times) > 4


@pytest.mark.parametrize("name", TRAJECTORIES)
def test_wide_obstacles_are_drawn_from_their_range_and_seen_earlier(name):
    """The size range changes only the obstacle's width and when it shows; the path is kept."""
    for seed in range(8):
        small = _task(name, seed)
        wide = _task(name, seed, obstacle_size=WIDE_OBSTACLE_SIZE)
        np.testing.assert_array_equal(small.x_ref_r, wide.x_ref_r)
        a, b = small.obstacle, wide.obstacle
        assert a is not None and b is not None
        assert WIDE_OBSTACLE_SIZE[0] <= b.half_size <= WIDE_OBSTACLE_SIZE[1]
        assert b.t_pass == a.t_pass and b.offset == a.offset
        np.testing.assert_array_equal(b.center, a.center)
        # the same draw, mapped onto the wider range
        u = (a.half_size - OBSTACLE_SIZE[0]) / (OBSTACLE_SIZE[1] - OBSTACLE_SIZE[0])
        assert b.half_size == pytest.approx(
            WIDE_OBSTACLE_SIZE[0] + u * (WIDE_OBSTACLE_SIZE[1] - WIDE_OBSTACLE_SIZE[0])
        )
        assert small.start_pause <= b.t_appear <= a.t_appear
        assert b.t_appear <= b.t_pass - 1.0
    # a range at or under the small obstacles' top keeps the appearance time as it was
    same = _task("linear", 3, obstacle_size=(0.03, 0.03))
    assert same.obstacle.t_appear == _task("linear", 3).obstacle.t_appear
    assert same.obstacle.half_size == 0.03


@pytest.mark.parametrize("bad", [(0.0, 0.1), (0.2, 0.1), (0.1, 2.0), (0.1,), "wide", (np.nan, 0.1)])
def test_bad_obstacle_size_is_refused_naming_the_range(bad):
    with pytest.raises(ValueError, match="obstacle_size must be"):
        _task("linear", 0, obstacle_size=bad)


def test_pad_task_holds_the_last_sample():
    task = _task("linear", 0)
    n = len(task)
    padded = pad_task(task, n + 50)
    assert len(padded) == n + 50
    np.testing.assert_allclose(np.diff(padded.t), task.dt)
    np.testing.assert_array_equal(padded.x_ref_r[:n], task.x_ref_r)
    np.testing.assert_array_equal(padded.x_ref_r[n:], np.repeat(task.x_ref_r[-1:], 50, axis=0))
    assert np.all(padded.xd_ref_r[n:] == 0) and np.all(padded.xdd_ref_r[n:] == 0)
    assert padded.obstacle is task.obstacle and padded.motion_end == task.motion_end
    assert pad_task(task, n) is task
    with pytest.raises(ValueError, match="shorter"):
        pad_task(task, n - 1)


@pytest.mark.parametrize("ramp", [0.3, 0.4, 0.5])
def test_smooth_trapezoid_profile(ramp):
    tau = np.linspace(0.0, 1.0, 20001)
    s, sd, sdd = smooth_trapezoid(tau, ramp)
    assert s[0] == 0.0 and s[-1] == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.diff(s) >= 0)
    np.testing.assert_allclose(sd.max(), 1.0 / (1.0 - ramp), rtol=1e-6)
    np.testing.assert_allclose(np.gradient(s, tau), sd, atol=1e-5)
    np.testing.assert_allclose(np.gradient(sd, tau), sdd, atol=2e-3 / ramp)
    assert sd[0] == 0 and sd[-1] == 0 and sdd[0] == 0 and abs(sdd[-1]) < 1e-12
    with pytest.raises(ValueError, match="ramp"):
        smooth_trapezoid(tau, 0.6)


def test_minimum_jerk_end_conditions():
    s, sd, sdd = minimum_jerk(np.array([-1.0, 0.0, 0.5, 1.0, 2.0]))
    np.testing.assert_allclose(s, [0, 0, 0.5, 1, 1])
    np.testing.assert_allclose(sd, [0, 0, 1.875, 0, 0])
    np.testing.assert_allclose(sdd, [0, 0, 0, 0, 0], atol=1e-12)


@pytest.mark.parametrize("name", ["linear", "curved", "sine"])
def test_round_trip_goes_there_waits_and_comes_back(name):
    for seed in range(4):
        one_way = _task(name, seed, obstacle=False)
        trip = _task(name, seed, round_trip=True)
        assert one_way.holds == ()
        ((stop, go),) = trip.holds
        assert ROUND_TRIP_HOLD[0] - 1e-9 <= go - stop <= ROUND_TRIP_HOLD[1] + 1e-9
        assert trip.start_pause == one_way.start_pause
        x, t = trip.x_ref_r, trip.t
        # out along the one-way path stretched about its start, back to the start
        far = one_way.x_ref_r[-1] - one_way.x_ref_r[0]
        i_stop = int(np.searchsorted(t, stop))
        ratio = np.linalg.norm(x[i_stop] - x[0]) / np.linalg.norm(far)
        assert ROUND_TRIP_STRETCH[0] - 1e-3 <= ratio <= ROUND_TRIP_STRETCH[1] + 1e-3
        np.testing.assert_allclose(x[-1], x[0], atol=1e-9)
        waiting = (t > stop + 1e-6) & (t < go - 1e-6)
        assert np.all(np.linalg.norm(trip.xd_ref_r[waiting], axis=1) < 1e-12)
        # the two legs run at the mean speed of the range, with 3 s to 12 s each
        leg = stop - trip.start_pause
        assert 3.0 - 1e-9 <= leg <= 12.0 + 1e-9
        assert trip.motion_end - go == pytest.approx(leg)
        mean_speed = np.linalg.norm(np.diff(x[t <= stop], axis=0), axis=1).sum() / leg
        assert ROUND_TRIP_SPEED[0] * 0.99 <= mean_speed or leg == pytest.approx(12.0)
        assert mean_speed <= ROUND_TRIP_SPEED[1] * 1.01 or leg == pytest.approx(3.0)
        # the obstacle is passed while the reference moves, not during the wait
        obs = trip.obstacle
        assert obs is not None and not stop < obs.t_pass < go
        assert np.linalg.norm(trip.xd_ref_r[int(round(obs.t_pass / trip.dt))]) > 0.0
    # the derivatives still match the positions
    task = _task(name, 9, round_trip=True)
    v_num = np.gradient(task.x_ref_r, task.t, axis=0)
    assert np.abs(v_num - task.xd_ref_r).max() < 0.01 * np.abs(task.xd_ref_r).max()


def test_holds_are_checked():
    task = _task("linear", 0)
    with pytest.raises(ValueError, match="holds"):
        TaskInstance(
            name="linear",
            t=task.t,
            x_ref_r=task.x_ref_r,
            xd_ref_r=task.xd_ref_r,
            xdd_ref_r=task.xdd_ref_r,
            obstacle=None,
            start_pause=task.start_pause,
            motion_end=task.motion_end,
            holds=((task.motion_end - 1.0, task.motion_end + 5.0),),
        )


def _recording(trajectory: str = "unknown", n: int = 900) -> Episode:
    """A recorded-looking trial: jittered sample times, the person 0.1 m off a moving reference."""
    rng = np.random.default_rng(0)
    t = 5.0 + np.cumsum(rng.uniform(0.007, 0.009, n))
    s = np.clip((t - t[0] - 1.0) / 5.0, 0.0, 1.0)  # moves from 1 s to 6 s
    ref = np.stack([-0.1 + 0.5 * s, np.full(n, -0.6)], axis=1)
    x = ref + np.stack([np.zeros(n), 0.1 * np.sin(np.pi * s)], axis=1)
    nan = np.full_like(x, np.nan)
    meta = EpisodeMeta("p/trial_1", subject="p", trajectory=trajectory, source="csv")
    return Episode(t, x, np.gradient(x, t, axis=0), 0 * x, nan, ref, nan, meta)


def test_task_from_episode_runs_the_recorded_reference_with_the_recorded_path_as_intent():
    ep = _recording()
    task = task_from_episode(ep, lead_s=0.1, smooth_s=0.0)
    assert task.name == RECORDED and task.obstacle is None and task.x_path is not None
    assert task.dt == pytest.approx(0.008) and task.t[-1] <= ep.t[-1] - ep.t[0]
    t_rec = ep.t - ep.t[0]
    # resampled onto the 8 ms grid from the trial's start; the path runs lead_s ahead
    np.testing.assert_allclose(task.x_ref_r[:, 0], np.interp(task.t, t_rec, ep.x_ref_r[:, 0]))
    i = np.searchsorted(task.t, 3.0)
    np.testing.assert_allclose(
        task.x_path[i], [np.interp(task.t[i] + 0.1, t_rec, ep.x[:, j]) for j in range(2)], atol=1e-4
    )
    np.testing.assert_allclose(task.xd_path, np.gradient(task.x_path, 0.008, axis=0))
    # it moves from when the reference (or the person) starts to when both have stopped
    assert 0.8 < task.start_pause < 1.1 and 5.8 < task.motion_end < 6.1
    assert task_from_episode(_recording("sine")).name == "sine"
    # smoothing keeps the path's shape, and the padded task holds the path too
    smooth = task_from_episode(ep, smooth_s=0.04)
    assert np.abs(smooth.x_path - task_from_episode(ep, smooth_s=0.0).x_path).max() < 2e-3
    padded = pad_task(smooth, len(smooth) + 10)
    assert padded.x_path is not None and padded.xd_path is not None
    np.testing.assert_array_equal(padded.x_path[-10:], np.repeat(smooth.x_path[-1:], 10, 0))
    np.testing.assert_array_equal(padded.xd_path[-10:], 0.0)


def test_task_from_episode_refuses_bad_input_naming_it():
    ep = _recording()
    with pytest.raises(ValueError, match="lead_s"):
        task_from_episode(ep, lead_s=-0.1)
    with pytest.raises(ValueError, match="smooth_s"):
        task_from_episode(ep, smooth_s=float("nan"))
    x = ep.x.copy()
    x[10, 1] = np.nan
    bad = Episode(ep.t, x, ep.xd, ep.u_h, ep.u_r, ep.x_ref_r, ep.x_ref_h, ep.meta)
    with pytest.raises(EpisodeError, match=r"p/trial_1.*'x'"):
        task_from_episode(bad)
    still = np.zeros_like(ep.x)
    rest = Episode(ep.t, still, still, still, ep.u_r, still, ep.x_ref_h, ep.meta)
    with pytest.raises(ValueError, match=r"p/trial_1.*moves"):
        task_from_episode(rest)
    task = task_from_episode(ep)
    with pytest.raises(ValueError, match="x_path and xd_path"):
        TaskInstance(**{**vars(task), "xd_path": None})
    with pytest.raises(ValueError, match="x_path"):
        TaskInstance(**{**vars(task), "x_path": task.x_path[:-1]})
    with pytest.raises(ValueError, match="unknown trajectory"):
        make_task(RECORDED, np.random.default_rng(0))
