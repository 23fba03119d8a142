"""Fuzzing ``serve --controller``: is every effort finite and bounded, every message answered?

The protocol of ``bench/server_fuzz.py`` and of ``tests/runtime/test_server_fuzz.py``
(:func:`run_server_fuzz`). For each controller a real server
(:func:`phri_intent.runtime.server.serve` on loopback TCP, its own thread) serves a tiny
streaming LSTM (random weights, the
checkpoint of :func:`phri_intent.experiment.protocols.soak.tiny_streaming`), and one client sends,
in one random order, ``valid`` valid samples (a smooth planar motion sampled every 8 ms,
:func:`phri_intent.experiment.protocols.soak.motion`, with the robot's reference ahead on half of
them, episodes of :data:`EPISODE` samples ended by a RESET) and ``fuzzed`` fuzzed
messages (:data:`FUZZ_KINDS`, drawn uniformly):

* a value of the sample (x, xd, u_h, x_ref_r or ref_future) set to NaN, +-inf, 1e39,
  +-1e308, 1e6 or a denormal;
* in :data:`EXTREME_SHARE` of the fuzzed slots, a burst of :data:`EXTREME_BURST` extreme
  but plausible samples (positions near the 3 m limit, the reference on the other side,
  velocities near 2 m/s; each counted as a fuzzed message): accepted, and the
  controller's effort beyond the guard's bounds, which must scale it;
* a time of NaN, inf, +-1e308, 1e300, a day ahead, half a second back or the last one again;
* a structural fault: random bytes, a truncated frame, a bad magic or version, another
  dof, a wrong number of ``ref_future`` rows, an unknown type, random flags;
* a RESET or an INFO in the middle of an episode.

Every sample asks for the controller's effort (SAMPLE flag bit 1). Each reply is checked:
an effort (in a FORECAST, or the safe effort in an ERROR) must be finite, within the
guard's force bound and, since the last effort the client got (zero after a RESET),
within its rate bound; a valid sample must get one. Counted per controller: ``messages``,
``valid``, ``fuzzed``, ``unanswered`` (no reply within the timeout), ``efforts``,
``non_finite``, ``out_of_bound`` (magnitude or rate), ``missing_effort`` (a valid sample
without one), ``effort_safe``, ``effort_limited``, error replies by code and the largest
effort and step seen.
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from phri_intent.control import CONTROLLERS
from phri_intent.control.guard import DEFAULT_GUARD, EffortGuardConfig
from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.protocols.soak import motion, start_tiny_server
from phri_intent.runtime import protocol as wire
from phri_intent.runtime.client import Client

#: Samples per episode of the valid stream (a RESET between episodes).
EPISODE = 1000
#: Kinds of fuzzed message.
FUZZ_KINDS = ("value", "ref_future", "extreme", "time", "structure", "control")
#: Share of fuzzed slots that send a burst of extreme samples, and the burst's length.
EXTREME_SHARE, EXTREME_BURST = 0.02, 40
#: Values a fuzzed field takes.
BAD_VALUES = (np.nan, np.inf, -np.inf, 1e39, 1e308, -1e308, 1e6, 5e-324)
#: Times a fuzzed sample takes (callables of the last valid time).
BAD_TIMES = ("nan", "inf", "1e308", "-1e308", "1e300", "day", "back", "same")
#: Relative slack on the bounds (the guard's scaling is exact to rounding).
SLACK = 1e-9


@dataclass
class FuzzTally:
    """What one controller's server did with the fuzz (see the module docstring)."""

    controller: str
    messages: int = 0
    valid: int = 0
    fuzzed: int = 0
    unanswered: int = 0
    efforts: int = 0
    non_finite: int = 0
    out_of_bound: int = 0
    missing_effort: int = 0
    effort_safe: int = 0
    effort_limited: int = 0
    max_abs_effort_n: float = 0.0
    max_abs_step_n: float = 0.0
    errors: dict[str, int] = field(default_factory=dict)
    kinds: dict[str, int] = field(default_factory=lambda: dict.fromkeys(FUZZ_KINDS, 0))
    examples: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """The tally as a JSON-ready dict."""
        return dict(self.__dict__)


