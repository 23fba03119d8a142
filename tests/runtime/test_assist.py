"""``serve --controller``: the wire format's effort flag, and the served effort against the
simulated closed loop's (the same controller fed the same forecasts)."""

from __future__ import annotations

import numpy as np
import pytest

from phri_intent.control import make_controller
from phri_intent.data.layout import FeatureLayout
from phri_intent.predict.baselines import make_baseline
from phri_intent.runtime import protocol as wire
from phri_intent.runtime.assist import OnlineAssist, build_assist
from phri_intent.runtime.online import OnlinePredictor
from phri_intent.runtime.server import ForecastServer
from phri_intent.sim import SimConfig, simulate

K, N = 20, 50


def test_effort_flag_round_trips_and_leaves_old_frames_alone() -> None:
    x, xd, uh, xr = (np.arange(2.0) + i for i in range(4))
    old = wire.encode_sample(3, 0.5, x, xd, uh, xr)
    asks = wire.encode_sample(3, 0.5, x, xd, uh, xr, want_effort=True)
    assert old[:7] + old[8:] == asks[:7] + asks[8:] and old[7] == 0 and asks[7] == wire.FLAG_EFFORT
    assert not wire.decode_sample(old).want_effort and wire.decode_sample(asks).want_effort
    hz, ref = np.ones((N, 2)), np.array([1.0, 2.0])
    plain = wire.encode_forecast(3, 0.5, 1e-4, hz, ref, fallback=False, reason="r")
    msg = wire.decode_forecast(plain)
    assert msg.effort is None and msg.reason == "r"
    with_u = wire.encode_forecast(
        3, 0.5, 1e-4, hz, ref, fallback=True, reason="r", effort=np.array([4.0, -5.0])
    )
    got = wire.decode_forecast(with_u)
    np.testing.assert_array_equal(got.effort, [4.0, -5.0])
    np.testing.assert_array_equal(got.reference, ref)
    assert got.fallback and got.reason == "r"
    with pytest.raises(wire.ProtocolError, match="effort has 3 values"):
        wire.encode_forecast(3, 0.5, 0.0, hz, ref, fallback=False, reason=None, effort=np.ones(3))


def _server(controller: str | None) -> ForecastServer:
    layout = FeatureLayout(window=K, horizon=N)
    online = OnlinePredictor(make_baseline("constant-velocity", layout), reference_index=19)
    assist = None if controller is None else build_assist(controller, 2, reference_index=19)
    return ForecastServer(online, model_name="cv", assist=assist)


def test_a_server_without_controller_refuses_to_guess_an_effort() -> None:
    server = _server(None)
    frame = wire.encode_sample(1, 0.0, *(np.zeros(2),) * 4, want_effort=True)
    code, message = wire.decode_error(server.handle(frame))
    assert code == wire.ErrorCode.INPUT and "--controller" in message
    assert server.info()["controller"] is None
    with pytest.raises(ValueError, match="controller must be one of"):
        build_assist("pid", 2)


@pytest.mark.parametrize("controller", ["cgt", "mpc", "mg"])
def test_served_effort_is_the_closed_loops(controller: str) -> None:
    layout = FeatureLayout(window=K, horizon=N)
    cv = make_baseline("constant-velocity", layout)
    cfg = SimConfig(
        trajectory="linear",
        subject="base",
        controller=controller,
        episodes=1,
        seed=4,
        window=K,
        horizon=N,
        reference_index=19,
    )
    (ep,) = simulate(cfg, cv)
    server = _server(controller)
    assert server.info()["controller"] == controller
    T = len(ep.t)
    ahead = np.concatenate([ep.x_ref_r, np.repeat(ep.x_ref_r[-1:], N, axis=0)])
    served = np.full((T, 2), np.nan)
    for i in range(T):
        frame = wire.encode_sample(
            i,
            ep.t[i],
            ep.x[i],
            ep.xd[i],
            ep.u_h[i],
            ep.x_ref_r[i],
            ahead[i + 1 : i + N + 1],
            want_effort=True,
        )
        msg = wire.decode_forecast(server.handle(frame))
        assert msg.effort is not None
        served[i] = msg.effort
    # Once the predictor has its k samples both sides read the same forecasts; what is left
    # is the reference velocity (finite differences here, the task's own in the simulator).
    after = slice(K, T)
    scale = float(np.abs(ep.u_r[after]).max())
    diff = float(np.abs(served[after] - ep.u_r[after]).max())
    if controller == "mg":
        assert scale == 0.0 and diff == 0.0
    else:
        assert scale > 1.0  # the controller really assists on this episode
        assert diff < 1e-3 * scale, (diff, scale)
    # Resetting the episode restarts the reference velocity and the controller.
    assert wire.decode_header(server.handle(wire.encode_reset(T))).type == wire.MsgType.OK
    assert server.assist is not None and server.assist.steps == 0


def test_a_non_finite_forecast_falls_back_to_the_nominal_reference() -> None:
    ctrl = make_controller("cgt", 2, reference_index=19)
    assist = OnlineAssist(ctrl, reference_index=19)
    x = np.array([0.1, 0.2])
    bad = np.full((N, 2), np.nan)
    u_bad = assist.step(x, np.zeros(2), np.zeros(2), x, None, bad)
    assert assist.nominal_steps == 1 and np.isfinite(u_bad).all()
    assist.reset()
    nominal = np.repeat(x[None], N, axis=0)
    u_nom = assist.step(x, np.zeros(2), np.zeros(2), x, None, nominal)
    np.testing.assert_allclose(u_bad, u_nom, atol=1e-12)
    with pytest.raises(ValueError, match="forecast must have shape"):
        assist.step(x, np.zeros(2), np.zeros(2), x, None, np.zeros((5, 2)))


def test_the_assist_itself_refuses_a_bad_sample() -> None:
    # Defence in depth: even called directly (not through the server), a sample with a
    # non-finite or implausible value never reaches the controller.
    assist = OnlineAssist(make_controller("mpc", 2), reference_index=19)
    x = np.array([0.1, 0.2])
    fc = np.repeat((x + 0.05)[None], N, axis=0)
    good = assist.step(x, np.zeros(2), np.zeros(2), x, None, fc)
    assert not assist.last.safe and np.abs(good).max() > 0
    for bad_x, bad_rf in (
        (np.array([np.nan, 0.2]), None),
        (np.array([1e39, 0.2]), None),
        (x, np.full((N, 2), 1e39)),
        (x, np.full((N, 2), np.nan)),
    ):
        u = assist.step(bad_x, np.zeros(2), np.zeros(2), x, bad_rf, fc)
        assert assist.last.safe and np.all(np.isfinite(u))
        assert np.abs(u).max() <= np.abs(good).max()  # towards zero, never away
    assert assist.safe_steps == 4 and assist.steps == 5
