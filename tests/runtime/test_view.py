"""The live view (runtime/view): recordings read back with rerun's own reader, the hooks in
serve / the ROS core / the CLI, and a CLI that works without rerun-sdk."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace as NS

import numpy as np
import pytest

from phri_intent.runtime import protocol as wire
from phri_intent.runtime.online import OnlinePredictor
from phri_intent.runtime.view import (
    ENTITIES,
    ViewTargetError,
    ViewUnavailableError,
    check_view_target,
    controller_alpha,
    episode_alphas,
    import_rerun,
    open_view,
    read_counts,
)

try:
    import rerun as _rerun  # noqa: F401

    HAVE_RERUN = True
except ImportError:
    HAVE_RERUN = False

needs_rerun = pytest.mark.skipif(
    not HAVE_RERUN, reason="rerun-sdk not installed (pip install 'phri-intent[view]')"
)


def _table(path: Path, entity: str) -> dict[str, list]:
    """Temporal rows of one entity: ``t`` (s), ``step`` and each component, in step order."""
    import rerun as rr

    rows: dict[str, list] = {}
    for chunk in rr.chunk.RrdReader(str(path)).stream():
        if chunk.is_static or chunk.entity_path != "/" + entity:
            continue
        rb = chunk.to_record_batch()
        for name in rb.schema.names:
            if name == "rerun.controls.RowId":
                continue
            col = rb.column(name)
            if name == "t":
                values = [v / 1e9 for v in col.cast("int64").to_pylist()]
            else:
                values = col.to_pylist()
            rows.setdefault(name, []).extend(values)
    order = np.argsort(rows["step"], kind="stable")
    return {k: [v[i] for i in order] for k, v in rows.items()}


def _steps(view, n: int, *, t0: float = 0.0, horizon: int = 10, first_fc: int = 0) -> list:
    """Log n steps of a circle; forecasts from step first_fc on, u_r unknown on odd steps."""
    fcs = []
    for i in range(n):
        t = t0 + 0.008 * i
        x = np.array([0.3 * np.cos(t), 0.3 * np.sin(t)])
        fc = x + np.linspace(0.0, 0.05, horizon)[:, None] * np.array([1.0, -1.0])
        fcs.append(fc)
        u_r = np.array([0.5, -0.5]) if i % 2 == 0 else np.full(2, np.nan)
        view.log_step(
            t,
            x,
            fc if i >= first_fc else None,
            x + 0.01,
            np.array([1.0 + i, 2.0]),
            u_r=u_r,
            alpha=0.8,
            x_ref_h=x + 0.02,
        )
    return fcs


@needs_rerun
def test_a_recording_reads_back_with_every_entity_and_count(tmp_path: Path) -> None:
    path = tmp_path / "view.rrd"
    n, flush = 37, 12  # not a multiple of flush_every: close() sends the rest
    view = open_view(str(path), flush_every=flush)
    fcs = _steps(view, n, first_fc=5)
    view.close()
    counts = read_counts(path)
    flushes = -(-n // flush)
    assert counts == {
        "world/tip": n,
        "world/nominal": n,
        "world/intention": n,
        "world/forecast": n - 5,
        "plots/force/human": n,
        "plots/force/robot": (n + 1) // 2,  # NaN efforts are left out
        "plots/alpha": n,
        "world/trail/tip": flushes,
        "world/trail/nominal": flushes,
        "world/trail/intention": flushes,
    }
    assert set(counts) <= set(ENTITIES)
    # The values come back: times on the t timeline (s), the forecast strip, the forces.
    fc = _table(path, "world/forecast")
    assert fc["step"] == list(range(5, n))
    np.testing.assert_allclose(fc["t"], 0.008 * np.arange(5, n), atol=1e-9)
    strip = np.array(fc["LineStrips3D:strips"][7][0])  # step 12: (N, 3)
    np.testing.assert_allclose(strip[:, :2], fcs[12], atol=1e-6)  # stored as float32
    np.testing.assert_array_equal(strip[:, 2], 0.0)  # 2 DoF lie in the plane z = 0
    force = _table(path, "plots/force/human")
    np.testing.assert_allclose(np.array(force["Scalars:scalars"])[:, 0], 1.0 + np.arange(n))
    trail = np.array(_table(path, "world/trail/tip")["LineStrips3D:strips"][-1][0])
    # The whole path so far, one position in 4 (steps 0, 4, ..., 36): its last is the tip's.
    assert len(trail) == 10
    np.testing.assert_allclose(trail[-1, :2], [0.3 * np.cos(0.288), 0.3 * np.sin(0.288)], atol=1e-6)


@needs_rerun
def test_time_going_back_starts_a_new_episode_on_the_step_timeline(tmp_path: Path) -> None:
    path = tmp_path / "two.rrd"
    view = open_view(str(path), flush_every=5, trail=8, trail_every=1)
    _steps(view, 9)
    _steps(view, 6)  # t starts again at 0: a new episode
    view.close()
    assert view.episodes == 1 and view.steps == 15
    tip = _table(path, "world/tip")
    assert tip["step"] == list(range(15))
    np.testing.assert_allclose(tip["t"][9:], 0.008 * np.arange(6), atol=1e-9)
    trail = _table(path, "world/trail/tip")["LineStrips3D:strips"]
    assert len(trail[-1][0]) == 6  # the second episode's trail starts afresh
    assert max(len(s[0]) for s in trail) == 8  # and a trail keeps the last `trail` points


@needs_rerun
def test_log_episode_logs_every_sample_and_the_forecasts_where_given(
    tmp_path: Path, make_episode
) -> None:
    ep = make_episode(60)
    steps = np.arange(19, 60, 3)
    pred = np.repeat(ep.x[steps][:, None, :], 25, axis=1)  # (W, N, dof)
    path = tmp_path / "ep.rrd"
    with open_view(str(path)) as view:
        view.log_episode(ep, (steps, pred), alpha=np.linspace(0.5, 0.9, 60))
    counts = read_counts(path)
    assert counts["world/tip"] == 60 and counts["world/forecast"] == len(steps)
    assert counts["plots/alpha"] == 60 and counts["episode"] == 1
    # The synthetic episode has no intention and no robot effort: neither is logged.
    assert "world/intention" not in counts and "plots/force/robot" not in counts
    assert _table(path, "episode")["TextLog:text"] == [[ep.meta.episode_id]]
    assert _table(path, "world/forecast")["step"] == steps.tolist()


def test_bad_targets_name_the_flag_and_what_is_allowed(tmp_path: Path) -> None:
    with pytest.raises(ViewTargetError, match=r"--view takes no value .*FILE\.rrd.*got 'x\.txt'"):
        check_view_target("x.txt")
    (tmp_path / "old.rrd").write_bytes(b"keep")
    with pytest.raises(ViewTargetError, match="exists; remove it"):
        check_view_target(str(tmp_path / "old.rrd"))
    assert (tmp_path / "old.rrd").read_bytes() == b"keep"
    with pytest.raises(ViewTargetError, match="does not exist"):
        check_view_target(str(tmp_path / "no" / "such.rrd"))
    assert check_view_target("viewer") == ("viewer", "")
    assert check_view_target("rerun+http://127.0.0.1:9876/proxy")[0] == "url"
    assert check_view_target(str(tmp_path / "new.rrd")) == ("file", tmp_path / "new.rrd")


def test_controller_and_simulation_alphas(make_episode) -> None:
    assert controller_alpha(NS(config=NS(alpha=0.8))) == 0.8
    assert controller_alpha(NS(alpha=np.array([0.4, 0.6]), config=NS(alpha=0.8))) == 0.4
    assert controller_alpha(NS(config=NS())) is None  # IMP, MG
    a, b = make_episode(30, name="a"), make_episode(20, name="b")
    log = [{"episode_ids": ["b"], "alpha": np.full((40, 1), 0.3)}]
    out = episode_alphas([a, b], 0.8, log)
    assert out[0] == 0.8 and np.shape(out[1]) == (20,) and np.all(out[1] == 0.3)


# ---------------------------------------------------------------------- without rerun-sdk
@pytest.fixture
def no_rerun(monkeypatch):
    """rerun-sdk made unimportable, as on a machine without the [view] extra."""
    for name in list(sys.modules):
        if name == "rerun" or name.startswith(("rerun.", "rerun_bindings")):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "rerun", None)


def test_without_rerun_the_error_says_how_to_install_it(no_rerun, tmp_path: Path) -> None:
    with pytest.raises(ViewUnavailableError, match=r"pip install 'phri-intent\[view\]'"):
        import_rerun()
    with pytest.raises(ViewUnavailableError, match="rerun-sdk"):
        open_view(str(tmp_path / "x.rrd"))
    assert not (tmp_path / "x.rrd").exists()


def test_without_rerun_the_cli_refuses_view_and_runs_without_it(
    no_rerun, tmp_path: Path, make_episode, capsys
) -> None:
    from phri_intent.cli import main
    from phri_intent.data.storage import save_dataset

    data = save_dataset([make_episode(220)], tmp_path / "ds")
    out = tmp_path / "f.npz"
    args = ["predict", "--baseline", "hold", "--data", str(data), "--out", str(out)]
    assert main([*args, "--view", str(tmp_path / "v.rrd")]) == 2
    err = capsys.readouterr().err
    assert "--view needs rerun-sdk" in err and "pip install 'phri-intent[view]'" in err
    assert not out.exists()  # refused before anything was written
    assert main(args) == 0 and out.exists()  # the command itself works without rerun
    assert main(["subjects"]) == 0


# ---------------------------------------------------------------------- the hooks
class _Broken:
    def log_step(self, *a, **k):
        raise RuntimeError("viewer gone")


@needs_rerun
def test_serve_logs_each_answered_sample_and_survives_a_failing_view(
    tmp_path: Path, small_streaming, make_episode
) -> None:
    from phri_intent.runtime.server import ForecastServer

    ep = make_episode(40)
    path = tmp_path / "serve.rrd"
    view = open_view(str(path))
    server = ForecastServer(OnlinePredictor(small_streaming), view=view)
    for i in range(len(ep)):
        s = (ep.x[i], ep.xd[i], ep.u_h[i], ep.x_ref_r[i])
        wire.decode_forecast(server.handle(wire.encode_sample(i, float(ep.t[i]), *s)))
    server.close()
    view.close()
    counts = read_counts(path)
    assert counts["world/tip"] == counts["world/forecast"] == len(ep)
    assert "plots/alpha" not in counts  # no controller: no alpha
    broken = ForecastServer(OnlinePredictor(small_streaming), view=_Broken())  # type: ignore[arg-type]
    reply = broken.handle(wire.encode_sample(0, 0.0, [0, 0], [0, 0], [0, 0], [0, 0]))
    assert wire.decode_header(reply).type == wire.MsgType.FORECAST
    assert broken.view is None and broken.summary.errors == 0


def _ros_messages(ep, i: int) -> dict[str, NS]:
    hdr = NS(stamp=NS(secs=1_668_680_000, nsecs=round(i * 8e6)), frame_id="")
    p, v, f, r = ep.x[i], ep.xd[i], ep.u_h[i], ep.x_ref_r[i]
    return {
        "x": NS(header=hdr, pose=NS(position=NS(x=p[0], y=p[1], z=0.0))),
        "xd": NS(header=hdr, twist=NS(linear=NS(x=v[0], y=v[1], z=0.0))),
        "u_h": NS(header=hdr, wrench=NS(force=NS(x=f[0], y=f[1], z=0.0))),
        "x_ref_r": NS(header=hdr, pose=NS(position=NS(x=r[0], y=r[1], z=0.0))),
    }


@needs_rerun
def test_the_ros_core_logs_one_row_per_forecast(tmp_path: Path, small_lstm, make_episode) -> None:
    from phri_intent.runtime.ros_config import NodeConfig
    from phri_intent.runtime.ros_core import NodeCore

    ep = make_episode(31)
    path = tmp_path / "ros.rrd"
    view = open_view(str(path))
    core = NodeCore(OnlinePredictor(small_lstm), NodeConfig(model="unused.pt", alpha=0.7), view)
    outs = []
    for i in range(30):
        for ch, m in _ros_messages(ep, i).items():
            outs += core.on_message(ch, m, now=i * 0.008)
    view.close()
    assert len(outs) == 30
    counts = read_counts(path)
    assert counts["world/forecast"] == counts["plots/alpha"] == counts["world/tip"] == 30
    np.testing.assert_allclose(np.ravel(_table(path, "plots/alpha")["Scalars:scalars"]), 0.7)
    # A view that fails is dropped with an event; the forecast is still made.
    core.view = _Broken()  # type: ignore[assignment]
    last = []
    for ch, m in _ros_messages(ep, 30).items():
        last += core.on_message(ch, m, now=30 * 0.008)
    assert len(last) == 1 and core.view is None
    assert any("the view failed" in e for e in last[0].events)


@needs_rerun
@pytest.mark.slow
def test_simulate_view_records_each_episode(tmp_path: Path) -> None:
    from phri_intent.cli import main
    from phri_intent.data.io import load_episodes

    path = tmp_path / "sim.rrd"
    out = tmp_path / "ds"
    args = ["simulate", "--trajectory", "linear", "--episodes", "2", "--out", str(out)]
    assert main([*args, "--view", str(path)]) == 0
    episodes = load_episodes([str(out)])
    counts = read_counts(path)
    total = sum(len(ep) for ep in episodes)
    assert counts["world/tip"] == counts["world/intention"] == total
    assert counts["plots/alpha"] == counts["plots/force/robot"] == total  # CGT: alpha 0.8
    assert counts["episode"] == 2 and "world/forecast" not in counts  # no --model


@needs_rerun
def test_the_latency_protocol_times_both_servers_and_the_view_alone(
    tmp_path: Path, small_streaming, small_layout
) -> None:
    pytest.importorskip("onnxruntime")
    from phri_intent.experiment.protocols.controller_latency import WARM
    from phri_intent.experiment.protocols.latency import time_serve_view

    plain, viewed, own = time_serve_view(small_streaming, small_layout, 30, tmp_path / "b.rrd")
    assert plain.shape == viewed.shape == own.shape == (30,)  # after the warm-up
    assert np.all(plain > 0) and np.all(viewed > 0) and np.all(own > 0)
    # Every answered sample went to the view, warm-up included.
    assert read_counts(tmp_path / "b.rrd")["world/forecast"] == small_layout.window + WARM + 30


@needs_rerun
def test_no_viewer_and_no_display_is_refused_with_the_alternatives(monkeypatch) -> None:
    from phri_intent.runtime.view import target

    monkeypatch.setattr(target, "_viewer_listening", lambda port=9876: False)
    monkeypatch.setattr(target.sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(ViewTargetError, match=r"no display .*--view FILE\.rrd.*rerun\+http://"):
        open_view()


@needs_rerun
def test_serve_shows_the_last_steps_while_idle(tmp_path: Path, small_lstm, make_episode) -> None:
    import threading
    import time
    import uuid

    from phri_intent.predict.checkpoint import save_checkpoint
    from phri_intent.runtime.client import Client
    from phri_intent.runtime.server import serve

    ckpt = save_checkpoint(tmp_path / "model.pt", small_lstm)
    endpoint = f"ipc:///tmp/phri-view-{uuid.uuid4().hex[:12]}.ipc"
    view = open_view(str(tmp_path / "serve.rrd"))  # flushes every 12 steps
    stop = threading.Event()
    th = threading.Thread(
        target=serve, args=(ckpt, endpoint, None, stop), kwargs={"poll_ms": 20, "view": view}
    )
    th.start()
    ep = make_episode(5)
    try:
        with Client(endpoint, timeout_s=5.0) as client:
            for i in range(len(ep)):
                client.step(ep.t[i], ep.x[i], ep.xd[i], ep.u_h[i], ep.x_ref_r[i])
            deadline = time.monotonic() + 5.0
            while view._n and time.monotonic() < deadline:
                time.sleep(0.02)
            assert view.steps == 5 and view._n == 0  # sent while idle, before any close
    finally:
        stop.set()
        th.join(10)
    view.close()
    assert read_counts(tmp_path / "serve.rrd")["world/forecast"] == 5


def test_a_trail_keeps_one_position_in_every_and_ends_at_the_newest() -> None:
    from phri_intent.runtime.view.sink import _Trail

    tr = _Trail(span=10, every=4)  # room for 3 kept positions
    for i in range(14):
        tr.add(np.array([float(i), 0.0, 0.0]))
    # Kept: 0, 4, 8, 12; the oldest (0) dropped; then the newest sample, 13.
    assert tr.points()[:, 0].tolist() == [4.0, 8.0, 12.0, 13.0]
    tr.add(np.array([14.0, 0.0, 0.0]))
    tr.add(np.array([15.0, 0.0, 0.0]))
    tr.add(np.array([16.0, 0.0, 0.0]))  # kept: it is also the newest, not repeated
    assert tr.points()[:, 0].tolist() == [8.0, 12.0, 16.0]
    tr.reset()
    assert len(tr.points()) == 0
