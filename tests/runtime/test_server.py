from __future__ import annotations

import threading
import uuid
from contextlib import nullcontext

import numpy as np
import pytest

from phri_intent.data.storage import load_dataset
from phri_intent.predict.checkpoint import save_checkpoint
from phri_intent.runtime import protocol as wire
from phri_intent.runtime.client import Client, ServerError
from phri_intent.runtime.online import OnlinePredictor
from phri_intent.runtime.protocol import ServeError
from phri_intent.runtime.server import ForecastServer, build_server, serve


def test_protocol_round_trip():
    rng = np.random.default_rng(0)
    x, xd, u, r = (rng.normal(size=3) for _ in range(4))
    ref = rng.normal(size=(7, 3))
    msg = wire.decode_sample(wire.encode_sample(42, 1.25, x, xd, u, r, ref))
    assert msg.seq == 42 and msg.t == 1.25
    for a, b in ((msg.x, x), (msg.xd, xd), (msg.u_h, u), (msg.x_ref_r, r), (msg.ref_future, ref)):
        np.testing.assert_array_equal(a, b)
    hz = rng.normal(size=(7, 3))
    fc = wire.decode_forecast(
        wire.encode_forecast(7, 2.0, 1e-4, hz, hz[3], fallback=True, reason="warming up")
    )
    assert fc.fallback and fc.reason == "warming up" and fc.seq == 7
    np.testing.assert_array_equal(fc.horizon, hz)
    np.testing.assert_array_equal(fc.reference, hz[3])
    frame = wire.encode_sample(1, 0.0, x, xd, u, r)
    assert len(frame) == wire.HEADER_SIZE + 8 * (1 + 4 * 3)
    with pytest.raises(wire.ProtocolError, match="truncated"):
        wire.decode_sample(frame[:-3])
    with pytest.raises(wire.ProtocolError, match="bad magic"):
        wire.decode_header(b"XXXX" + frame[4:])
    with pytest.raises(wire.ProtocolError, match="version 9") as err:
        wire.decode_header(frame[:4] + bytes([9]) + frame[5:])
    assert err.value.code == wire.ErrorCode.VERSION


def test_model_that_does_not_load_is_refused_before_serving(tmp_path):
    bad = tmp_path / "broken.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ServeError, match="broken.pt") as err:
        build_server(bad)
    assert err.value.option == "model"
    # A handler built without a model (library use) answers every sample with the reason.
    server = ForecastServer(None, load_error="broken.pt: not a checkpoint")
    reply = server.handle(wire.encode_sample(3, 0.0, [0, 0], [0, 0], [0, 0], [0, 0]))
    code, message = wire.decode_error(reply)
    assert code == wire.ErrorCode.MODEL and "broken.pt" in message
    assert wire.decode_header(reply).seq == 3
    info = server.handle(wire.encode_info(4))
    assert wire.decode_header(info).type == wire.MsgType.INFO_REPLY
    assert b"broken.pt" in info


@pytest.mark.parametrize(
    "kw,option",
    [
        ({"reference_index": 25}, "reference_index"),  # N = 25 for the small model
        ({"reference_index": -1}, "reference_index"),
        ({"reference_index": 100000}, "reference_index"),
        ({"memory_path": "garbage.npz"}, "memory"),
        ({"fallback": "magic"}, "fallback"),
        ({"controller": "pid"}, "controller"),
        ({"backend": "tensorrt"}, "backend"),
    ],
)
def test_bad_options_are_refused_naming_the_option(tmp_path, small_lstm, kw, option):
    ckpt = save_checkpoint(tmp_path / "model.pt", small_lstm)
    if "memory_path" in kw:
        (tmp_path / "garbage.npz").write_bytes(np.random.default_rng(0).bytes(300))
        kw = {"memory_path": tmp_path / "garbage.npz"}
    with pytest.raises(ServeError) as err:
        build_server(ckpt, **kw)
    assert err.value.option == option


@pytest.fixture
def served(tmp_path, small_lstm):
    ckpt = save_checkpoint(tmp_path / "model.pt", small_lstm)
    endpoint = f"ipc:///tmp/phri-test-{uuid.uuid4().hex[:12]}.ipc"
    stop = threading.Event()
    result = {}

    def run():
        result["summary"] = serve(ckpt, endpoint, tmp_path / "rec", stop, poll_ms=20)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    client = Client(endpoint, timeout_s=5.0)
    yield client, tmp_path / "rec", stop, th, result
    client.close()
    stop.set()
    th.join(10)


