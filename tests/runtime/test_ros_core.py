"""The ROS-free node core: conversion, scheduling, watchdog and bad input (no ROS needed)."""

from __future__ import annotations

from types import SimpleNamespace as NS

import numpy as np
import pytest

from phri_intent.data.wrench import WrenchConfig
from phri_intent.predict.checkpoint import save_checkpoint
from phri_intent.runtime.online import OnlinePredictor
from phri_intent.runtime.ros_config import NodeConfig
from phri_intent.runtime.ros_core import NodeCore, build_core
from phri_intent.runtime.ros_messages import rpy_to_quaternion, stamp_seconds
from phri_intent.runtime.ros_output import output_poses

T0 = 1_668_680_000


def _stamp(i: int, dt: float = 0.008) -> tuple[int, int]:
    ns = round(i * dt * 1e9)
    return T0 + ns // 1_000_000_000, ns % 1_000_000_000


def _header(stamp: tuple[int, int], frame: str = "") -> NS:
    return NS(stamp=NS(secs=stamp[0], nsecs=stamp[1]), frame_id=frame)


def _pose(stamp: tuple[int, int], p: np.ndarray, frame: str = "") -> NS:
    return NS(
        header=_header(stamp, frame),
        pose=NS(position=NS(x=p[0], y=p[1], z=0.07), orientation=NS(x=1.0, y=0.0, z=0.0, w=0.0)),
    )


def _twist(stamp: tuple[int, int], v: np.ndarray) -> NS:
    return NS(header=_header(stamp), twist=NS(linear=NS(x=v[0], y=v[1], z=0.0)))


def _wrench(stamp: tuple[int, int], f: np.ndarray, frame: str = "") -> NS:
    return NS(header=_header(stamp, frame), wrench=NS(force=NS(x=f[0], y=f[1], z=0.0)))


def _messages(ep, i: int, stamp=None) -> dict[str, NS]:
    s = stamp or _stamp(i)
    return {
        "x": _pose(s, ep.x[i]),
        "xd": _twist(s, ep.xd[i]),
        "u_h": _wrench(s, ep.u_h[i]),
        "x_ref_r": _pose(s, ep.x_ref_r[i]),
    }


def _core(predictor, **kw) -> NodeCore:
    cfg = NodeConfig(model="unused.pt", **kw)
    online = OnlinePredictor(predictor, gap_factor=cfg.gap_factor, max_fill=cfg.max_fill)
    return NodeCore(online, cfg)


def test_forecasts_equal_the_online_predictor_in_any_arrival_order(
    small_lstm, make_episode
) -> None:
    ep = make_episode(80)
    core = _core(small_lstm)
    ref = OnlinePredictor(small_lstm, gap_factor=2.5)
    rng = np.random.default_rng(0)
    outs = []
    for i in range(len(ep)):
        msgs = list(_messages(ep, i).items())
        rng.shuffle(msgs)  # type: ignore[arg-type]
        for ch, m in msgs:
            outs += core.on_message(ch, m, now=i * 0.008)
    assert len(outs) == len(ep)  # one forecast per control period
    for i, out in enumerate(outs):
        t = stamp_seconds(*_stamp(i))
        fc = ref.step(t, ep.x[i], ep.xd[i], ep.u_h[i], ep.x_ref_r[i])
        assert out.t == t and out.stamp == _stamp(i)
        np.testing.assert_array_equal(out.horizon, fc.horizon)
        assert out.source == fc.source
    assert outs[-1].source == "model" and core.mode == "model"
    pos, quat = output_poses(outs[-1], 2)
    np.testing.assert_array_equal(pos[:, :2], outs[-1].horizon)
    assert np.all(pos[:, 2] == 0.07) and np.all(quat == [1.0, 0.0, 0.0, 0.0])