class _Stream:
    """The valid motion: the next sample, and RESETs between episodes."""

    def __init__(self, layout: FeatureLayout, rng: np.random.Generator) -> None:
        self.layout, self.rng = layout, rng
        self.i, self.t, self.phase = 0, 0.0, 0.0

    def next(self) -> tuple[float, tuple[np.ndarray, ...], np.ndarray | None]:
        x, xd, u_h, ref = motion(self.i, self.phase)
        n = self.layout.horizon
        ahead = None
        if self.rng.random() < 0.5:
            ahead = np.stack([motion(self.i + j, self.phase)[3] for j in range(1, n + 1)])
        t = self.t
        self.i += 1
        self.t += self.layout.dt
        return t, (x, xd, u_h, ref), ahead

    def restart(self) -> None:
        self.i, self.t = 0, 0.0
        self.phase = float(self.rng.uniform(0, 6.28))


def _fuzzed(stream: _Stream, rng: np.random.Generator, seq: int) -> tuple[str, bytes, bool]:
    """One fuzzed frame: (kind, frame, whether it is a SAMPLE of the right dof)."""
    kinds = [k for k in FUZZ_KINDS if k != "extreme"]  # bursts: see fuzz_one
    kind = kinds[int(rng.integers(len(kinds)))]
    d, n = stream.layout.dof, stream.layout.horizon
    ahead = np.stack([motion(stream.i + j, stream.phase)[3] for j in range(1, n + 1)])
    if kind in ("value", "ref_future"):  # a sample of the motion (its time moves on)
        t, parts, _ = stream.next()
    else:  # the next sample's values, but not its time
        t, parts = stream.t, motion(stream.i, stream.phase)
    x, xd, u_h, ref = (a.copy() for a in parts)
    bad = BAD_VALUES[int(rng.integers(len(BAD_VALUES)))]
    if kind == "value":
        arr = (x, xd, u_h, ref)[int(rng.integers(4))]
        arr[int(rng.integers(d))] = bad
    elif kind == "ref_future":
        ahead[int(rng.integers(n)), int(rng.integers(d))] = bad
    elif kind == "time":
        which = BAD_TIMES[int(rng.integers(len(BAD_TIMES)))]
        last = stream.t - stream.layout.dt
        t = {
            "nan": np.nan,
            "inf": np.inf,
            "1e308": 1e308,
            "-1e308": -1e308,
            "1e300": 1e300,
            "day": last + 86400.0,
            "back": last - 0.5,
            "same": last,
        }[which]
    if kind in ("value", "ref_future", "time"):
        frame = wire.encode_sample(seq, t, x, xd, u_h, ref, ahead, want_effort=True)
        return kind, frame, True
    if kind == "control":
        if rng.random() < 0.5:
            return kind, wire.encode_reset(seq, d), False
        return kind, wire.encode_info(seq), False
    good = wire.encode_sample(seq, t, x, xd, u_h, ref, ahead, want_effort=True)
    fault = int(rng.integers(7))
    if fault == 0:
        frame = rng.bytes(int(rng.integers(0, 200)))
    elif fault == 1:
        frame = good[: int(rng.integers(0, len(good)))]
    elif fault == 2:
        frame = b"XXXX" + good[4:]
    elif fault == 3:
        frame = good[:4] + bytes([int(rng.integers(2, 256))]) + good[5:]
    elif fault == 4:
        frame = good[:6] + bytes([d + 1 + int(rng.integers(5))]) + good[7:]
    elif fault == 5:
        frame = good[:12] + struct.pack("<H", 3) + good[14:]
    else:
        frame = good[:5] + bytes([int(rng.integers(4, 0x80))]) + good[6:]
        if rng.random() < 0.5:  # random flags on a SAMPLE instead
            frame = good[:7] + bytes([int(rng.integers(256))]) + good[8:]
    return kind, frame, False