def test_server_end_to_end_with_errors_and_recording(served, small_lstm, make_episode):
    client, rec, stop, th, result = served
    info = client.info()
    assert info["protocol_version"] == wire.VERSION and info["layout"]["dof"] == 2
    ep = make_episode(40)
    local = OnlinePredictor(small_lstm)
    sent = []
    for i in range(len(ep)):
        fc = client.step(ep.t[i], ep.x[i], ep.xd[i], ep.u_h[i], ep.x_ref_r[i])
        ref = local.step(ep.t[i], ep.x[i], ep.xd[i], ep.u_h[i], ep.x_ref_r[i])
        np.testing.assert_array_equal(fc.horizon, ref.horizon)
        assert fc.fallback == (ref.source == "fallback")
        sent.append(fc)
        if i == 10:
            # Malformed, truncated, wrong dof, time going backwards: error replies, and the
            # server keeps serving the same episode.
            for frame, code in (
                (b"garbage", wire.ErrorCode.MALFORMED),
                (
                    wire.encode_sample(0, 9.0, ep.x[i], ep.xd[i], ep.u_h[i], ep.x_ref_r[i])[:-8],
                    wire.ErrorCode.MALFORMED,
                ),
                (
                    wire.encode_sample(0, 9.0, [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]),
                    wire.ErrorCode.DOF,
                ),
                (
                    wire.encode_sample(0, 0.0, ep.x[i], ep.xd[i], ep.u_h[i], ep.x_ref_r[i]),
                    wire.ErrorCode.TIME,
                ),
            ):
                reply = client.request(frame)
                got, message = wire.decode_error(reply)
                assert got == code, message
                assert message
            with pytest.raises(ServerError, match="time went backwards"):
                client.step(0.0, ep.x[0], ep.xd[0], ep.u_h[0], ep.x_ref_r[0])
    assert sent[-1].fallback is False and len(sent[-1].reason) == 0
    client.reset()
    ep2 = make_episode(30, seed=1, name="second")
    for i in range(len(ep2)):
        client.step(ep2.t[i], ep2.x[i], ep2.xd[i], ep2.u_h[i], ep2.x_ref_r[i])
    stop.set()
    th.join(10)
    assert not th.is_alive()
    summary = result["summary"]
    assert summary.episodes_recorded == 2 and summary.errors == 5
    # Recording round trip: both episodes as a project dataset, forecasts alongside.
    eps = load_dataset(rec / "dataset")
    assert [len(e) for e in eps] == [40, 30]
    np.testing.assert_array_equal(eps[0].t, ep.t)
    np.testing.assert_array_equal(eps[0].x, ep.x)
    np.testing.assert_array_equal(eps[1].u_h, ep2.u_h)
    np.testing.assert_array_equal(eps[1].x_ref_r, ep2.x_ref_r)
    fc0 = np.load(rec / "dataset" / "forecasts" / f"{eps[0].meta.episode_id}.npz")
    np.testing.assert_array_equal(fc0["horizon"][-1], sent[-1].horizon)
    np.testing.assert_array_equal(fc0["reference"], fc0["horizon"][:, 19])
    assert fc0["fallback"][:19].all() and not fc0["fallback"][19:].any()


def test_record_folder_is_never_overwritten(tmp_path, small_lstm):
    ckpt = save_checkpoint(tmp_path / "model.pt", small_lstm)
    server = build_server(ckpt, record_dir=tmp_path / "rec")
    for i in range(3):
        server.handle(wire.encode_sample(i, i * 0.008, [0, i], [0, 1], [0, 0], [0, 0]))
    server.close()
    assert len(load_dataset(tmp_path / "rec" / "dataset")) == 1
    with pytest.raises(ServeError, match="already holds"):
        build_server(ckpt, record_dir=tmp_path / "rec")


def test_recorder_flushes_chunks_in_background(tmp_path):
    from phri_intent.runtime.online import Forecast
    from phri_intent.runtime.recorder import Recorder

    rec = Recorder(tmp_path / "r", dof=2, reference_index=1, flush_every=5)
    hz = np.zeros((3, 2))
    for i in range(12):
        fc = Forecast(hz + i, hz[0] + i, "model", None, 0.0, i * 0.008)
        rec.add(i * 0.008, np.full(8, float(i)), fc)
        if rec._bg is not None:
            rec._bg.join()  # make the test deterministic: wait for each chunk write
    partial = load_dataset(tmp_path / "r" / "dataset")
    assert len(partial) == 1 and len(partial[0]) == 10  # the chunk written at sample 10
    rec.close()
    final = load_dataset(tmp_path / "r" / "dataset")
    assert len(final[0]) == 12 and final[0].x[-1, 0] == 11.0
    fc = np.load(tmp_path / "r" / "dataset" / "forecasts" / f"{final[0].meta.episode_id}.npz")
    assert fc["horizon"].shape == (12, 3, 2) and fc["reference"][-1, 0] == 11.0