def test_other_topics_are_interpolated_at_the_pose_stamp(small_lstm, make_episode) -> None:
    ep = make_episode(40)
    core = _core(small_lstm)
    # The wrench is stamped 4 ms after the pose: interpolated at the pose stamp, as the
    # log readers' align_onto does.
    t_w = [stamp_seconds(*_stamp(i)) + 0.004 for i in range(len(ep))]
    for i in range(len(ep)):
        m = _messages(ep, i)
        w_stamp = _stamp(i)
        m["u_h"] = _wrench((w_stamp[0], w_stamp[1] + 4_000_000), ep.u_h[i])
        for ch, msg in m.items():
            core.on_message(ch, msg, now=i * 0.008)
        if i == 20:
            t = stamp_seconds(*_stamp(20))
            want = [np.interp(t, t_w, ep.u_h[:, j]) for j in range(2)]
            got = core.online.window()[-1, 4:6]
            np.testing.assert_allclose(got, np.float32(want), rtol=1e-6)
    assert core.stats.forecasts == len(ep)


def test_wrong_frame_is_dropped_and_reported(small_lstm, make_episode) -> None:
    ep = make_episode(30)
    core = _core(small_lstm, wrench=WrenchConfig(frame_id="tool0"), sync_timeout_s=0.01)
    events, outs = [], []
    for i in range(len(ep)):
        m = _messages(ep, i)
        m["u_h"] = _wrench(_stamp(i), ep.u_h[i], frame="base_link")
        for ch, msg in m.items():
            outs += core.on_message(ch, msg, now=i * 0.008)
        outs += core.tick(now=i * 0.008 + 0.011)
        events += core.drain_events()
        events += [e for o in outs for e in o.events]
    assert core.stats.wrong_frame == len(ep)
    assert any("'base_link'" in e and "'tool0'" in e for e in events)
    # no wrench ever: the first step cannot be made (no finite sample), none crashes
    assert core.stats.input_errors > 0
    assert any("no message yet on /human_wrench" in e for e in events)


def test_nan_wrench_is_dropped_counted_and_bridged(small_lstm, make_episode) -> None:
    ep = make_episode(60)
    core = _core(small_lstm)
    outs = []
    for i in range(len(ep)):
        m = _messages(ep, i)
        if i == 45:
            m["u_h"] = _wrench(_stamp(i), np.array([np.nan, 1.0]))
        for ch, msg in m.items():
            outs += core.on_message(ch, msg, now=i * 0.008)
        if i == 46:
            window = core.online.window()
    assert len(outs) == len(ep) and core.stats.non_finite == 1
    assert core.status()["non_finite"] == "1"
    assert any("non-finite value" in e for o in outs for e in o.events)
    # the dropped message is bridged by the readers' interpolation of its neighbours
    t = [stamp_seconds(*_stamp(i)) for i in (44, 45, 46)]
    want = [np.interp(t[1], [t[0], t[2]], ep.u_h[[44, 46], j]) for j in range(2)]
    np.testing.assert_array_equal(window[-2, 4:6], np.float32(want))
    assert outs[45].source == "model" and outs[46].source == "model"


def test_watchdog_holds_position_when_the_pose_stops_and_recovers(small_lstm, make_episode) -> None:
    ep = make_episode(60)
    core = _core(small_lstm, stale_after_s=0.05)
    for i in range(40):
        for ch, msg in _messages(ep, i).items():
            core.on_message(ch, msg, now=i * 0.008)
    assert core.tick(now=39 * 0.008 + 0.04) == []  # within the limit
    outs = core.tick(now=39 * 0.008 + 0.06)
    assert len(outs) == 1 and outs[0].source == "watchdog"
    np.testing.assert_array_equal(outs[0].horizon, np.repeat(ep.x[39][None], 25, axis=0))
    assert any("mode model -> watchdog" in e for e in outs[0].events)
    assert "silent for 60 ms" in (outs[0].reason or "")
    back = []
    for i in range(40, 45):
        for ch, msg in _messages(ep, i).items():
            back += core.on_message(ch, msg, now=1.0 + i * 0.008)
    assert back[0].source == "model"
    assert any("mode watchdog -> model" in e for e in back[0].events)


