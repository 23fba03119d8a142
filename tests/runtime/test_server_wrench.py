"""serve's wrench at its own rate: WRENCH requests, and samples that take u_h from them."""

from __future__ import annotations

import numpy as np
import pytest

from phri_intent.data.alignment import align_onto
from phri_intent.runtime import protocol as wire
from phri_intent.runtime.handler import ForecastServer
from phri_intent.runtime.online import OnlinePredictor

DT = 0.008


def _stream(rate_hz: float, t_end: float, phase_s: float) -> tuple[np.ndarray, np.ndarray]:
    """A smooth 2-axis force (N) sampled at its own rate from ``phase_s``."""
    t = np.arange(phase_s, t_end, 1.0 / rate_hz)
    f = np.stack([3 * np.sin(2 * np.pi * 0.7 * t), 2 * np.cos(2 * np.pi * 1.3 * t) - 1], axis=1)
    return t, f


def _sample(seq: int, ep, i: int, t: float, *, stream: bool = True) -> bytes:
    nan = np.full(2, np.nan)  # the sample's own u_h: ignored with the flag
    u_h = nan if stream else ep.u_h[i]
    return wire.encode_sample(seq, t, ep.x[i], ep.xd[i], u_h, ep.x_ref_r[i], wrench_stream=stream)


@pytest.mark.parametrize("rate_hz", [100.0, 125.0, 1000.0])
def test_a_wrench_stream_at_its_own_rate_is_aligned_as_the_readers_do(
    small_lstm, make_episode, rate_hz: float
) -> None:
    n = 200
    ep = make_episode(n)
    server = ForecastServer(OnlinePredictor(small_lstm), model_name="m")
    t_pose = np.arange(n) * DT
    t_w, f = _stream(rate_hz, n * DT + 0.05, phase_s=-0.0031)
    got, sent = [], 0
    for i, t in enumerate(t_pose):
        # a client that forwards the sensor's samples as they come, up to the first one
        # at or after the sample (a recording, a sensor running ahead of the loop)
        upto = int(np.searchsorted(t_w, t, side="left")) + 1
        if upto > sent:
            ok = server.handle(wire.encode_wrench(2 * i, t_w[sent:upto], f[sent:upto]))
            assert wire.decode_header(ok).type == wire.MsgType.OK
            sent = upto
        fc = wire.decode_forecast(server.handle(_sample(2 * i + 1, ep, i, t)))
        assert "WRENCH" not in fc.reason  # interpolated: no note
        got.append(server.online.window()[-1, 4:6].copy())
    want, _ = align_onto(t_pose, t_w, f, nominal_dt=DT)
    np.testing.assert_array_equal(np.array(got), want.astype(np.float32))
    assert server.summary.wrench_samples == sent and server.summary.wrench_dropped == 0
    assert server.info()["wrench_stream"]["samples"] == sent


def test_a_late_stream_is_held_and_a_silent_one_gives_the_counted_fallback(
    small_lstm, make_episode
) -> None:
    n = 160
    ep = make_episode(n)
    server = ForecastServer(OnlinePredictor(small_lstm), wrench_stale_s=0.05)
    t_w, f = _stream(100.0, 0.8, phase_s=0.0)  # the sensor stops at 0.8 s (sample 100)
    sent = 0
    reasons, fallback, rows = [], [], []
    for i in range(n):
        t = i * DT
        upto = int(np.searchsorted(t_w, t, side="right"))  # causal: only samples <= t
        if upto > sent:
            server.handle(wire.encode_wrench(0, t_w[sent:upto], f[sent:upto]))
            sent = upto
        fc = wire.decode_forecast(server.handle(_sample(i, ep, i, t)))
        reasons.append(fc.reason)
        fallback.append(fc.fallback)
        rows.append(server.online.window()[-1, 4:6].copy())
    late = [i for i in range(100) if "late: latest value held" in reasons[i]]
    assert len(late) > 50  # between sensor samples the latest one is held, and said so
    for i in late:
        latest = int(np.searchsorted(t_w, i * DT, side="right")) - 1
        np.testing.assert_array_equal(rows[i], f[latest].astype(np.float32))
    stale = [i for i, r in enumerate(reasons) if "WRENCH stream stale" in r]
    assert stale and min(stale) * DT - t_w[-1] > 0.05  # past wrench_stale_s, not before
    assert all(fallback[i] for i in stale)
    assert all("u_h" in reasons[i] for i in stale)  # the online predictor names the field


