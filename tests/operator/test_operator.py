import dataclasses
import time

import numpy as np
import pytest

from phri_intent.operator import (
    DETOUR_STYLES,
    OBJECTS,
    SUBJECTS,
    CarriedObject,
    OperatorBatch,
    SubjectProfile,
    get_object,
    get_subject,
    required_duration,
)
from phri_intent.tasks import TaskInstance, make_task, pad_task


def _ideal(**changes) -> SubjectProfile:
    """A noiseless, lag-free, perfectly timed person (for exact checks)."""
    base = dict(
        name="ideal",
        description="test person",
        K_h=500.0,
        C_h=30.0,
        reaction_delay=0.4,
        speed_factor=1.0,
        start_lag=0.0,
        grasp_delay=0.0,
        timing_jitter=0.0,
        detour_margin=0.03,
        detour_style="smooth",
        path_wander=0.0,
        motor_noise=0.0,
        motor_noise_hz=2.0,
        sensor_noise=0.0,
        activation_tau=0.0,
        max_force=500.0,
        variability=0.0,
    )
    base.update(changes)
    return SubjectProfile(**base)


def _tasks(name: str, seeds, T: int | None = None) -> list[TaskInstance]:
    ts = [make_task(name, np.random.default_rng(s)) for s in seeds]
    n = T or max(len(t) for t in ts)
    return [pad_task(t, n) for t in ts]


def _batch(subjects, tasks, seeds, obj=None) -> OperatorBatch:
    return OperatorBatch.create(subjects, tasks, [np.random.default_rng(s) for s in seeds], obj)


def _run(ops: OperatorBatch, x, xd, xdd) -> np.ndarray:
    """Forces over all steps for given (T, B, dof) state sequences."""
    return np.stack([ops.force(i, x[i], xd[i], xdd[i]) for i in range(x.shape[0])])


# --- registries --------------------------------------------------------------------------


def test_registries_build_and_name_errors_list_the_names():
    assert "base" in SUBJECTS and len(SUBJECTS) >= 6
    assert len({(s.K_h, s.speed_factor, s.detour_margin) for s in SUBJECTS.values()}) == len(
        SUBJECTS
    )
    tasks = _tasks("linear", [0, 1])
    for name, s in SUBJECTS.items():
        assert get_subject(name) is s and s.name == name
        ops = _batch([s, s], tasks, [1, 2])
        f = ops.force(0, tasks[0].x_ref_r[:1].repeat(2, 0), np.zeros((2, 2)), np.zeros((2, 2)))
        assert f.shape == (2, 2) and np.all(np.isfinite(f))
    for name, o in OBJECTS.items():
        assert get_object(name) is o
        ops = _batch([SUBJECTS["base"]] * 2, tasks, [1, 2], o)
        assert ops.obj is o
    panel = get_object("panel")
    assert panel.size == (1.06, 0.82) and panel.mass > 0
    with pytest.raises(ValueError, match=r"unknown subject 'nobody'.*base"):
        get_subject("nobody")
    with pytest.raises(ValueError, match=r"unknown object 'table'.*panel"):
        get_object("table")


# --- TOML --------------------------------------------------------------------------------


def test_toml_round_trip(tmp_path):
    for s in SUBJECTS.values():
        path = tmp_path / f"{s.name}.toml"
        s.save(path)
        assert SubjectProfile.from_toml(path) == s
    odd = _ideal(name="o'dd", description='quote " and back\\slash')
    odd.save(tmp_path / "odd.toml")
    assert SubjectProfile.from_toml(tmp_path / "odd.toml") == odd