def test_time_jumping_back_resets_history(small_lstm, make_episode) -> None:
    ep = make_episode(60)
    core = _core(small_lstm)
    for i in range(30):
        for ch, msg in _messages(ep, i).items():
            core.on_message(ch, msg, now=i * 0.008)
    outs = []
    for j, i in enumerate(range(30, 60)):
        for ch, msg in _messages(ep, i, stamp=_stamp(j)).items():  # stamps restart at 0
            outs += core.on_message(ch, msg, now=1.0 + j * 0.008)
    assert core.stats.time_jumps == 1
    assert any("time jumped from" in e for o in outs for e in o.events)
    assert len(outs) == 30  # the poses that confirmed the jump are the new episode's first
    assert outs[0].source == "fallback" and "warming up: 1 of" in (outs[0].reason or "")
    assert outs[-1].source == "model"


def _faulty(msg: NS, kind: str, rng: np.random.Generator) -> NS:
    """A copy of ``msg`` with one fault."""
    import copy

    bad = copy.deepcopy(msg)
    if kind == "back":
        bad.header.stamp.secs -= int(rng.integers(1, 100))
    elif kind == "future":
        bad.header.stamp.secs += int(rng.integers(1, 10_000))
    elif kind == "nan":
        inner = bad.pose.position if hasattr(bad, "pose") else None
        if inner is None:
            inner = bad.twist.linear if hasattr(bad, "twist") else bad.wrench.force
        inner.x = float("nan")
    elif kind == "frame":
        bad.header.frame_id = "elsewhere"
    return bad


def test_five_percent_faulty_messages_cost_no_warm_up(small_lstm, make_episode) -> None:
    """Issue 22: one bad stamp used to restart the warm-up (100 % fallback at 5 % faults)."""
    ep = make_episode(600)
    core = _core(small_lstm, input_frame="base", wrench=WrenchConfig(frame_id="base"))
    rng = np.random.default_rng(3)
    kinds = ("back", "future", "nan", "frame")
    injected = dict.fromkeys(kinds, 0)
    outs = []
    for i in range(len(ep)):
        for ch, msg in _messages(ep, i).items():
            msg.header.frame_id = "base"
            if i > 0 and rng.random() < 0.05:
                kind = kinds[int(rng.integers(len(kinds)))]
                injected[kind] += 1
                msg = _faulty(msg, kind, rng)
            outs += core.on_message(ch, msg, now=i * 0.008)
        outs += core.tick(now=i * 0.008 + 0.0079)
    st = core.stats
    assert sum(injected.values()) > 80
    assert st.time_jumps == 0 and core.online.n_samples > 500  # the history never restarted
    assert st.bad_stamp == injected["back"] + injected["future"]
    assert st.non_finite == injected["nan"] and st.wrong_frame == injected["frame"]
    after_warm_up = [o for o in outs if o.t > stamp_seconds(*_stamp(25))]
    model = sum(o.source == "model" for o in after_warm_up)
    assert model / len(after_warm_up) > 0.99
    assert all(np.isfinite(o.horizon).all() for o in outs)
    status = core.status()
    for key in ("bad_stamp", "non_finite", "wrong_frame"):
        assert int(status[key]) == getattr(st, key)


