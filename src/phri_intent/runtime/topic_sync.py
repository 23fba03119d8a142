"""Input streams at their own rates, put onto the pose stamps as the log readers do.

ROS-free building blocks of the online paths (both ROS nodes through
:class:`~phri_intent.runtime.ros_core.NodeCore`, and any server that takes per-topic
streams):

* :class:`StampGate`: per stream, which stamps to believe. A message stamped after the
  stream's last accepted one, by at most ``jump_limit_s``, is accepted. An equal stamp is
  a duplicate. Anything else (a stamp that goes back, or jumps forward past the limit) is
  **held, not believed**: one bad stamp must not throw away the history (issue 22: a
  single bad stamp used to reset the node, so it answered with the warm-up fallback for
  the next k = 125 samples; at 5 % faulty messages, always). The held messages are
  dropped as soon as the stream continues from its accepted stamps; only when
  ``confirm`` of them in a row follow each other (consistent stamps) is the jump
  believed, e.g. a bag that loops or a driver restarted with a new clock.
* :class:`TopicBuffer`: the recent messages of one topic (any rate: a 100 Hz sensor, a
  1 kHz one, or one in step with the pose), and its value at a pose stamp by linear
  interpolation between the messages around it, holding the nearest one outside them:
  exactly :func:`~phri_intent.data.alignment.align_onto` (``np.interp``) of the offline
  readers, one stamp at a time. A value is *ready* once a message at or after the stamp
  has arrived (so a stream slower than the pose makes a step wait up to one of its own
  periods, within the caller's timeout); forced before that, it holds the latest value,
  or gives NaN when that is older than ``stale_after_s``.
* :class:`WrenchStream`: ``serve``'s force-sensor stream (WRENCH requests,
  :mod:`phri_intent.runtime.protocol`): a TopicBuffer whose value at a sample's time never
  waits (a request gets its reply at once).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

#: What :meth:`StampGate.check` decided about a stamp.
Verdict = Literal["accept", "duplicate", "held", "switch"]


@dataclass
class Stamped:
    """One message of a stream: its stamp, value and receive time.

    Attributes:
        t: Header stamp (s).
        value: (d,) the mapped values (float64).
        recv: Receive time (s, the caller's clock).
        payload: Anything the caller keeps with it (the pose's extras).
    """

    t: float
    value: np.ndarray
    recv: float
    payload: Any = None


@dataclass
class StampGate:
    """Which stamps of one stream to believe (see the module docstring).

    Args:
        jump_limit_s: Largest step forward (s) between consecutive accepted stamps; the
            node uses ``(max_fill + 1.5) * dt``, past which the online predictor would
            restart its history anyway.
        confirm: Held messages in a row, with consistent stamps, that make a jump
            believed (>= 1).
    """

    jump_limit_s: float
    confirm: int = 3
    last_t: float | None = None
    held: list[Stamped] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.jump_limit_s > 0:
            raise ValueError(f"jump_limit_s must be > 0 s, got {self.jump_limit_s!r}")
        if self.confirm < 1:
            raise ValueError(f"confirm must be >= 1 message, got {self.confirm!r}")

    def _follows(self, t: float, last: float) -> bool:
        return 0.0 < t - last <= self.jump_limit_s

    def check(self, msg: Stamped) -> tuple[Verdict, list[Stamped]]:
        """Decide about ``msg``.

        Returns:
            ``("accept", dropped)``: use it; ``dropped`` are held messages now known to
            be bad (drop them, count them). ``("duplicate", [])``: the same stamp again.
            ``("held", dropped)``: kept aside, not used (yet); ``dropped`` are earlier
            held messages it does not follow (bad: drop and count them).
            ``("switch", run)``: the jump is believed; ``run`` are the held messages and
            ``msg``, in order: the stream starts again from them.
        """
        if self.last_t is None or self._follows(msg.t, self.last_t):
            accepted_drop, self.held = self.held, []
            self.last_t = msg.t
            return "accept", accepted_drop
        if msg.t == self.last_t:
            return "duplicate", []
        if self.held and msg.t == self.held[-1].t:
            return "duplicate", []
        dropped: list[Stamped] = []
        if self.held and self._follows(msg.t, self.held[-1].t):
            self.held.append(msg)
        else:
            dropped, self.held = self.held, [msg]
        if len(self.held) >= self.confirm:
            run, self.held = self.held, []
            self.last_t = run[-1].t
            return "switch", run
        return "held", dropped

    def reset(self, last_t: float | None = None) -> None:
        """Forget the held messages; start from ``last_t`` (None: accept any next stamp)."""
        self.held = []
        self.last_t = last_t


class TopicBuffer:
    """Recent messages of one topic and its value at a pose stamp (see the module).

    Args:
        name: The topic, for the notes.
        dof: Values per message.
        history: Most messages kept (a memory bound; :meth:`prune` keeps it short).
    """

    def __init__(self, name: str, dof: int, history: int = 1000) -> None:
        self.name = name
        self.dof = dof
        self.messages: deque[Stamped] = deque(maxlen=history)

    def __bool__(self) -> bool:
        return bool(self.messages)

    def push(self, msg: Stamped) -> None:
        """Append a message stamped after the newest (the caller's gate checked that)."""
        self.messages.append(msg)

    def replace(self, run: list[Stamped]) -> None:
        """Start again from ``run`` (a switch of the stream's timeline)."""
        self.messages.clear()
        self.messages.extend(run)

    def value_at(
        self, t: float, *, force: bool, stale_after_s: float
    ) -> tuple[bool, np.ndarray | None, str]:
        """The topic's value at stamp ``t``.

        Args:
            t: The pose stamp (s).
            force: Do not wait for a message at or after ``t``.
            stale_after_s: With ``force``, a latest message older than this gives NaN.

        Returns:
            ``(ready, value, note)``: ``ready`` False (value None) while a message at or
            after ``t`` may still come; otherwise the (d,) value and a note ('' when the
            value is the readers' interpolation).
        """
        hist = self.messages
        nan = np.full(self.dof, np.nan)
        if not hist:
            return (True, nan, f"no message yet on {self.name}") if force else (False, None, "")
        newest = hist[-1]
        if newest.t < t:
            if not force:
                return False, None, ""
            if t - newest.t > stale_after_s:
                return (
                    True,
                    nan,
                    f"{self.name} stale: last stamp {1e3 * (t - newest.t):.0f} ms before the "
                    f"pose (> stale_after_s={stale_after_s} s)",
                )
            return True, newest.value.copy(), f"{self.name} late: latest value held"
        prev: Stamped | None = None
        for m in hist:
            if m.t == t:
                return True, m.value.copy(), ""
            if m.t > t:
                if prev is None:
                    return True, m.value.copy(), ""  # before the first message: hold it
                return True, _interp(t, prev, m), ""
            prev = m
        return True, newest.value.copy(), ""  # unreachable: newest.t >= t

    def prune(self, t: float) -> None:
        """Drop messages no later stamp than ``t`` needs (keep the last one at or before)."""
        hist = self.messages
        while len(hist) >= 2 and hist[1].t <= t:
            hist.popleft()


class WrenchStream:
    """A force sensor's samples at its own rate, put onto the sample times (``serve``).

    Args:
        dof: Axes per sample.
        stale_after_s: The latest sample older than this at a sample's time gives NaN
            (the online predictor's counted fallback), as a silent wrench topic does in
            the ROS nodes.
        history: Most samples kept.
    """

    def __init__(self, dof: int, *, stale_after_s: float = 0.05, history: int = 1000) -> None:
        if not stale_after_s > 0:
            raise ValueError(f"stale_after_s must be > 0 s, got {stale_after_s!r}")
        self.buffer = TopicBuffer("the WRENCH stream", dof, history)
        self.stale_after_s = stale_after_s
        self.accepted = 0
        self.dropped = 0

    def push(self, t: np.ndarray, u_h: np.ndarray) -> str:
        """Take samples ``t`` (n,) s, ``u_h`` (n, dof) N; '' or why some were dropped.

        A sample with a non-finite value, or a stamp not after the last accepted one, is
        dropped and counted (``dropped``); the others are kept.
        """
        bad = []
        hist = self.buffer.messages
        for ti, ui in zip(t, u_h, strict=True):
            last = hist[-1].t if hist else -np.inf
            if not (np.isfinite(ti) and np.all(np.isfinite(ui))) or ti <= last:
                bad.append(float(ti))
                continue
            self.buffer.push(Stamped(float(ti), np.array(ui, dtype=np.float64), 0.0))
        self.accepted += len(t) - len(bad)
        self.dropped += len(bad)
        if not bad:
            return ""
        return (
            f"{len(bad)} WRENCH sample(s) dropped (not finite, or a stamp not after the "
            f"last one: {', '.join(f'{x:.4f}' for x in bad[:3])} s)"
        )

    def value_at(self, t: float) -> tuple[np.ndarray, str]:
        """(dof,) u_h at sample time ``t`` (interpolated, held or NaN) and a note ('')."""
        _, value, note = self.buffer.value_at(t, force=True, stale_after_s=self.stale_after_s)
        self.buffer.prune(t)
        assert value is not None
        return value, note

    def reset(self) -> None:
        """Forget the samples (a new episode)."""
        self.buffer.replace([])


def _interp(t: float, a: Stamped, b: Stamped) -> np.ndarray:
    """np.interp between two messages: the readers' arithmetic, so values agree bit for bit."""
    ts = np.array([a.t, b.t])
    return np.array([np.interp(t, ts, [x, y]) for x, y in zip(a.value, b.value, strict=True)])


__all__ = ["StampGate", "Stamped", "TopicBuffer", "Verdict", "WrenchStream"]