def _write(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def test_toml_missing_unknown_and_bad_values(tmp_path):
    good = _ideal().to_toml()
    missing = "\n".join(line for line in good.splitlines() if not line.startswith("C_h "))
    with pytest.raises(ValueError, match=r"s\.toml.*missing key\(s\) C_h; required keys: name, "):
        SubjectProfile.from_toml(_write(tmp_path, missing))
    with pytest.raises(ValueError, match=r"unknown key\(s\) stiffness; allowed keys: name, "):
        SubjectProfile.from_toml(_write(tmp_path, good + "stiffness = 3.0\n"))
    bad = good.replace("K_h = 500.0", "K_h = -5.0")
    with pytest.raises(ValueError, match=r"s\.toml.*K_h must be in \[1, 10000\] N/m, got -5\.0"):
        SubjectProfile.from_toml(_write(tmp_path, bad))
    bad = good.replace('detour_style = "smooth"', 'detour_style = "zigzag"')
    with pytest.raises(
        ValueError, match=r"detour_style must be one of smooth, sharp, wide, got 'zigzag'"
    ):
        SubjectProfile.from_toml(_write(tmp_path, bad))
    bad = good.replace("speed_factor = 1.0", 'speed_factor = "fast"')
    with pytest.raises(ValueError, match=r"speed_factor must be a number, got 'fast'"):
        SubjectProfile.from_toml(_write(tmp_path, bad))
    with pytest.raises(ValueError, match="not valid TOML"):
        SubjectProfile.from_toml(_write(tmp_path, "K_h = = 3"))
    with pytest.raises(ValueError, match="cannot read"):
        SubjectProfile.from_toml(tmp_path / "absent.toml")


def test_profile_and_object_validation():
    with pytest.raises(ValueError, match="reaction_delay must be in"):
        _ideal(reaction_delay=float("nan"))
    with pytest.raises(ValueError, match="must be a number, got True"):
        _ideal(variability=True)
    with pytest.raises(ValueError, match="mass must be in"):
        CarriedObject(
            "x", mass=-1.0, size=(1, 1), grasp_offset=0.5, transmission_tau=0.1, stiffness_scale=1.0
        )
    with pytest.raises(ValueError, match="size must be"):
        CarriedObject(
            "x",
            mass=1.0,
            size=(1, 1, 1),
            grasp_offset=0.5,
            transmission_tau=0.1,
            stiffness_scale=1.0,
        )


# --- OperatorBatch.create ----------------------------------------------------------------


def test_create_checks_its_inputs():
    a, b = (make_task("linear", np.random.default_rng(s)) for s in (0, 1))
    assert len(a) != len(b)
    with pytest.raises(ValueError, match="equal length T.*pad_task"):
        _batch([SUBJECTS["base"]] * 2, [a, b], [0, 1])
    with pytest.raises(ValueError, match="one task and one rng per subject"):
        _batch([SUBJECTS["base"]] * 2, [a], [0, 1])
    with pytest.raises(ValueError, match="at least one episode"):
        OperatorBatch.create([], [], [])


def test_same_rng_same_arrays_and_episodes_independent_of_the_batch():
    s = SUBJECTS["base"]
    tasks = _tasks("sine", [3, 4, 5])
    a = _batch([s] * 3, tasks, [10, 11, 12])
    b = _batch([s] * 3, tasks, [10, 11, 12])
    np.testing.assert_array_equal(a.x_ref_h, b.x_ref_h)
    np.testing.assert_array_equal(a.xd_ref_h, b.xd_ref_h)
    T = len(tasks[0])
    rng = np.random.default_rng(0)
    x = tasks[0].x_ref_r[:, None, :] + 0.01 * rng.standard_normal((T, 3, 2))
    xd = 0.01 * rng.standard_normal((T, 3, 2))
    fa, fb = _run(a, x, xd, xd), _run(b, x, xd, xd)
    np.testing.assert_array_equal(fa, fb)
    # episode 1 alone, with its own rng, is the same person
    alone = _batch([s], [tasks[1]], [11])
    np.testing.assert_array_equal(alone.x_ref_h[0], a.x_ref_h[1])
    np.testing.assert_array_equal(_run(alone, x[:, 1:2], xd[:, 1:2], xd[:, 1:2])[:, 0], fa[:, 1])
    # other seeds: another person
    c = _batch([s] * 3, tasks, [20, 21, 22])
    assert not np.array_equal(c.x_ref_h, a.x_ref_h)
    assert not np.array_equal(c.K_h, a.K_h)


def test_episode_does_not_depend_on_padding():
    s = SUBJECTS["base"]
    task = make_task("sine", np.random.default_rng(9))
    n = len(task)
    short = _batch([s], [task], [4])
    long = _batch([s], [pad_task(task, n + 700)], [4])
    np.testing.assert_array_equal(short.x_ref_h[0], long.x_ref_h[0, :n])
    np.testing.assert_array_equal(short.xd_ref_h[0], long.xd_ref_h[0, :n])
    x = np.repeat(task.x_ref_r[:, None, :], 1, axis=1) + 0.003
    xd = np.repeat(task.xd_ref_r[:, None, :], 1, axis=1)
    np.testing.assert_array_equal(
        _run(short, x, xd, xd), np.stack([long.force(i, x[i], xd[i], xd[i]) for i in range(n)])
    )


def test_intermittent_person_moves_in_bursts_at_the_same_mean_pace():
    tasks = _tasks("curved", [0, 1, 2, 3])
    smooth = _batch([SUBJECTS["base"]] * 4, tasks, [5, 6, 7, 8])
    jerky_profile = dataclasses.replace(SUBJECTS["base"], intermittency=0.9, burst_s=0.5)
    jerky = _batch([jerky_profile] * 4, tasks, [5, 6, 7, 8])
    # intermittency 0 (the default) changes nothing; a profile may leave both keys out
    assert SUBJECTS["base"].intermittency == 0.0
    text = "\n".join(
        line
        for line in SUBJECTS["base"].to_toml().splitlines()
        if not line.startswith(("intermittency", "burst_s"))
    )
    assert SubjectProfile.from_dict(__import__("tomllib").loads(text)) == SUBJECTS["base"]
    speed_s = np.linalg.norm(smooth.xd_ref_h, axis=2)
    speed_j = np.linalg.norm(jerky.xd_ref_h, axis=2)
    # same path at about the same mean pace ...
    assert np.mean(speed_j) == pytest.approx(np.mean(speed_s), rel=0.15)
    # ... but in bursts: the speed dips near zero between them and peaks higher
    moving = speed_s > 0.02
    assert np.quantile(speed_j[moving], 0.1) < 0.5 * np.quantile(speed_s[moving], 0.1)
    assert np.quantile(speed_j[moving], 0.95) > 1.5 * np.quantile(speed_s[moving], 0.95)
    num = np.gradient(jerky.x_ref_h, 0.008, axis=1)
    assert np.abs(num - jerky.xd_ref_h)[:, 1:-1].max() < 0.02  # velocity still consistent
    # like every other draw, the bursts of the first samples do not depend on the padding
    task = _tasks("curved", [0])[0]
    short = _batch([jerky_profile], [task], [5])
    padded = _batch([jerky_profile], [pad_task(task, len(task) + 900)], [5])
    np.testing.assert_array_equal(short.x_ref_h[0], padded.x_ref_h[0, : len(task)])
    np.testing.assert_array_equal(short.xd_ref_h[0], padded.xd_ref_h[0, : len(task)])
    with pytest.raises(ValueError, match=r"intermittency must be in \[0, 1\]"):
        dataclasses.replace(SUBJECTS["base"], intermittency=1.5)


def test_velocity_of_the_intention_matches_its_positions():
    for name in ("base", "hasty", "laggard"):
        tasks = _tasks("curved", [0, 1])
        ops = _batch([SUBJECTS[name]] * 2, tasks, [5, 6])
        num = np.gradient(ops.x_ref_h, 0.008, axis=1)
        err = np.abs(num - ops.xd_ref_h)[:, 1:-1]
        assert err.max() < 0.01, name  # m/s, against peaks of ~0.1 m/s


# --- the intention: follows the path, detours after the obstacle and the delay ---------


def test_detour_starts_after_appearance_plus_delay_and_returns():
    s = _ideal()
    tasks = _tasks("linear", range(6))
    ops = _batch([s] * 6, tasks, range(6))
    for b, task in enumerate(tasks):
        obs = task.obstacle
        y0 = task.x_ref_r[0, 1]
        lateral = ops.x_ref_h[b, :, 1] - y0
        seen = obs.t_appear + s.reaction_delay
        start, end = ops.detour_start[b], ops.detour_end[b]
        assert start >= seen - 1e-9
        before = task.t < start
        after = task.t > end
        # perfectly timed person: the intention IS the nominal path before the detour
        np.testing.assert_allclose(ops.x_ref_h[b, before], task.x_ref_r[before], atol=1e-12)
        assert np.abs(lateral[after]).max() < 1e-9  # back on the path
        amp = np.abs(lateral).max()
        expect = abs(
            obs.offset
            + np.sign(ops.detour[b, 1] * obs.normal[1]) * (obs.half_size + s.detour_margin)
        )
        assert amp == pytest.approx(expect, rel=1e-6)
        # away from an off-centre obstacle; either side (at random) of a centred one
        assert (
            obs.half_size + s.detour_margin - 0.0101
            <= amp
            <= obs.half_size + s.detour_margin + 0.0031
        )
        # the person passes the obstacle on the far side of it, at least margin clear
        i = int(np.argmin(np.abs(task.t - obs.t_pass)))
        clearance = np.linalg.norm(ops.x_ref_h[b, i] - obs.center)
        assert clearance >= obs.half_size + s.detour_margin - 1e-6
        assert end - start > 2.0  # ramps in and out of ~1.6 s each


def test_late_sight_gives_a_sharper_detour_and_slow_reaction_delays_it():
    tasks = _tasks("linear", [2])
    quick = _batch([_ideal(reaction_delay=0.1)], tasks, [0])
    slow = _batch([_ideal(reaction_delay=1.0)], tasks, [0])
    obs = tasks[0].obstacle
    assert slow.detour_start[0] >= obs.t_appear + 1.0 - 1e-9
    assert slow.detour_start[0] >= quick.detour_start[0]
    vq = np.abs(quick.xd_ref_h[0, :, 1]).max()
    vs = np.abs(slow.xd_ref_h[0, :, 1]).max()
    assert vs >= vq


@pytest.mark.parametrize("speed", [0.7, 1.3])
def test_own_timing_stays_on_the_path_before_the_obstacle(speed):
    s = _ideal(speed_factor=speed, start_lag=0.3, timing_jitter=0.1)
    tasks = _tasks("sine", [4])
    ops = _batch([s], tasks, [1])
    task = tasks[0]
    before = task.t < ops.detour_start[0]
    pts = ops.x_ref_h[0, before]
    # every point lies on the drawn path (dense polyline of the reference)
    dist = np.linalg.norm(pts[:, None, :] - task.x_ref_r[None, ::2, :], axis=2).min(axis=1)
    assert dist.max() < 1e-3
    # but not at the nominal time: ahead (speed > 1) or behind
    i = int(np.searchsorted(task.t, 0.5 * (task.start_pause + ops.detour_start[0])))
    prog_h = ops.x_ref_h[0, i, 0] - task.x_ref_r[0, 0]
    prog_r = task.x_ref_r[i, 0] - task.x_ref_r[0, 0]
    assert (prog_h > prog_r) == (speed > 1)


def test_detour_styles_and_margins_differ_between_subjects():
    tasks = _tasks("linear", [1])
    widths = {}
    for style in DETOUR_STYLES:
        ops = _batch([_ideal(detour_style=style)], tasks, [0])
        widths[style] = ops.detour_end[0] - ops.detour_start[0]
    assert widths["sharp"] < widths["smooth"] < widths["wide"]
    small = _batch([_ideal(detour_margin=0.01)], tasks, [0])
    big = _batch([_ideal(detour_margin=0.1)], tasks, [0])
    assert np.linalg.norm(big.detour[0]) - np.linalg.norm(small.detour[0]) == pytest.approx(0.09)


def test_no_obstacle_no_detour():
    task = make_task("curved", np.random.default_rng(0), obstacle=False)
    ops = _batch([_ideal()], [task], [0])
    np.testing.assert_allclose(ops.x_ref_h[0], task.x_ref_r, atol=1e-12)
    assert np.isnan(ops.detour_start[0]) and np.all(ops.detour[0] == 0)


# --- the force ----------------------------------------------------------------------------


def test_force_is_eq12_with_the_physical_sign():
    s = _ideal()
    tasks = _tasks("sine", [0, 1])
    ops = _batch([s, s], tasks, [0, 1])
    T = len(tasks[0])
    rng = np.random.default_rng(3)
    x = ops.x_ref_h.transpose(1, 0, 2) + 0.02 * rng.standard_normal((T, 2, 2))
    xd = ops.xd_ref_h.transpose(1, 0, 2) + 0.05 * rng.standard_normal((T, 2, 2))
    f = _run(ops, x, xd, np.zeros_like(x))
    expect = s.K_h * (ops.x_ref_h.transpose(1, 0, 2) - x) + s.C_h * (
        ops.xd_ref_h.transpose(1, 0, 2) - xd
    )
    # through the smooth saturation, |u| -> |u| / sqrt(1 + (|u| / max_force)^2)
    mag = np.linalg.norm(expect, axis=2, keepdims=True)
    expect = expect / np.sqrt(1.0 + (mag / s.max_force) ** 2)
    held = tasks[0].t >= ops.grasp_time[:, None]  # (B, T): in contact (from the reference's start)
    assert 0 < held.mean() < 1
    np.testing.assert_allclose(f[held.T], expect[held.T], rtol=1e-9, atol=1e-9)
    assert np.all(f[~held.T] == 0.0)
    # a tip behind the intention is pulled towards it
    behind = (x[..., 0] < ops.x_ref_h.transpose(1, 0, 2)[..., 0] - 0.05) & held.T
    assert behind.sum() > 10 and np.all(f[behind][:, 0] > 0)


def test_force_zero_before_grasp_then_lagged_and_saturated():
    s = _ideal(grasp_delay=0.5, activation_tau=0.05, max_force=20.0)
    task = make_task("linear", np.random.default_rng(0), obstacle=False)
    ops = _batch([s], [task], [0])
    T = len(task)
    x = ops.x_ref_h.transpose(1, 0, 2) - np.array([0.01, 0.0])  # 1 cm behind the intention
    f = _run(ops, x, ops.xd_ref_h.transpose(1, 0, 2), np.zeros_like(x))[:, 0, 0]
    grasp = task.start_pause + 0.5
    assert np.all(f[task.t < grasp - 1e-9] == 0.0)
    k0 = int(np.argmax(task.t >= grasp - 1e-9))
    a = np.exp(-0.008 / 0.05)
    target = 5.0 / np.sqrt(1.0 + (5.0 / 20.0) ** 2)  # |u| = 5 N through the saturation at 20 N
    assert f[k0] == pytest.approx((1 - a) * target, rel=1e-6)  # first-order lag
    assert f[k0 + 1] == pytest.approx((1 - a * a) * target, rel=1e-6)
    # a huge error saturates near max_force
    ops2 = _batch([s], [task], [0])
    far = np.repeat(task.x_ref_r[:1, None, :], T, axis=0) - np.array([1.0, 0.0])
    f2 = _run(ops2, far, np.zeros_like(far), np.zeros_like(far))
    assert np.abs(f2).max() <= 20.0 and np.abs(f2[-1]).max() > 19.5


def test_motor_noise_is_coloured_and_sensor_noise_white():
    task = make_task("linear", np.random.default_rng(0), obstacle=False)

    def noise(**kw):
        s = _ideal(**kw)
        ops = _batch([s], [task], [7])
        x = ops.x_ref_h.transpose(1, 0, 2)  # on the intention: only noise remains
        xd = ops.xd_ref_h.transpose(1, 0, 2)
        return _run(ops, x, xd, np.zeros_like(x))[:, 0, 0]

    m = noise(motor_noise=2.0)
    w = noise(sensor_noise=0.5)
    r1 = lambda a: np.corrcoef(a[:-1], a[1:])[0, 1]  # noqa: E731
    assert r1(m) > 0.8 and abs(r1(w)) < 0.1
    assert m.std() == pytest.approx(2.0, rel=0.35)
    assert w.std() == pytest.approx(0.5, rel=0.1)


def test_panel_adds_lag_and_inertial_force():
    s = _ideal()
    panel = get_object("panel")
    task = make_task("linear", np.random.default_rng(0), obstacle=False)
    free = _batch([s], [task], [0])
    held = _batch([s], [task], [0], panel)
    assert held.K_h[0] == pytest.approx(s.K_h * panel.stiffness_scale)
    # at the intention with an acceleration: the sensor reads -m xdd
    x = free.x_ref_h.transpose(1, 0, 2)
    xd = free.xd_ref_h.transpose(1, 0, 2)
    xdd = np.full_like(x, 0.2)
    f_held = _run(held, x, xd, xdd)
    np.testing.assert_allclose(f_held, -panel.mass * 0.2)
    # a step in the position error (at the grasp) reaches the sensor later through the panel
    behind = x - np.array([0.02, 0.0])
    f_free = _run(_batch([s], [task], [0]), behind, xd, np.zeros_like(x))[:, 0, 0]
    f_obj = _run(_batch([s], [task], [0], panel), behind, xd, np.zeros_like(x))[:, 0, 0]
    k0 = int(np.argmax(task.t >= free.grasp_time[0] - 1e-9))
    assert k0 > 0 and f_obj[k0 - 1] == 0.0
    assert f_free[k0] == pytest.approx(s.K_h * 0.02, rel=1e-3)
    full = s.K_h * panel.stiffness_scale * 0.02
    assert f_obj[k0] < 0.1 * full  # lagged
    n_tau = int(round(panel.transmission_tau / 0.008))
    assert f_obj[k0 + n_tau] == pytest.approx((1 - np.exp(-1)) * full, rel=0.07)
    assert f_obj[k0 + 10 * n_tau] == pytest.approx(full, rel=2e-3)


def test_force_must_be_called_in_order_with_the_right_shapes():
    tasks = _tasks("linear", [0, 1])
    ops = _batch([SUBJECTS["base"]] * 2, tasks, [0, 1])
    z = np.zeros((2, 2))
    ops.force(0, z, z, z)
    with pytest.raises(ValueError, match="expected step 1.*got 3"):
        ops.force(3, z, z, z)
    ops.force(1, z, z, z)
    ops.force(0, z, z, z)  # start over
    with pytest.raises(ValueError, match=r"shape \(B, dof\) = \(2, 2\)"):
        ops.force(1, np.zeros((3, 2)), z, z)
    with pytest.raises(ValueError, match="outside the episodes"):
        ops.force(len(tasks[0]), z, z, z)


def test_subjects_differ_in_timing_and_lagging_ones_need_longer():
    task = make_task("linear", np.random.default_rng(0))
    lag = get_subject("laggard")
    assert required_duration(lag, task) > task.duration + 3.0
    assert required_duration(get_subject("hasty"), task) == task.duration
    T = int(np.ceil(required_duration(lag, task) / task.dt)) + 1
    ops = _batch([lag, get_subject("hasty")], [pad_task(task, T)] * 2, [0, 1])
    mid = int(np.searchsorted(pad_task(task, T).t, task.start_pause + 5.0))
    assert ops.x_ref_h[0, mid, 0] < ops.x_ref_h[1, mid, 0]  # the laggard is behind


def test_extra_axes_are_held():
    task = make_task("sine", np.random.default_rng(0), dof=6)
    ops = _batch([SUBJECTS["base"]], [task], [0])
    np.testing.assert_array_equal(ops.x_ref_h[0, :, 2:], task.x_ref_r[:, 2:])
    f = ops.force(0, task.x_ref_r[:1], np.zeros((1, 6)), np.zeros((1, 6)))
    assert f.shape == (1, 6)


def test_force_is_cheap_for_60_episodes():
    s = SUBJECTS["base"]
    tasks = _tasks("linear", range(60))
    ops = _batch([s] * 60, tasks, range(60), get_object("panel"))
    x = np.zeros((60, 2))
    n = 500
    t0 = time.perf_counter()
    for i in range(n):
        ops.force(i, x, x, x)
    per_step = (time.perf_counter() - t0) / n
    # 1000x real time for 60 episodes leaves 480 us per 8 ms step for the whole loop
    assert per_step < 150e-6, f"force() takes {per_step * 1e6:.0f} us per step"


def test_profile_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        SUBJECTS["base"].K_h = 3.0  # type: ignore[misc]


# --- calibration against the real recordings ---------------------------------------------


@pytest.mark.slow
def test_base_subject_stays_calibrated_to_davide(real_data_dir):
    from phri_intent.data.io import load_episodes
    from phri_intent.experiment.protocols import calibration as cal

    davide = [e for e in load_episodes(real_data_dir) if e.meta.subject == "davide"]
    fit = cal.admittance_fit(davide)
    assert fit["r2"] > 0.95 and 250 < fit["k_p"] < 370  # the robot that recorded them
    sim, _ = cal.replay_fitted_robot([("linear", "base", 2), ("sine", "base", 3)], fit, 0)
    real_d = cal.distribution(davide, motion_only=True)
    sim_d = cal.distribution(sim, motion_only=True)
    for q, p in [
        ("force", "p50"),
        ("force", "p95"),
        ("speed", "p50"),
        ("speed", "p95"),
        ("deviation", "p95"),
    ]:
        ratio = sim_d[q][p] / real_d[q][p]
        assert 0.6 < ratio < 1.6, (q, p, ratio)
    ratio = sim_d["max_deviation"]["p50"] / real_d["max_deviation"]["p50"]
    assert 0.6 < ratio < 1.6


def test_round_trip_person_waits_for_the_reference_at_the_far_end_or_turns_back_late():
    """Ahead of the reference, a person waits at the far end until it sets off back; a
    laggard arriving after it left turns back after a short dwell (adriano's return)."""
    task = make_task("linear", np.random.default_rng(2), round_trip=True, obstacle=False)
    ((stop, go),) = task.holds
    leg = stop - task.start_pause
    # slow enough to reach the far end only after the reference has left it
    slow, fast = _ideal(speed_factor=0.8 * leg / (go - task.start_pause)), _ideal(speed_factor=1.3)
    T = int(np.ceil(max(required_duration(p, task) for p in (slow, fast)) / task.dt)) + 1
    padded = pad_task(task, T)
    ops = _batch([slow, fast], [padded] * 2, [0, 1])
    t, far = padded.t, task.x_ref_r[int(np.searchsorted(task.t, stop)), 0]
    x_h = ops.x_ref_h[:, :, 0]
    # the fast person is at the far end before the reference stops and leaves after it goes
    at_far = np.abs(x_h[1] - far) < 1e-6
    assert t[at_far][0] < stop and go <= t[at_far][-1] <= go + 0.6 + 1e-9
    # the slow one arrives after the reference has left, dwells at most 1.5 s, comes back
    at_far = np.abs(x_h[0] - far) < 1e-6
    assert t[at_far][0] > go and t[at_far][-1] - t[at_far][0] <= 1.5 + 1e-9
    # both end where they started, in the padded time
    np.testing.assert_allclose(x_h[:, -1], task.x_ref_r[0, 0], atol=1e-6)
    num = np.gradient(ops.x_ref_h, padded.dt, axis=1)
    assert np.abs(num - ops.xd_ref_h)[:, 1:-1].max() < 0.02


def test_follow_recording_keeps_the_arm_and_takes_the_recordings_clock():
    from phri_intent.operator import follow_recording

    s = dataclasses.replace(get_subject("laggard"), intermittency=0.8, burst_s=0.5)
    f = follow_recording(s)
    assert (f.speed_factor, f.start_lag, f.intermittency) == (1.0, 0.0, 0.0)
    assert f.grasp_delay <= 0.1
    assert (f.K_h, f.C_h, f.timing_jitter, f.motor_noise) == (
        s.K_h,
        s.C_h,
        s.timing_jitter,
        s.motor_noise,
    )