def test_stamp_gate_drops_one_bad_stamp_and_believes_a_run() -> None:
    from phri_intent.runtime.topic_sync import Stamped, StampGate

    gate = StampGate(jump_limit_s=0.2, confirm=3)
    v = np.zeros(2)
    assert gate.check(Stamped(1.0, v, 0.0))[0] == "accept"
    assert gate.check(Stamped(0.5, v, 0.0))[0] == "held"
    verdict, dropped = gate.check(Stamped(1.008, v, 0.0))
    assert verdict == "accept" and [m.t for m in dropped] == [0.5]
    assert gate.check(Stamped(1.008, v, 0.0))[0] == "duplicate"
    assert gate.check(Stamped(9.0, v, 0.0))[0] == "held"  # forward past the limit
    assert gate.check(Stamped(0.1, v, 0.0))[0] == "held"  # a different run: starts over
    assert gate.check(Stamped(0.108, v, 0.0))[0] == "held"
    verdict, run = gate.check(Stamped(0.116, v, 0.0))
    assert verdict == "switch" and [m.t for m in run] == [0.1, 0.108, 0.116]
    assert gate.last_t == 0.116


def _stream(rate_hz: float, t_end: float, phase_s: float) -> tuple[np.ndarray, np.ndarray]:
    """A smooth 2-axis force (N) sampled at its own rate, from ``phase_s``."""
    t = np.arange(phase_s, t_end, 1.0 / rate_hz)
    f = np.stack([3 * np.sin(2 * np.pi * 0.7 * t), 2 * np.cos(2 * np.pi * 1.3 * t) - 1], axis=1)
    return t, f


