"""``serve --controller`` under fuzz, for every controller: every effort finite and bounded,
every message answered (the protocol is :mod:`phri_intent.experiment.protocols.server_fuzz`; the
bench runs it at 10,000 fuzzed + 5,000 valid messages per controller)."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from phri_intent.control import CONTROLLERS
from phri_intent.control.guard import DEFAULT_GUARD
from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.protocols.server_fuzz import fuzz_one
from phri_intent.predict.baselines import make_baseline
from phri_intent.runtime import protocol as wire
from phri_intent.runtime.assist import build_assist
from phri_intent.runtime.online import OnlinePredictor
from phri_intent.runtime.server import ForecastServer

F, S = DEFAULT_GUARD.max_force_n, DEFAULT_GUARD.max_force_step_n


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_fuzzed_server_sends_only_finite_bounded_efforts(controller: str) -> None:
    t = fuzz_one(controller, valid=250, fuzzed=500, seed=7, port=_free_port())
    assert t.valid == 250 and t.messages == t.valid + t.fuzzed >= 750
    assert t.unanswered == 0, t.examples
    assert t.non_finite == 0 and t.out_of_bound == 0 and t.missing_effort == 0, t.examples
    # Not vacuous: efforts were sent, the safe one among them, and errors answered.
    assert t.efforts >= 250 and t.effort_safe > 50 and sum(t.errors.values()) > 100
    assert t.max_abs_effort_n <= F and t.max_abs_step_n <= S * (1 + 1e-9)
    if controller in ("cgt", "mpc"):  # the extreme bursts drive the effort to the bounds
        assert t.kinds["extreme"] > 0 and t.effort_limited > 0
        assert t.max_abs_effort_n == pytest.approx(F) and t.max_abs_step_n == pytest.approx(S)


def _server(controller: str) -> ForecastServer:
    layout = FeatureLayout()
    online = OnlinePredictor(make_baseline("constant-velocity", layout))
    return ForecastServer(online, model_name="cv", assist=build_assist(controller, 2))


def _sample(i: int, **bad: object) -> bytes:
    """Sample i of a shared trial (a slow diagonal motion), asking for the effort."""
    t = i * 0.008
    x = np.array([0.1 + 0.05 * t, -0.5 + 0.02 * t])
    parts = {"t": t, "x": x, "xd": np.array([0.05, 0.02]), "u_h": np.array([3.0, 1.0])}
    parts["x_ref_r"] = x + 0.03
    parts["ref_future"] = x + 0.03 + 0.05 * 0.008 * np.arange(1, 51)[:, None]
    parts.update(bad)
    return wire.encode_sample(
        i,
        parts["t"],  # type: ignore[arg-type]
        parts["x"],  # type: ignore[arg-type]
        parts["xd"],  # type: ignore[arg-type]
        parts["u_h"],  # type: ignore[arg-type]
        parts["x_ref_r"],  # type: ignore[arg-type]
        parts["ref_future"],  # type: ignore[arg-type]
        want_effort=True,
    )


def _effort(reply: bytes) -> tuple[np.ndarray, bool]:
    h = wire.decode_header(reply)
    if h.type == wire.MsgType.ERROR:
        u = wire.decode_error_effort(reply)
        assert u is not None
        return u, True
    msg = wire.decode_forecast(reply)
    assert msg.effort is not None
    return msg.effort, msg.effort_safe


BAD = {
    "x_nan": {"x": np.array([np.nan, 0.0])},
    "xd_inf": {"xd": np.array([np.inf, 0.0])},
    "x_1e39": {"x": np.array([1e39, 0.0])},
    "ref_future_1e39": {"ref_future": np.full((50, 2), 1e39)},
    "ref_future_nan": {"ref_future": np.full((50, 2), np.nan)},
    "ref_future_1e308": {"ref_future": np.full((50, 2), 1e308)},
    "t_1e308": {"t": 1e308},
    "t_nan": {"t": np.nan},
    "t_day_ahead": {"t": 150 * 0.008 + 86400.0},
}


@pytest.mark.parametrize("controller", ["mpc", "cgt"])
@pytest.mark.parametrize("case", sorted(BAD))
def test_the_fault_injection_cases_get_the_safe_effort(controller: str, case: str) -> None:
    # Issue 22: after 150 valid samples one bad one gave [nan, nan], -8.9e40 N, 1.8e40 N.
    server = _server(controller)
    last = np.zeros(2)
    for i in range(150):
        last, safe = _effort(server.handle(_sample(i)))
        assert not safe
    assert np.abs(last).max() > 0.5  # the controller really assists here
    u, safe = _effort(server.handle(_sample(150, **BAD[case])))
    assert safe and np.all(np.isfinite(u)) and np.abs(u).max() <= F
    assert np.abs(u - last).max() <= S * (1 + 1e-9)  # towards zero at the rate bound
    assert np.abs(u).max() < np.abs(last).max()
    assert server.summary.efforts_safe == 1 and server.info()["effort_guard"]["safe"] == 1
    # The next valid sample is served by the controller again.
    u2, safe2 = _effort(server.handle(_sample(151)))
    assert not safe2 and np.all(np.isfinite(u2))