def _extreme(stream: _Stream, rng: np.random.Generator, seq: int, side: np.ndarray) -> bytes:
    """One sample of an extreme burst: plausible, far from its reference (time moves on)."""
    d, n = stream.layout.dof, stream.layout.horizon
    t, _, _ = stream.next()
    x = 2.9 * side
    ref = -2.9 * side
    xd = rng.uniform(-1.9, 1.9, size=d)
    u_h = rng.uniform(-250.0, 250.0, size=d)
    return wire.encode_sample(seq, t, x, xd, u_h, ref, np.repeat(ref[None], n, 0), want_effort=True)


class _Checker:
    """Checks every effort against the guard's bounds, as the robot would see them."""

    def __init__(self, tally: FuzzTally, guard: EffortGuardConfig, dof: int) -> None:
        self.tally, self.guard, self.dof = tally, guard, dof
        self.prev = np.zeros(dof)

    def effort(self, u: np.ndarray, what: str) -> None:
        tl, g = self.tally, self.guard
        tl.efforts += 1
        if u.shape != (self.dof,) or not np.all(np.isfinite(u)):
            tl.non_finite += 1
            self._example(f"{what}: effort {u.tolist()}")
            return
        peak = float(np.abs(u).max())
        step = float(np.abs(u - self.prev).max())
        tl.max_abs_effort_n = max(tl.max_abs_effort_n, peak)
        tl.max_abs_step_n = max(tl.max_abs_step_n, step)
        if peak > g.max_force_n * (1 + SLACK) or step > g.max_force_step_n * (1 + SLACK):
            tl.out_of_bound += 1
            self._example(f"{what}: effort {u.tolist()} (peak {peak:.6g}, step {step:.6g})")
        self.prev = u

    def _example(self, text: str) -> None:
        if len(self.tally.examples) < 10:
            self.tally.examples.append(text)


def _check_reply(
    reply: bytes, checker: _Checker, tally: FuzzTally, expect_effort: bool, what: str
) -> None:
    h = wire.decode_header(reply)
    effort: np.ndarray | None = None
    if h.type == wire.MsgType.FORECAST:
        msg = wire.decode_forecast(reply)
        effort = msg.effort
        tally.effort_safe += int(msg.effort_safe)
        tally.effort_limited += int(msg.effort_limited)
        if not np.all(np.isfinite(msg.horizon)):
            checker._example(f"{what}: non-finite forecast")
            tally.non_finite += 1
    elif h.type == wire.MsgType.ERROR:
        code, _ = wire.decode_error(reply)
        name = code.name if isinstance(code, wire.ErrorCode) else str(code)
        tally.errors[name] = tally.errors.get(name, 0) + 1
        effort = wire.decode_error_effort(reply)
        tally.effort_safe += int(effort is not None)
    elif h.type == wire.MsgType.OK:
        checker.prev = np.zeros(checker.dof)  # a RESET: the guard starts from rest
    if effort is not None:
        checker.effort(effort, what)
    elif expect_effort:
        tally.missing_effort += 1
        checker._example(f"{what}: no effort in a {h.type} reply")