@pytest.mark.parametrize("rate_hz", [100.0, 125.0, 1000.0])
def test_wrench_at_its_own_rate_is_aligned_as_the_readers_do(
    small_lstm, make_episode, rate_hz: float
) -> None:
    from phri_intent.data.alignment import align_onto

    n = 200
    ep = make_episode(n)
    core = _core(small_lstm)
    t_pose = np.array([stamp_seconds(*_stamp(i)) for i in range(n)])
    rel_w, f = _stream(rate_hz, n * 0.008 + 0.05, phase_s=-0.0031)
    events: list[tuple[float, int, str, NS]] = []
    for i in range(n):
        for ch, msg in _messages(ep, i).items():
            if ch != "u_h":
                events.append((t_pose[i] - T0, 0, ch, msg))
    for tw, fw in zip(rel_w, f, strict=True):
        ns = round(tw * 1e9)
        stamp = (T0 + ns // 1_000_000_000, ns % 1_000_000_000)
        events.append((tw, 1, "u_h", _wrench(stamp, fw)))
    events.sort(key=lambda e: (e[0], e[1]))
    got: list[np.ndarray] = []
    for rel, _, ch, msg in events:
        done = core.on_message(ch, msg, now=rel)
        if done:  # one message may complete several steps: their rows are the last ones
            got.extend(core.online.window()[-len(done) :, 4:6].copy())
    assert len(got) == n and core.stats.forced_steps == 0
    t_w = np.array([stamp_seconds(*_wrench_stamp(tw)) for tw in rel_w])
    want, report = align_onto(t_pose, t_w, f, nominal_dt=0.008)
    np.testing.assert_array_equal(np.array(got), want.astype(np.float32))
    assert report.n_samples == len(rel_w)


def _wrench_stamp(rel: float) -> tuple[int, int]:
    ns = round(rel * 1e9)
    return T0 + ns // 1_000_000_000, ns % 1_000_000_000


def test_a_silent_wrench_topic_gives_the_counted_fallback(small_lstm, make_episode) -> None:
    ep = make_episode(80)
    core = _core(small_lstm, stale_after_s=0.05, sync_timeout_s=0.004)
    outs = []
    for i in range(len(ep)):
        for ch, msg in _messages(ep, i).items():
            if ch == "u_h" and i >= 40:
                continue  # the sensor stops
            outs += core.on_message(ch, msg, now=i * 0.008)
        outs += core.tick(now=i * 0.008 + 0.005)
    assert len(outs) == len(ep)
    late = [o for o in outs[40:] if "late: latest value held" in (o.reason or "")]
    stale = [o for o in outs[40:] if "/human_wrench stale" in (o.reason or "")]
    assert late and stale and len(late) + len(stale) == 40
    assert all(o.source == "fallback" for o in stale)
    assert core.stats.forced_steps == 40 and core.stats.fallback >= len(stale)
    assert all(np.isfinite(o.horizon).all() for o in outs)


def test_poses_faster_than_the_period_are_decimated(small_lstm, make_episode) -> None:
    ep = make_episode(100)
    core = _core(small_lstm, min_period_s=0.007)
    outs = []
    for i in range(100):  # 2 ms driver: 4 poses per 8 ms period
        for ch, msg in _messages(ep, i, stamp=_stamp(i, dt=0.002)).items():
            outs += core.on_message(ch, msg, now=i * 0.002)
    assert len(outs) == 25 and core.stats.decimated == 75


def test_rpy_quaternion_round_trip() -> None:
    from phri_intent.data.mapping import quaternion_to_rpy

    rpy = np.array([0.3, -0.4, 2.0])
    np.testing.assert_allclose(quaternion_to_rpy(rpy_to_quaternion(rpy)[None])[0], rpy, atol=1e-12)


@pytest.mark.parametrize(
    ("params", "name"),
    [
        ({"model": "m.pt", "gap_factor": 0.5}, "gap_factor"),
        ({"model": "m.pt", "backend": "tensorrt"}, "backend"),
        ({"model": "m.pt", "alpha": 2.0}, "alpha"),
        ({"model": "m.pt", "stale_after_s": -1.0}, "stale_after_s"),
        ({"model": "m.pt", "threads": 0}, "threads"),
        ({"model": "m.pt", "stale_after": 1.0}, "stale_after"),
        ({"model": "m.pt", "wrench": {"cutoff_hz": 99.0}}, "cutoff_hz"),
        ({"model": "m.pt", "mapping": {"preset": "7dof"}}, "preset"),
        ({"backend": "torch"}, "model"),
    ],
)
def test_bad_parameter_is_an_error_naming_it(params: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        NodeConfig.from_dict(params)


def test_toml_and_overrides(tmp_path) -> None:
    path = tmp_path / "node.toml"
    path.write_text('[ros]\nmodel = "a.pt"\nalpha = 0.5\n[ros.wrench]\ncutoff_hz = 10.0\n')
    cfg = NodeConfig.from_toml(path, {"alpha": 0.7, "wrench": {"deadband_n": 0.2}})
    assert cfg.model == "a.pt" and cfg.alpha == 0.7
    assert cfg.wrench == WrenchConfig(cutoff_hz=10.0, deadband_n=0.2)


def test_build_core_names_a_model_that_does_not_load(tmp_path, small_lstm) -> None:
    with pytest.raises(ValueError, match="parameter 'model'"):
        build_core(NodeConfig(model=str(tmp_path / "missing.pt")))
    ckpt = save_checkpoint(tmp_path / "m.pt", small_lstm)
    with pytest.raises(ValueError, match="reference_index"):
        build_core(NodeConfig(model=str(ckpt), reference_index=30))
    core = build_core(NodeConfig(model=str(ckpt)))
    assert core.online.gap_factor == 2.5 and core.mode == "waiting"


def test_publish_at_stamps_sends_every_message_in_order_on_its_channel() -> None:
    from phri_intent.runtime.ros_replay import ReplayMessage, publish_at_stamps

    msgs = [
        ReplayMessage(ch, (0, 8_000_000 * i), 0.0, "", {})
        for i, ch in enumerate(("x", "u_h", "xd", "x"))
    ]
    sent: list[tuple[str, int]] = []
    seen: list[float] = []
    n = publish_at_stamps(
        [(m, i) for i, m in enumerate(msgs)],
        lambda channel, msg: sent.append((channel, msg)),
        rate_scale=100.0,
        on_publish=lambda m, t: seen.append(t),
    )
    assert n == 4 and sent == [("x", 0), ("u_h", 1), ("xd", 2), ("x", 3)]
    assert seen == sorted(seen) and len(seen) == 4
    assert publish_at_stamps([], lambda c, m: None) == 0