def test_server_adds_a_task_memory_and_refuses_another_models(tmp_path, small_lstm, make_episode):
    from phri_intent.predict.baselines import ConstantVelocity
    from phri_intent.predict.memory import TaskMemory, with_memory

    ckpt = save_checkpoint(tmp_path / "model.pt", small_lstm)
    ep = make_episode(200, seed=3)
    memory = TaskMemory.fit(small_lstm, [ep], k=5, radius=0.2)
    memory.save(tmp_path / "mem.npz")
    server = build_server(ckpt, memory_path=tmp_path / "mem.npz")
    direct = OnlinePredictor(with_memory(small_lstm, memory))
    k = small_lstm.layout.window
    for i in range(k + 3):
        s = (ep.x[i], ep.xd[i], ep.u_h[i], ep.x_ref_r[i])
        fc = wire.decode_forecast(server.handle(wire.encode_sample(i, float(ep.t[i]), *s)))
        want = direct.step(float(ep.t[i]), *s)
    assert not fc.fallback
    np.testing.assert_allclose(fc.horizon, want.horizon, atol=1e-9)
    plain = OnlinePredictor(small_lstm)
    for i in range(k + 3):
        last = plain.step(float(ep.t[i]), ep.x[i], ep.xd[i], ep.u_h[i], ep.x_ref_r[i])
    assert np.abs(last.horizon - fc.horizon).max() > 1e-6  # the memory changed the forecast
    # A memory of another predictor is refused before serving, naming both.
    TaskMemory.fit(ConstantVelocity(small_lstm.layout), [ep]).save(tmp_path / "cv.npz")
    with pytest.raises(ServeError, match="cv.npz.*constant-velocity") as err:
        build_server(ckpt, memory_path=tmp_path / "cv.npz")
    assert err.value.option == "memory"


# ------------------------------------------------------------ kill -9 while recording (issue 16)
_RECORDING = """
import sys
import numpy as np
from phri_intent.runtime.online import Forecast
from phri_intent.runtime.recorder import Recorder
rec = Recorder(sys.argv[1], dof=2, reference_index=1, flush_every=7)
h = np.zeros((3, 2))
i = 0
print("ready", flush=True)
while True:
    fc = Forecast(h, h[1], "model", None, 0.0, i * 0.008)
    rec.add(i * 0.008, np.full(8, 0.01 * (i % 50)), fc)
    i += 1
    if i % 40 == 0:
        rec.end_episode()
"""


def check_record_consistent(root) -> int:
    """Every recorded episode has its forecasts, of its length, and nothing else is there."""
    from phri_intent.data.storage import is_dataset

    ds = root / "dataset"
    if not ds.exists():
        assert not (root / "forecasts").exists()
        return 0
    assert is_dataset(ds)
    eps = load_dataset(ds)
    fc_dir = ds / "forecasts"
    names = sorted(p.name for p in fc_dir.iterdir())
    assert names == sorted(f"{e.meta.episode_id}.npz" for e in eps)
    for e in eps:
        fc = np.load(fc_dir / f"{e.meta.episode_id}.npz")
        assert fc["horizon"].shape[0] == len(e) == fc["t"].shape[0]
    return len(eps)


def test_kill_9_while_recording_keeps_episodes_and_forecasts_consistent(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    from phri_intent.runtime.recorder import check_record_dir

    script = tmp_path / "rec.py"
    script.write_text(_RECORDING)
    rng = np.random.default_rng(1)
    for run in range(3):
        root = tmp_path / f"session{run}"
        p = subprocess.Popen(
            [sys.executable, str(script), str(root)], stdout=subprocess.PIPE, text=True
        )
        assert p.stdout is not None and p.stdout.readline().strip() == "ready"
        time.sleep(float(rng.uniform(0.2, 1.0)))
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=30)
        check_record_consistent(root)
        # Starting a recorder again cleans what the killed one left half-written.
        with pytest.raises(ServeError) if (root / "dataset").exists() else nullcontext():
            check_record_dir(root)
        if root.exists():  # a kill before the first write leaves no folder at all
            assert [q.name for q in root.iterdir() if q.name.startswith(".")] == []


_SERVE = """
import sys
from phri_intent.runtime.server import serve
s = serve(sys.argv[1], sys.argv[2], sys.argv[3], poll_ms=20)
print("recorded", s.episodes_recorded, flush=True)
"""


def test_sigterm_stops_the_server_and_writes_the_episode_in_progress(
    tmp_path, small_lstm, make_episode
):
    import signal
    import subprocess
    import sys

    ckpt = save_checkpoint(tmp_path / "model.pt", small_lstm)
    endpoint = f"ipc:///tmp/phri-test-{uuid.uuid4().hex[:12]}.ipc"
    script = tmp_path / "serve.py"
    script.write_text(_SERVE)
    p = subprocess.Popen(
        [sys.executable, str(script), str(ckpt), endpoint, str(tmp_path / "rec")],
        stdout=subprocess.PIPE,
        text=True,
    )
    ep = make_episode(30)
    with Client(endpoint, timeout_s=30.0) as client:
        client.info()  # waits for the start-up
        for i in range(len(ep)):
            client.step(ep.t[i], ep.x[i], ep.xd[i], ep.u_h[i], ep.x_ref_r[i])
    p.send_signal(signal.SIGTERM)  # no RESET: the episode is still in progress
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 0 and out.split() == ["recorded", "1"]
    (back,) = load_dataset(tmp_path / "rec" / "dataset")
    np.testing.assert_array_equal(back.t, ep.t)
    assert check_record_consistent(tmp_path / "rec") == 1
