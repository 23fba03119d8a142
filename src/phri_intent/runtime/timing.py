"""Sample times on the online path: the policy, the clock that applies it, the named errors.

:class:`~phri_intent.runtime.online.OnlinePredictor` asks its :class:`SampleClock` about
every sample's time before anything else. Each rejection raises a named :class:`TimeError`
(an :class:`OnlineInputError`; the server answers it with a ``TIME`` error), is counted in
:attr:`SampleClock.rejections`, and never poisons the samples after it:

- a time that is not a finite number within ``|t| <= max_abs_time_s`` (default 1e10 s:
  Unix time stamps fit): :class:`TimeRangeError`, nothing else changes;
- a jump of more than ``max_jump_s`` (default 60 s) forward or backward from the last
  accepted sample: :class:`TimeJumpError`, and the history restarts with the *next* sample
  (counted in :attr:`SampleClock.resets`), so a one-off absurd stamp costs that sample and
  a warm-up, and a clock that really jumped is followed;
- a time more than ``max_back_s`` (default 1 s) before the last accepted one: the clock
  restarted (a client restarted without a RESET): :class:`TimeOrderError`, and the
  history restarts with the next sample (counted in :attr:`SampleClock.resets`);
- a time not after the previous sample's, within ``max_back_s``: :class:`TimeOrderError`,
  the history is kept (a duplicated or late stamp). The clock is taken to have restarted
  too (the history restarts with the next sample) when the next rejected stamp comes
  after this one (rejected stamps that run forward on their own: a clock restarted less
  than ``max_back_s`` after its own start), or at ``max_backwards`` (default 25, 200 ms)
  rejections in a row.

No time value raises anything else (no OverflowError, no poisoned state).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


class OnlineInputError(ValueError):
    """A sample handed to the online path cannot be used (shape, time, first sample)."""


class TimeError(OnlineInputError):
    """A sample's time was rejected (see :class:`TimePolicy`).

    Attributes:
        restarts_history: Whether the history restarts with the next sample.
    """

    def __init__(self, message: str, *, restarts_history: bool = False) -> None:
        super().__init__(message)
        self.restarts_history = restarts_history


class TimeOrderError(TimeError):
    """A sample's time does not come after the previous sample's."""


class TimeRangeError(TimeError):
    """A sample's time is not a finite number within the plausible range."""


class TimeJumpError(TimeError):
    """A sample's time jumps further from the previous sample's than the policy allows."""


@dataclass(frozen=True)
class TimePolicy:
    """Which sample times the online path accepts.

    Attributes:
        max_abs_time_s: Plausible range of a time stamp, ``|t| <= max_abs_time_s`` (s);
            the default 1e10 s covers Unix time stamps until the year 2286.
        max_jump_s: Largest jump from the last accepted sample's time, forward or backward
            (s); a larger one is rejected and the history restarts with the next sample.
        max_back_s: A time more than this before the last accepted one (s) means the
            clock restarted: rejected, and the history restarts with the next sample.
        max_backwards: Rejections in a row of a time not after the last accepted one
            (within ``max_back_s``) after which the clock is taken to have restarted.
    """

    max_abs_time_s: float = 1e10
    max_jump_s: float = 60.0
    max_back_s: float = 1.0
    max_backwards: int = 25

    def __post_init__(self) -> None:
        for name in ("max_abs_time_s", "max_jump_s", "max_back_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not 0 < v < math.inf:
                raise ValueError(f"TimePolicy.{name} must be a finite number > 0 (s), got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.max_jump_s > self.max_abs_time_s:
            raise ValueError(
                f"TimePolicy.max_jump_s ({self.max_jump_s:g} s) must not exceed "
                f"max_abs_time_s ({self.max_abs_time_s:g} s)"
            )
        b = self.max_backwards
        if isinstance(b, bool) or not isinstance(b, int) or b < 1:
            raise ValueError(f"TimePolicy.max_backwards must be an integer >= 1, got {b!r}")


class SampleClock:
    """Applies a :class:`TimePolicy` to a stream of sample times.

    Args:
        policy: The rules (None: the defaults).

    Attributes:
        policy: The rules.
        last: Time of the last accepted sample (s), None at the start or after a restart.
        rejections: Times rejected since construction (each raised a :class:`TimeError`).
        resets: History restarts since construction (a jump, or a clock that restarted).
    """

    def __init__(self, policy: TimePolicy | None = None) -> None:
        if policy is not None and not isinstance(policy, TimePolicy):
            raise ValueError(f"time policy must be a TimePolicy, got {type(policy).__name__}")
        self.policy = policy or TimePolicy()
        self.rejections = 0
        self.resets = 0
        self.reset()

    def reset(self) -> None:
        """A new episode: no last time (the counters are kept)."""
        self.last: float | None = None
        self._backwards = 0  # time-order rejections in a row
        self._rejected_t = math.nan  # the last of them

    def accept(self, t: float) -> None:
        """Record ``t`` as the last accepted sample's time."""
        self.last = t

    def check(self, t: object) -> float:
        """``t`` as a float if the policy accepts it after :attr:`last`.

        Raises:
            TimeRangeError: Not a finite number within ``|t| <= max_abs_time_s``.
            TimeJumpError: More than ``max_jump_s`` from :attr:`last` (then :attr:`last` is
                forgotten and ``restarts_history`` is set).
            TimeOrderError: Not after :attr:`last` (``restarts_history`` set, and
                :attr:`last` forgotten, at the ``max_backwards``-th in a row).
        """
        try:
            tf = float(t)  # type: ignore[arg-type]
        except (TypeError, ValueError, OverflowError) as exc:
            self.rejections += 1
            raise TimeRangeError(f"sample time t must be a number (s), got {t!r}") from exc
        pol = self.policy
        if not (math.isfinite(tf) and abs(tf) <= pol.max_abs_time_s):
            self.rejections += 1
            raise TimeRangeError(
                f"sample time t={tf!r} s is outside the plausible range |t| <= "
                f"{pol.max_abs_time_s:g} s: sample rejected (the history is kept)"
            )
        last = self.last
        if last is None:
            self._backwards = 0
            return tf
        jump = tf - last  # both within max_abs_time_s: finite
        if abs(jump) > pol.max_jump_s:
            self.rejections += 1
            self._restart()
            raise TimeJumpError(
                f"sample time t={tf!r} s jumps {jump:+.6g} s from the previous sample's "
                f"t={last!r} s, more than max_jump_s={pol.max_jump_s:g} s: sample rejected, "
                "the history restarts with the next sample",
                restarts_history=True,
            )
        if jump <= 0:
            self.rejections += 1
            self._backwards += 1
            why = ""
            if -jump > pol.max_back_s:
                why = f"more than max_back_s={pol.max_back_s:g} s back"
            elif self._backwards > 1 and tf > self._rejected_t:
                why = "the rejected stamps run forward on their own"
            elif self._backwards >= pol.max_backwards:
                why = f"{pol.max_backwards} such samples in a row"
            self._rejected_t = tf
            if why:
                self._restart()
            raise TimeOrderError(
                f"time went backwards: sample at t={tf!r} s does not come after the previous "
                f"one at t={last!r} s; call reset() to start a new episode"
                + (
                    f" ({why}: the clock restarted, the history restarts with the next sample)"
                    if why
                    else ""
                ),
                restarts_history=bool(why),
            )
        self._backwards = 0
        return tf

    def _restart(self) -> None:
        self.resets += 1
        self.reset()
