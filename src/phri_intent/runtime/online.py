"""Online use of a predictor in the 8 ms control loop: one sample in, one forecast out.

:class:`OnlinePredictor` keeps the last k samples itself in a ring buffer (O(1) per
sample), so the controller only hands it the current measurement. It never returns a
non-finite forecast: whenever the learned model cannot be used (too little history, a
non-finite input, a non-finite output) it returns a baseline forecast and says why in
:attr:`Forecast.reason`.

Timing policy (the windows the model was trained on are indexed by sample, with the real
logs' timing jitter left in, see :mod:`phri_intent.data.windows`):

* A gap up to ``gap_factor * dt`` (default 1.5 dt = 12 ms) is ordinary jitter: the sample
  is appended as it is.
* A longer gap means samples were lost. The ``m = round(gap / dt) - 1`` missing samples
  are filled by linear interpolation between the last sample and the new one (every
  feature group, including the velocity and force channels), so the window again spans
  about k * dt seconds. The forecast says so in ``reason`` and in ``filled``.
* A gap longer than ``max_fill`` samples makes the history too stale to trust: the
  buffer is cleared and the predictor warms up again (baseline forecasts meanwhile).
* Times are checked per sample by :attr:`OnlinePredictor.clock`
  (:mod:`phri_intent.runtime.timing`: a time out of range, a jump past ``max_jump_s``
  or a time going backwards raises a named :class:`TimeError`; a jump or a restarted
  clock restarts the history with the next sample), so no time value poisons the
  samples after it. Call :meth:`OnlinePredictor.reset` between episodes.

Plausibility (:mod:`phri_intent.data.plausibility`, the same limits the readers apply):
a sample outside the limits (a position of 1e39 m, finite in float64 but infinite in the
float32 buffer; a force of 1e6 N) is dropped like a non-finite one, so it never reaches
the window or a streaming model's state, and the forecast says so in ``reason``. A model
forecast outside the position limits is replaced by the fallback's. Should a streaming
model's output turn non-finite anyway, its state is rebuilt from the buffered window (one
window of cell updates), so one bad step cannot poison the following ones. A ``ref_future``
that is not finite or holds a position beyond the limits drops the sample the same way.
:attr:`Forecast.accepted` says whether the sample entered the history: only such a sample
may reach a controller (:mod:`phri_intent.runtime.assist`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from phri_intent.data.layout import FeatureLayout
from phri_intent.data.plausibility import DEFAULT_LIMITS, PlausibilityLimits
from phri_intent.predict.base import REFERENCE_INDEX, Predictor
from phri_intent.predict.baselines import make_baseline
from phri_intent.runtime.timing import (
    OnlineInputError,
    SampleClock,
    TimeError,
    TimeJumpError,
    TimeOrderError,
    TimePolicy,
    TimeRangeError,
)

__all__ = [
    "INPUT_FIELDS",
    "Forecast",
    "OnlineInputError",
    "OnlinePredictor",
    "TimeError",
    "TimeJumpError",
    "TimeOrderError",
    "TimePolicy",
    "TimeRangeError",
]

Source = Literal["model", "fallback"]

#: Names of the per-sample input groups, in feature order.
INPUT_FIELDS: tuple[str, ...] = ("x", "xd", "u_h", "x_ref_r")


@dataclass(frozen=True, eq=False)
class Forecast:
    """One online forecast.

    Attributes:
        horizon: (N, dof) predicted positions x_{T+1..T+N} (m), always finite.
        reference: (dof,) the point handed to the controller: ``horizon[reference_index]``
            (the paper takes the 20th point, index 19).
        source: ``"model"`` when the learned predictor made it, ``"fallback"`` when the
            baseline did.
        reason: Why the fallback was used, or a note on a model forecast (e.g. missing
            samples filled in); None when there is nothing to say.
        latency_s: Wall time spent in :meth:`OnlinePredictor.step` (s).
        t: Time of the sample the forecast was made at (s).
        filled: Number of missing samples filled in by interpolation before this one.
        accepted: Whether the sample passed the checks and entered the history (False:
            dropped as non-finite or implausible; it must not reach a controller).
    """

    horizon: np.ndarray
    reference: np.ndarray
    source: Source
    reason: str | None
    latency_s: float
    t: float
    filled: int = 0
    accepted: bool = True


def _is_streaming(predictor: object) -> bool:
    """True for predictors with the stateful ``reset(batch)`` / ``step(features_t)`` API."""
    return callable(getattr(predictor, "step", None)) and callable(
        getattr(predictor, "reset", None)
    )


class OnlinePredictor:
    """Feeds a :class:`~phri_intent.predict.base.Predictor` one sample at a time.

    A window predictor is called on the last k samples at every step. A streaming
    predictor (one with ``reset(batch)`` and ``step(features_t)``, e.g.
    :class:`phri_intent.predict.streaming.StreamingPredictor`) gets one cell update per
    sample instead. In both cases the first k - 1 samples get the fallback forecast
    (``reason="warming up ..."``), so both see the same history before they speak.

    Args:
        predictor: The model (or a baseline) to run.
        fallback: Name of the baseline (``hold``, ``constant-velocity``, ``nominal``,
            ``constant-acceleration``, ``impedance``: any of
            :data:`phri_intent.predict.baselines.BASELINES`) used
            when the model cannot be; ``nominal`` needs ``ref_future`` at every step.
        reference_index: Index into the horizon of the point returned as
            :attr:`Forecast.reference` (0-based; the paper's 20th point is 19).
        gap_factor: A gap between samples above ``gap_factor * dt`` counts as missing
            samples (see the module docstring).
        max_fill: Most missing samples filled by interpolation; a longer gap restarts the
            warm-up.
        limits: Plausibility limits of the samples and forecasts (default
            :data:`phri_intent.data.plausibility.DEFAULT_LIMITS`): per axis, positions
            (x, x_ref_r) up to ``max_position_m``, velocities up to ``max_speed_m_s``,
            forces up to ``max_force_n``.
        time_policy: Which sample times are accepted (default :class:`TimePolicy`).

    Attributes:
        clock: Checks the sample times; its counters ``rejections`` (samples whose time was
            rejected, each with a :class:`TimeError`) and ``resets`` (history restarts after
            a time jump or a restarted clock) are cumulative.
        stream_rebuilds: Times the streaming model's state was rebuilt.
        dropped: Samples dropped as non-finite or implausible (a fallback forecast each).

    Raises:
        ValueError: Unknown fallback or an index outside the horizon.
    """

    def __init__(
        self,
        predictor: Predictor,
        *,
        fallback: str = "constant-velocity",
        reference_index: int = REFERENCE_INDEX,
        gap_factor: float = 1.5,
        max_fill: int = 25,
        limits: PlausibilityLimits | None = None,
        time_policy: TimePolicy | None = None,
    ) -> None:
        layout = predictor.layout
        if not 0 <= reference_index < layout.horizon:
            raise ValueError(
                f"reference_index must be in [0, N) = [0, {layout.horizon}), got {reference_index}"
            )
        if not gap_factor > 1.0:
            raise ValueError(f"gap_factor must be > 1 (a multiple of dt), got {gap_factor}")
        if max_fill < 0:
            raise ValueError(f"max_fill must be >= 0 samples, got {max_fill}")
        self.predictor = predictor
        self.layout: FeatureLayout = layout
        self.fallback_name = fallback
        self.fallback: Predictor = make_baseline(fallback, layout)
        self.reference_index = reference_index
        self.gap_factor = gap_factor
        self.max_fill = max_fill
        self.streaming = _is_streaming(predictor)
        self.limits = limits or DEFAULT_LIMITS
        self.clock = SampleClock(time_policy)
        lim = self.limits.sample_limits(layout.dof)
        # (4*dof,) per-feature magnitude limits in feature order [x, xd, u_h, x_ref_r].
        self._sample_max = np.concatenate([lim["x"], lim["xd"], lim["u_h"], lim["x_ref_r"]])
        self._position_max = float(self.limits.max_position_m)
        self.stream_rebuilds = 0
        self.dropped = 0
        k, f = layout.window, layout.n_features
        # Every sample is written twice (at i and i + k), so the last k samples are always
        # the contiguous slice buf[i + 1 : i + 1 + k]: O(1) per sample, no copy.
        self._buf = np.zeros((2 * k, f), dtype=np.float32)
        self._last = np.zeros(f, dtype=np.float64)  # last accepted sample, full precision
        self._stream_out: np.ndarray | None = None
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget all history (call between episodes)."""
        self._count = 0  # samples in the buffer since the last (re)start
        self.clock.reset()
        if self.streaming:
            self.predictor.reset(1)  # type: ignore[attr-defined]
            self._stream_out = None

    @property
    def n_samples(self) -> int:
        """Samples pushed since the last reset or history restart (filled-in ones included)."""
        return self._count

    @property
    def ready(self) -> bool:
        """True once k samples are buffered and the model is used."""
        return self._count >= self.layout.window

    def window(self) -> np.ndarray:
        """The current input window, (k, 4*dof) float32 (the oldest sample repeated before k).

        Returns:
            A copy, safe to keep.
        """
        return self._window_view().copy()

    def _window_view(self) -> np.ndarray:
        k = self.layout.window
        if self._count >= k:
            i = (self._count - 1) % k
            return self._buf[i + 1 : i + 1 + k]
        if self._count == 0:
            raise OnlineInputError("no sample yet: call step() first")
        rows = self._buf[: self._count]  # before k samples the buffer is filled in order
        pad = np.repeat(rows[:1], k - self._count, axis=0)
        return np.concatenate([pad, rows])

    def _push(self, s: np.ndarray) -> None:
        k = self.layout.window
        i = self._count % k
        s32 = s.astype(np.float32)
        self._buf[i] = s32
        self._buf[i + k] = s32
        self._last[:] = s
        self._count += 1
        if self.streaming:
            out = self.predictor.step(s32[None, :])  # type: ignore[attr-defined]
            self._stream_out = np.asarray(out)

    # ------------------------------------------------------------------ step
    def _check(self, name: str, a: object, shape: tuple[int, ...]) -> np.ndarray:
        arr = np.asarray(a, dtype=np.float64)
        if arr.shape != shape:
            raise OnlineInputError(
                f"field {name!r} must have shape {shape} for dof={self.layout.dof}, got {arr.shape}"
            )
        return arr

    def step(
        self,
        t: float,
        x: np.ndarray,
        xd: np.ndarray,
        u_h: np.ndarray,
        x_ref_r: np.ndarray,
        ref_future: np.ndarray | None = None,
    ) -> Forecast:
        """Take the sample at time ``t`` and forecast the next N positions.

        Args:
            t: Sample time (s); must come after the previous sample's (:class:`TimePolicy`).
            x: (dof,) tip position (m).
            xd: (dof,) tip velocity (m/s).
            u_h: (dof,) human force (N).
            x_ref_r: (dof,) nominal robot reference (m).
            ref_future: (N, dof) nominal reference at T+1..T+N (m), if the robot plans
                it; only the ``nominal`` predictor / fallback reads it.

        Returns:
            The forecast; never non-finite.

        Raises:
            OnlineInputError: Wrong shapes, or a first sample that is not finite or not
                plausible.
            TimeError: The time was rejected (:class:`TimeRangeError`,
                :class:`TimeJumpError`, :class:`TimeOrderError`; see :class:`TimePolicy`).
        """
        t0 = time.perf_counter()
        d, n = self.layout.dof, self.layout.horizon
        t = self._check_time(t)
        parts = [
            self._check(name, v, (d,))
            for name, v in zip(INPUT_FIELDS, (x, xd, u_h, x_ref_r), strict=True)
        ]
        ref = None if ref_future is None else self._check("ref_future", ref_future, (n, d))
        s = np.concatenate(parts)
        finite = np.isfinite(s)
        notes: list[str] = []
        filled = 0
        if ref is not None:
            bad_ref = self._bad_ref_future(ref, t)
            if bad_ref is not None:
                if self._count == 0:
                    raise OnlineInputError(
                        f"{bad_ref}, and there is no earlier plausible sample to forecast from"
                    )
                self.dropped += 1
                return self._finish(t0, t, None, "fallback", bad_ref, 0, accepted=False)
        if not finite.all():
            bad = [
                f"{name}[{j}]={float(parts[g][j])}"
                for g, name in enumerate(INPUT_FIELDS)
                for j in range(d)
                if not finite[g * d + j]
            ]
            # The sample is dropped (it would poison the next k windows); the next finite
            # sample fills it in by interpolation like any lost sample.
            reason = f"non-finite input {', '.join(bad)} at t={t:.4f} s: sample dropped"
            if self._count == 0:
                raise OnlineInputError(
                    f"{reason}, and there is no earlier finite sample to forecast from"
                )
            self.dropped += 1
            return self._finish(t0, t, ref, "fallback", reason, 0, accepted=False)
        over = np.abs(s) > self._sample_max
        if over.any():
            bad = [
                f"{name}[{j}]={float(parts[g][j]):.6g}"
                for g, name in enumerate(INPUT_FIELDS)
                for j in range(d)
                if over[g * d + j]
            ]
            # Finite in float64 but beyond what the arm can do (and maybe inf in the
            # float32 window): dropped like a non-finite sample, so it never reaches the
            # buffer or a streaming model's state.
            reason = (
                f"implausible input {', '.join(bad)} at t={t:.4f} s (limits: |x| <= "
                f"{self.limits.max_position_m:g} m, |xd| <= {self.limits.max_speed_m_s:g} m/s, "
                f"|u_h| <= {self.limits.max_force_n:g} N): sample dropped"
            )
            if self._count == 0:
                raise OnlineInputError(
                    f"{reason}, and there is no earlier plausible sample to forecast from"
                )
            self.dropped += 1
            return self._finish(t0, t, ref, "fallback", reason, 0, accepted=False)
        last = self.clock.last
        if last is not None and self._count > 0:
            gap = t - last  # in (0, max_jump_s]: checked by the clock
            dt = self.layout.dt
            if gap > self.gap_factor * dt:
                missing = int(round(gap / dt)) - 1
                if missing > self.max_fill:
                    notes.append(
                        f"gap of {gap * 1e3:.1f} ms ({missing} missing samples > max_fill="
                        f"{self.max_fill}): history cleared"
                    )
                    self._restart()
                elif missing > 0:
                    prev = self._last.copy()
                    for m in range(1, missing + 1):
                        self._push(prev + (s - prev) * (m / (missing + 1)))
                    filled = missing
                    notes.append(
                        f"gap of {gap * 1e3:.1f} ms: filled {missing} missing sample(s) by "
                        "linear interpolation"
                    )
        self._push(s)
        self.clock.accept(t)
        if not self.ready:
            notes.insert(0, f"warming up: {self._count} of k={self.layout.window} samples buffered")
            return self._finish(t0, t, ref, "fallback", "; ".join(notes), filled)
        return self._finish(t0, t, ref, "model", "; ".join(notes) or None, filled)

    def _check_time(self, t: object) -> float:
        """``t`` as a float if the time policy accepts it; else the clock's TimeError."""
        try:
            return self.clock.check(t)
        except TimeError as exc:
            if exc.restarts_history:
                self._restart()
            raise

    def _bad_ref_future(self, ref: np.ndarray, t: float) -> str | None:
        """Why ``ref_future`` (N, d) cannot be used (not finite, beyond the limits), or None."""
        pos = self._sample_max[3 * self.layout.dof :]  # the x_ref_r limits, per axis
        if not np.isfinite(ref).all():
            what = "non-finite"
        elif (np.abs(ref) > pos).any():
            what = f"implausible (|value| up to {float(np.abs(ref).max()):.6g})"
        else:
            return None
        return f"{what} ref_future at t={t:.4f} s: sample dropped"

    def _rebuild_stream(self) -> None:
        """Reset the streaming model and replay the buffered window into it."""
        self.stream_rebuilds += 1
        window = self._window_view().copy()  # (k, 4d) float32, plausible samples only
        self.predictor.reset(1)  # type: ignore[attr-defined]
        out = None
        for row in window:
            out = self.predictor.step(row[None, :])  # type: ignore[attr-defined]
        self._stream_out = None if out is None else np.asarray(out)

    def _restart(self) -> None:
        """Clear the history but keep the time of the last sample (time order still holds)."""
        self._count = 0
        if self.streaming:
            self.predictor.reset(1)  # type: ignore[attr-defined]
            self._stream_out = None

    def _finish(
        self,
        t0: float,
        t: float,
        ref: np.ndarray | None,
        source: Source,
        reason: str | None,
        filled: int,
        *,
        accepted: bool = True,
    ) -> Forecast:
        ref_b = None if ref is None else ref[None]
        horizon: np.ndarray | None = None
        if source == "model":
            try:
                if self.streaming:
                    assert self._stream_out is not None
                    out = self._stream_out
                else:
                    # inference_mode: no autograd bookkeeping (measurably faster than
                    # no_grad for the LSTM); a no-op for numpy predictors.
                    with torch.inference_mode():
                        out = self.predictor.predict(self._window_view()[None], ref_b)
                horizon = np.asarray(out, dtype=np.float64)[0]
                if horizon.shape != (self.layout.horizon, self.layout.dof):
                    raise ValueError(
                        f"predictor {self.predictor.name!r} returned shape {horizon.shape}, "
                        f"expected {(self.layout.horizon, self.layout.dof)}"
                    )
                if not np.all(np.isfinite(horizon)):
                    horizon = None
                    reason = _join(reason, "model output non-finite")
                    if self.streaming:
                        self._rebuild_stream()
                        reason = _join(reason, "streaming state rebuilt from the window")
                elif np.abs(horizon[:, : min(self.layout.dof, 3)]).max() > self._position_max:
                    peak = float(np.abs(horizon).max())
                    horizon = None
                    reason = _join(
                        reason,
                        f"model output implausible (|x| up to {peak:.6g} m > "
                        f"{self._position_max:g} m)",
                    )
            except ValueError as err:
                horizon = None
                reason = _join(reason, f"model failed: {err}")
            if horizon is None:
                source = "fallback"
        if horizon is None:
            horizon = self._fallback(ref_b)
        if source == "fallback":
            reason = f"{reason or 'fallback'} -> {self.fallback_name} fallback"
        return Forecast(
            horizon=horizon,
            reference=horizon[self.reference_index].copy(),
            source=source,
            reason=reason,
            latency_s=time.perf_counter() - t0,
            t=t,
            filled=filled,
            accepted=accepted,
        )

    def _fallback(self, ref_b: np.ndarray | None) -> np.ndarray:
        try:
            out = self.fallback.predict(self._window_view()[None], ref_b)
        except (ValueError, TypeError) as err:
            raise OnlineInputError(
                f"fallback {self.fallback_name!r} could not forecast: {err}"
            ) from err
        horizon = np.asarray(out, dtype=np.float64)[0]
        lin = min(self.layout.dof, 3)
        if not np.all(np.isfinite(horizon)) or np.abs(horizon[:, :lin]).max() > self._position_max:
            # Last resort: hold the last accepted position (finite and plausible by
            # construction).
            horizon = np.repeat(self._last[None, : self.layout.dof], self.layout.horizon, axis=0)
        return horizon


def _join(a: str | None, b: str) -> str:
    return b if not a else f"{a}; {b}"
