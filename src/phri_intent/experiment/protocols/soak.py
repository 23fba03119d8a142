"""Soak test of the online path: fault-injected streams through OnlinePredictor and a server.

The protocol of ``bench/soak.py`` (:func:`run_soak`). Streams (one thread):

* ``steps`` samples through :class:`~phri_intent.runtime.online.OnlinePredictor` on the
  constant-velocity baseline, plus ``stream_steps`` through a tiny streaming LSTM
  (:func:`tiny_streaming`: 4 hidden units, random weights; the stateful path that a
  1e39 m sample used to poison);
* for each, a clean stream and a second clean stream (the A/A control) of the same
  length, **interleaved step by step** with the faulted one in one process, in a random
  order at each step (:func:`run_paired`), so all three latencies are measured under the
  same load. ``p99_ratio`` = faulted p99 / clean p99; ``p99_control_ratio`` = control
  p99 / clean p99 is the noise of that ratio (:func:`latency_record`);
* ``server_steps`` requests to a server on ``tcp://127.0.0.1`` (its own thread) through
  :class:`~phri_intent.runtime.client.Client`, with the same faults plus random garbage
  frames (:func:`run_server`).

Faults (:data:`FAULTS`), each injected with probability ``fault_rate`` per step into a
smooth planar motion sampled every 8 ms (:func:`motion`; episodes of :data:`EPISODE`
samples, reset between): NaN, inf, a gap of 2-20 samples, a gap longer than
``max_fill``, time going backwards, a duplicated stamp, an absurd value (1e39 m or 1e6 N)
and a spike (+0.3 m, within the limits), and the time faults (:data:`TIME_FAULTS`): an
absurd stamp once (1e308, -1e308, 1e300, NaN or inf), a stamp a day ahead once, a clock
that really jumps a day ahead (every later stamp too), a reset followed by a stamp of
-1e308, and a clock that restarts at 0 without a reset. Expected input errors (every
:class:`~phri_intent.runtime.online.OnlineInputError`: time order, range, jumps) are
counted as ``rejected``; any other exception counts in ``exceptions``.
``recovery_max_steps``: most steps after a single NaN / inf / absurd sample or a time
fault until the model (not the fallback) speaks again, which the target wants within one
window (k = 125); measured from the last fault (any fault during a recovery restarts the
count), ``recovery_by_fault`` gives it per fault.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.protocols.tiny_server import start_tiny_server, tiny_streaming
from phri_intent.predict.baselines import make_baseline
from phri_intent.runtime import protocol as wire
from phri_intent.runtime.client import Client, ServerError
from phri_intent.runtime.online import OnlineInputError, OnlinePredictor

TIME_FAULTS: tuple[str, ...] = (
    "time_absurd",
    "time_day_once",
    "clock_day_jump",
    "reset_then_absurd",
    "clock_restart",
)
FAULTS: tuple[str, ...] = ("nan", "inf", "gap", "long_gap", "backwards", "duplicate", "absurd")
FAULTS += ("spike", *TIME_FAULTS)
SINGLE_BAD = ("nan", "inf", "absurd")
#: Faults after which the recovery (steps until the model speaks again) is measured.
RECOVERY_FAULTS = SINGLE_BAD + TIME_FAULTS
#: Stamps of a ``time_absurd`` fault.
ABSURD_TIMES = (1e308, -1e308, 1e300, math.nan, math.inf)
#: Stamps that never move a stream's clock.
_CLOCK_KEPT = ("backwards", "duplicate", "time_absurd", "time_day_once", "reset_then_absurd")
EPISODE = 5000


@dataclass
class Tally:
    """What one stream did."""

    steps: int = 0
    non_finite: int = 0
    exceptions: int = 0
    rejected: int = 0
    fallbacks: int = 0
    faults: dict[str, int] = field(default_factory=lambda: dict.fromkeys(FAULTS, 0))
    recovery_max_steps: int = 0
    recovery_by_fault: dict[str, int] = field(default_factory=dict)
    time_rejections: int = 0
    time_resets: int = 0
    exception_examples: list[str] = field(default_factory=list)
    latency_s: np.ndarray = field(default_factory=lambda: np.empty(0))


def motion(i: int, rng_phase: float) -> tuple[np.ndarray, ...]:
    """A smooth planar sample (m, m/s, N, m) at step i."""
    t = i * 0.008
    w = 2 * math.pi * 0.3
    x = np.array([0.2 * math.sin(w * t + rng_phase), -0.5 + 0.1 * math.cos(w * t)])
    xd = np.array([0.2 * w * math.cos(w * t + rng_phase), -0.1 * w * math.sin(w * t)])
    u_h = np.array([5.0 * math.cos(w * t), 3.0 * math.sin(w * t)])
    return x, xd, u_h, x + 0.005


class FaultStream:
    """One stream of samples into one :class:`OnlinePredictor`, advanced a step at a time.

    Several streams can be interleaved step by step (:func:`interleave`) so that their
    latencies are measured under the same machine load.

    Args:
        online: The online predictor fed by this stream.
        steps: Number of steps the stream will take (latencies are preallocated).
        rng: Draws the episode phases and the faults.
        fault_rate: Probability of a fault per step (0: a clean stream).
    """

    def __init__(
        self, online: OnlinePredictor, steps: int, rng: np.random.Generator, fault_rate: float
    ) -> None:
        self.online = online
        self.rng = rng
        self.fault_rate = fault_rate
        self.tally = Tally(steps=steps, latency_s=np.empty(steps))
        self.s = 0
        self.t_clock = 0.0
        self.i_ep = 0
        self.phase = 0.0
        self.pending_recovery: int | None = None  # steps since a single bad sample
        self.pending_fault: str | None = None

    def _inject(self) -> tuple[float, tuple[np.ndarray, ...], str | None]:
        """The next sample, with a fault drawn at ``fault_rate``."""
        rng, tally, k = self.rng, self.tally, self.online.layout.window
        x, xd, u_h, ref = motion(self.i_ep, self.phase)
        t = self.t_clock
        fault = None
        if self.fault_rate and self.i_ep > k + 5 and rng.random() < self.fault_rate:
            fault = FAULTS[int(rng.integers(len(FAULTS)))]
            tally.faults[fault] += 1
            if fault == "nan":
                x = x.copy()
                x[0] = np.nan
            elif fault == "inf":
                u_h = u_h.copy()
                u_h[1] = np.inf
            elif fault in ("gap", "long_gap"):
                skip = int(rng.integers(2, 21)) if fault == "gap" else 200
                self.i_ep += skip
                t += skip * 0.008
                x, xd, u_h, ref = motion(self.i_ep, self.phase)
            elif fault == "backwards":
                t -= 0.5
            elif fault == "duplicate":
                t = self.t_clock - 0.008
            elif fault == "absurd":
                if rng.random() < 0.5:
                    x = np.array([1e39, x[1]])
                else:
                    u_h = np.array([1e6, u_h[1]])
            elif fault == "spike":
                x = x + 0.3
            elif fault == "time_absurd":
                t = ABSURD_TIMES[int(rng.integers(len(ABSURD_TIMES)))]
            elif fault == "time_day_once":
                t += 86400.0
            elif fault == "clock_day_jump":  # this stamp and every later one
                self.t_clock += 86400.0
                t = self.t_clock
            elif fault == "reset_then_absurd":
                self.online.reset()
                t = -1e308
            elif fault == "clock_restart":  # the client's clock restarts at 0, no reset
                self.t_clock = 0.0
                t = 0.0
        return t, (x, xd, u_h, ref), fault

    def step(self) -> None:
        """Take one step: draw the sample, time ``online.step`` on it, count the outcome."""
        s, tally, online = self.s, self.tally, self.online
        if s % EPISODE == 0:
            online.reset()
            self.t_clock, self.i_ep = 0.0, 0
            self.phase = float(self.rng.uniform(0, 6.28))
            self.pending_recovery = None
        ready_before = online.ready
        if self.pending_recovery is not None:
            self.pending_recovery += 1  # steps since the fault, this one included
        t, sample, fault = self._inject()
        t0 = time.perf_counter()
        try:
            fc = online.step(t, *sample)
        except OnlineInputError:
            tally.latency_s[s] = time.perf_counter() - t0
            tally.rejected += 1
        except Exception as exc:  # noqa: BLE001 - what the soak counts
            tally.latency_s[s] = time.perf_counter() - t0
            tally.exceptions += 1
            if len(tally.exception_examples) < 5:
                tally.exception_examples.append(f"{type(exc).__name__}: {exc}")
        else:
            tally.latency_s[s] = time.perf_counter() - t0
            if not (np.all(np.isfinite(fc.horizon)) and np.all(np.isfinite(fc.reference))):
                tally.non_finite += 1
            if fc.source == "fallback":
                tally.fallbacks += 1
            if self.pending_recovery and fc.source == "model" and fault is None:
                self._recovered(self.pending_recovery - 1)
        if fault is not None and (
            (fault in RECOVERY_FAULTS and ready_before) or self.pending_recovery is not None
        ):
            # Measured from the last fault: one that lands during a recovery restarts it.
            self.pending_recovery, self.pending_fault = 0, fault
        tally.time_rejections = online.clock.rejections
        tally.time_resets = online.clock.resets
        # A rejected stamp (backwards, absurd, ...) does not move the stream's clock.
        self.t_clock = (t if fault not in _CLOCK_KEPT else self.t_clock) + 0.008
        self.i_ep += 1
        self.s += 1

    def _recovered(self, steps: int) -> None:
        tally, fault = self.tally, self.pending_fault or "?"
        tally.recovery_max_steps = max(tally.recovery_max_steps, steps)
        tally.recovery_by_fault[fault] = max(tally.recovery_by_fault.get(fault, 0), steps)
        self.pending_recovery = self.pending_fault = None


def interleave(streams: list[FaultStream], rng: np.random.Generator) -> None:
    """Advance every stream one step at a time, in a random order at each step.

    All streams must have the same number of steps. Interleaving puts their latencies
    under the same load (other processes, CPU frequency, cache state), and the random
    order keeps one stream from always running right after the other.
    """
    steps = streams[0].tally.steps
    if any(st.tally.steps != steps for st in streams):
        raise ValueError("interleave: every stream must have the same number of steps")
    order = np.arange(len(streams))
    for _ in range(steps):
        rng.shuffle(order)
        for j in order:
            streams[j].step()


def run_server(steps: int, rng: np.random.Generator, fault_rate: float, port: int) -> dict:
    """Fault-injected requests to a server on loopback; is it still alive at the end?"""
    server = start_tiny_server(port, "phri-soak-")
    time.sleep(0.5)
    out = {"messages": 0, "no_reply": 0, "error_replies": 0, "garbage": 0, "alive": False}
    out["internal_errors"] = 0  # INTERNAL replies: a fault the server did not name
    client = Client(server.endpoint, timeout_s=2.0)
    t_clock, i_ep, phase = 0.0, 0, 0.0
    for s in range(steps):
        if s % EPISODE == 0:
            try:
                client.reset()
            except (ServerError, TimeoutError):
                pass
            t_clock, i_ep = 0.0, 0
        x, xd, u_h, ref = motion(i_ep, phase)
        t = t_clock
        frame_garbage = keep_clock = False
        if rng.random() < fault_rate:
            f = int(rng.integers(len(FAULTS) + 1))
            if f == len(FAULTS):
                frame_garbage = True
            elif FAULTS[f] == "nan":
                x = np.array([np.nan, x[1]])
            elif FAULTS[f] == "inf":
                u_h = np.array([np.inf, u_h[1]])
            elif FAULTS[f] == "absurd":
                x = np.array([1e39, x[1]])
            elif FAULTS[f] in ("backwards", "duplicate"):
                t -= 0.5
            elif FAULTS[f] in ("gap", "long_gap"):
                i_ep += 30
                t += 30 * 0.008
            elif FAULTS[f] == "time_absurd":
                t = ABSURD_TIMES[int(rng.integers(len(ABSURD_TIMES)))]
            elif FAULTS[f] == "time_day_once":
                t += 86400.0
            elif FAULTS[f] == "clock_day_jump":
                t_clock += 86400.0
                t = t_clock
            elif FAULTS[f] == "reset_then_absurd":
                try:
                    client.reset()
                except (ServerError, TimeoutError):
                    pass
                t = -1e308
            elif FAULTS[f] == "clock_restart":
                t_clock = t = 0.0
            if f < len(FAULTS) and FAULTS[f] in _CLOCK_KEPT:
                keep_clock = True
        out["messages"] += 1
        try:
            if frame_garbage:
                out["garbage"] += 1
                n = int(rng.integers(0, 64))
                client.request(rng.bytes(n))
            else:
                client.step(t, x, xd, u_h, ref)
        except ServerError as exc:
            out["error_replies"] += 1
            out["internal_errors"] += int(exc.code == wire.ErrorCode.INTERNAL)
        except TimeoutError:
            out["no_reply"] += 1
            client.close()
            client = Client(server.endpoint, timeout_s=2.0)
        except wire.ProtocolError:
            out["error_replies"] += 1
        t_clock = (t_clock if keep_clock else max(t, t_clock)) + 0.008
        i_ep += 1
    try:
        info = client.info()
        out["alive"] = bool(info.get("protocol_version")) and server.thread.is_alive()
    except Exception:  # noqa: BLE001
        out["alive"] = False
    client.close()
    server.close(timeout_s=5)
    if "error" in server.box:
        out["server_error"] = server.box["error"]
    return out


def p99_ms(lat: np.ndarray) -> float:
    """99th percentile of step latencies (ms)."""
    return float(np.percentile(lat, 99) * 1e3)


def p50_ms(lat: np.ndarray) -> float:
    """Median step latency (ms)."""
    return float(np.median(lat) * 1e3)


def run_paired(
    make: Callable[[], OnlinePredictor], steps: int, seed: int, fault_rate: float
) -> tuple[Tally, Tally, Tally]:
    """A faulted stream, a clean stream and a second clean stream (the A/A control), interleaved.

    Each stream has its own :class:`OnlinePredictor` from ``make`` (its own history and,
    for a streaming model, its own cell state); the clean streams draw the same episode
    phases. The control tells how far two identical clean streams' p99 differ under this
    load, i.e. the noise of the faulted/clean ratio.

    Returns:
        ``(faulted, clean, control)`` tallies.
    """
    faulted = FaultStream(make(), steps, np.random.default_rng(seed), fault_rate)
    clean = FaultStream(make(), steps, np.random.default_rng(seed + 100), 0.0)
    control = FaultStream(make(), steps, np.random.default_rng(seed + 100), 0.0)
    interleave([faulted, clean, control], np.random.default_rng(seed + 200))
    return faulted.tally, clean.tally, control.tally


def latency_record(faulted: Tally, clean: Tally, control: Tally) -> dict[str, float]:
    """p50 / p99 of the three interleaved streams and their ratios."""
    rec = {
        "p99_ms": p99_ms(faulted.latency_s),
        "p99_clean_ms": p99_ms(clean.latency_s),
        "p99_control_ms": p99_ms(control.latency_s),
        "p50_ms": p50_ms(faulted.latency_s),
        "p50_clean_ms": p50_ms(clean.latency_s),
        "p50_control_ms": p50_ms(control.latency_s),
    }
    rec["p99_ratio"] = rec["p99_ms"] / rec["p99_clean_ms"]
    rec["p99_control_ratio"] = rec["p99_control_ms"] / rec["p99_clean_ms"]
    return rec


def run_soak(
    steps: int,
    stream_steps: int,
    server_steps: int,
    fault_rate: float,
    seed: int = 0,
    port: int = 5599,
) -> dict[str, Any]:
    """The whole soak: baseline and streaming streams (paired), then the server.

    Args:
        steps: Samples of the constant-velocity streams (>= 1).
        stream_steps: Samples of the tiny streaming LSTM's streams (0: none).
        server_steps: Requests to the server (0: no server).
        fault_rate: Probability of a fault per step, in [0, 1].
        seed: Seeds the streams (``seed``, ``seed + 1``) and the server's faults (``seed + 2``).
        port: TCP port of the server on loopback.

    Returns:
        The record ``{"steps", "non_finite", "exceptions", "fallbacks", "p99_ms",
        "p99_clean_ms", "server", "latency", ...}`` (counts of the faulted streams).
    """
    layout = FeatureLayout()
    t0 = time.perf_counter()
    cv = make_baseline("constant-velocity", layout)  # stateless: one instance for all streams
    faulty, clean, control = run_paired(lambda: OnlinePredictor(cv), steps, seed, fault_rate)
    stream: Tally | None = None
    stream_lat: dict[str, Any] = {}
    if stream_steps:
        # A streaming model keeps its cell state inside, so each stream gets its own copy
        # (same seed, same weights).
        stream, s_clean, s_control = run_paired(
            lambda: OnlinePredictor(tiny_streaming(layout)),
            stream_steps,
            seed + 1,
            fault_rate,
        )
        stream_lat = latency_record(stream, s_clean, s_control)
    server = (
        run_server(server_steps, np.random.default_rng(seed + 2), fault_rate, port)
        if server_steps
        else {"messages": 0, "no_reply": 0, "alive": False}
    )
    streams = [faulty] + ([stream] if stream is not None else [])
    lat = latency_record(faulty, clean, control)
    record: dict[str, Any] = {
        "steps": sum(st.steps for st in streams),
        "non_finite": sum(st.non_finite for st in streams),
        "exceptions": sum(st.exceptions for st in streams),
        "fallbacks": sum(st.fallbacks for st in streams),
        "p99_ms": lat["p99_ms"],
        "p99_clean_ms": lat["p99_clean_ms"],
        "server": server,
        "latency": lat,
        "clean_streams": {
            "steps": clean.steps + control.steps,
            "non_finite": clean.non_finite + control.non_finite,
            "exceptions": clean.exceptions + control.exceptions,
        },
        "rejected": sum(st.rejected for st in streams),
        "faults": {f: sum(st.faults[f] for st in streams) for f in FAULTS},
        "recovery_max_steps": max(st.recovery_max_steps for st in streams),
        "recovery_by_fault": {
            f: max(st.recovery_by_fault.get(f, 0) for st in streams)
            for f in RECOVERY_FAULTS
            if any(f in st.recovery_by_fault for st in streams)
        },
        "time_rejections": sum(st.time_rejections for st in streams),
        "time_resets": sum(st.time_resets for st in streams),
        "window": layout.window,
        "exception_examples": [e for st in streams for e in st.exception_examples],
        "streaming": {
            "steps": stream.steps if stream else 0,
            "non_finite": stream.non_finite if stream else 0,
            "exceptions": stream.exceptions if stream else 0,
            "fallbacks": stream.fallbacks if stream else 0,
            "recovery_max_steps": stream.recovery_max_steps if stream else 0,
            "latency": stream_lat,
        },
        "config": {
            "predictor": "constant-velocity (OnlinePredictor), tiny streaming LSTM",
            "interleaved": "faulted, clean and control streams, random order at each step",
            "fault_rate": fault_rate,
            "seed": seed,
            "stream_steps": stream_steps,
            "server_steps": server_steps,
            "torch_threads": torch.get_num_threads(),
        },
        "wall_s": time.perf_counter() - t0,
    }
    record["p99_ratio"] = lat["p99_ratio"]
    return record