def fuzz_one(
    controller: str,
    *,
    valid: int,
    fuzzed: int,
    seed: int = 0,
    port: int = 5620,
    guard: EffortGuardConfig | None = None,
    timeout_s: float = 5.0,
) -> FuzzTally:
    """Fuzz one ``serve --controller CONTROLLER`` (see the module docstring).

    Args:
        controller: A registered controller name.
        valid: Valid samples to send (>= 0).
        fuzzed: Fuzzed messages to send (>= 0).
        seed: Seeds the order, the motion and the faults.
        port: TCP port of the server on loopback.
        guard: The server's guard bounds (None: the defaults); the checks use the same.
        timeout_s: How long a reply may take before it counts as unanswered.

    Returns:
        The tally.
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {list(CONTROLLERS)}, got {controller!r}")
    if valid < 0 or fuzzed < 0:
        raise ValueError(f"valid and fuzzed must be >= 0, got {valid}, {fuzzed}")
    g = guard or DEFAULT_GUARD
    layout = FeatureLayout()
    server = start_tiny_server(port, "phri-fuzz-", controller=controller, guard=g)
    rng = np.random.default_rng(seed)
    tally = FuzzTally(controller)
    order = np.zeros(valid + fuzzed, dtype=bool)
    order[:fuzzed] = True
    rng.shuffle(order)
    stream = _Stream(layout, rng)
    checker = _Checker(tally, g, layout.dof)
    client = Client(server.endpoint, timeout_s=timeout_s)
    try:
        client.info()  # waits for the start-up
        seq = 0
        for is_fuzz in order:
            if not is_fuzz and stream.i >= EPISODE:
                client.reset()
                stream.restart()
                checker.prev = np.zeros(layout.dof)
            frames: list[tuple[str, bytes, bool]] = []
            if is_fuzz and rng.random() < EXTREME_SHARE:
                side = rng.choice([-1.0, 1.0], size=layout.dof)
                for _ in range(EXTREME_BURST):
                    seq += 1
                    frames.append(("extreme", _extreme(stream, rng, seq, side), True))
            elif is_fuzz:
                seq += 1
                kind, frame, _ = _fuzzed(stream, rng, seq)
                frames.append((kind, frame, False))
            else:
                seq += 1
                t, (x, xd, u_h, ref), ahead = stream.next()
                frame = wire.encode_sample(seq, t, x, xd, u_h, ref, ahead, want_effort=True)
                frames.append(("valid", frame, True))
            for kind, frame, expect in frames:
                if kind == "valid":
                    tally.valid += 1
                else:
                    tally.fuzzed += 1
                    tally.kinds[kind] += 1
                tally.messages += 1
                try:
                    reply = client.request(frame)
                except TimeoutError:
                    tally.unanswered += 1
                    continue
                _check_reply(reply, checker, tally, expect, f"{kind} #{seq}")
    finally:
        client.close()
        server.close(timeout_s=10)
    if "error" in server.box:
        tally.examples.append(f"server: {server.box['error']}")
    return tally


def run_server_fuzz(
    *,
    valid: int,
    fuzzed: int,
    controllers: tuple[str, ...] = CONTROLLERS,
    seed: int = 0,
    port: int = 5620,
) -> dict[str, Any]:
    """:func:`fuzz_one` for every controller (ports ``port``, ``port + 1``, ...).

    Returns:
        ``{"controllers": {name: tally}, "totals": {...}, "guard": bounds, "config": ...}``.
    """
    t0 = time.perf_counter()
    tallies = [
        fuzz_one(c, valid=valid, fuzzed=fuzzed, seed=seed + i, port=port + i)
        for i, c in enumerate(controllers)
    ]
    keys = (
        "messages",
        "valid",
        "fuzzed",
        "unanswered",
        "efforts",
        "non_finite",
        "out_of_bound",
        "missing_effort",
        "effort_safe",
        "effort_limited",
    )
    return {
        "controllers": {t.controller: t.as_dict() for t in tallies},
        "totals": {k: sum(getattr(t, k) for t in tallies) for k in keys},
        "guard": {
            "max_force_n": DEFAULT_GUARD.max_force_n,
            "max_force_step_n": DEFAULT_GUARD.max_force_step_n,
        },
        "config": {
            "valid_per_controller": valid,
            "fuzzed_per_controller": fuzzed,
            "seed": seed,
            "model": "tiny streaming LSTM (random weights, protocols.soak.tiny_streaming)",
            "transport": "tcp://127.0.0.1, one REQ client",
            "episode_samples": EPISODE,
        },
        "wall_s": time.perf_counter() - t0,
    }