def test_old_clients_are_served_byte_for_byte_as_before(small_lstm, make_episode) -> None:
    ep = make_episode(30)
    a = ForecastServer(OnlinePredictor(small_lstm))
    b = ForecastServer(OnlinePredictor(small_lstm))
    for i in range(30):
        frame = _sample(i, ep, i, i * DT, stream=False)
        assert frame[7] == 0  # no flag bit set by an old client
        # b also gets a wrench stream it is never asked to use
        b.handle(wire.encode_wrench(0, np.array([i * DT]), np.array([[50.0, 50.0]])))
        ra, rb = wire.decode_forecast(a.handle(frame)), wire.decode_forecast(b.handle(frame))
        np.testing.assert_array_equal(ra.horizon, rb.horizon)
        assert ra.reason == rb.reason


def test_wrench_frames_round_trip_and_bad_ones_are_named(small_lstm) -> None:
    t, u = np.array([0.0, 0.001, 0.002]), np.arange(6.0).reshape(3, 2)
    frame = wire.encode_wrench(7, t, u)
    h = wire.decode_header(frame)
    assert (h.type, h.dof, h.n, h.seq) == (wire.MsgType.WRENCH, 2, 3, 7)
    msg = wire.decode_wrench(frame, h)
    np.testing.assert_array_equal(msg.t, t)
    np.testing.assert_array_equal(msg.u_h, u)
    server = ForecastServer(OnlinePredictor(small_lstm))
    code, text = wire.decode_error(server.handle(frame[:-8]))
    assert code == wire.ErrorCode.MALFORMED and "8 * n * (1 + dof)" in text
    code, text = wire.decode_error(server.handle(wire.encode_wrench(1, t, np.ones((3, 3)))))
    assert code == wire.ErrorCode.DOF and "dof=3" in text
    # rows that go back in time or are not finite are dropped and counted, the rest kept
    server.handle(wire.encode_wrench(2, np.array([0.01, 0.005, 0.02, np.nan]), np.ones((4, 2))))
    bad = np.array([[0.0, 0.0], [np.inf, 0.0]])
    server.handle(wire.encode_wrench(3, np.array([0.03, 0.04]), bad))
    info = server.info()["wrench_stream"]
    assert (info["samples"], info["dropped"]) == (3, 3)
    server.handle(wire.encode_reset(4))
    assert not server.wrench.buffer  # type: ignore[union-attr]
    with pytest.raises(wire.ProtocolError, match="1 to 65535"):
        wire.encode_wrench(0, np.zeros(0), np.zeros((0, 2)))


def test_the_client_sends_the_stream_over_a_socket(tmp_path, small_lstm, make_episode) -> None:
    import threading
    import uuid

    from phri_intent.predict.checkpoint import save_checkpoint
    from phri_intent.runtime.client import Client
    from phri_intent.runtime.server import serve

    ckpt = save_checkpoint(tmp_path / "model.pt", small_lstm)
    endpoint = f"ipc:///tmp/phri-test-{uuid.uuid4().hex[:12]}.ipc"
    stop = threading.Event()
    th = threading.Thread(target=lambda: serve(ckpt, endpoint, None, stop, poll_ms=20))
    th.start()
    ep = make_episode(20)
    local = OnlinePredictor(small_lstm)
    try:
        with Client(endpoint, timeout_s=5.0) as client:
            for i in range(len(ep)):
                # the sensor's sample at the sample's time: u_h exactly as if sent in it
                client.wrench(ep.t[i], ep.u_h[i])
                nan = np.full(2, np.nan)
                fc = client.step(ep.t[i], ep.x[i], ep.xd[i], nan, ep.x_ref_r[i], wrench_stream=True)
                ref = local.step(ep.t[i], ep.x[i], ep.xd[i], ep.u_h[i], ep.x_ref_r[i])
                np.testing.assert_array_equal(fc.horizon, ref.horizon)
            assert client.info()["wrench_stream"]["samples"] == len(ep)
    finally:
        stop.set()
        th.join(10)
