"""The forecast server's request handler, independent of the socket (:class:`ForecastServer`).

:func:`phri_intent.runtime.server.serve` runs it behind a ZeroMQ REP socket; tests and other
transports call :meth:`ForecastServer.handle` on frames directly. Each request frame gets
exactly one reply frame (:mod:`phri_intent.runtime.protocol`), and ``handle`` never raises.
With a controller, every effort sent has passed the effort guard and was computed only
from a sample the online predictor accepted; every other sample that asks for the effort
gets the safe effort, flagged, also in an ERROR reply (:mod:`phri_intent.runtime.assist`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from phri_intent.runtime import protocol as wire
from phri_intent.runtime.assist import OnlineAssist
from phri_intent.runtime.online import OnlineInputError, OnlinePredictor, TimeError
from phri_intent.runtime.recorder import Recorder
from phri_intent.runtime.topic_sync import WrenchStream
from phri_intent.runtime.view import ForecastView, controller_alpha

log = logging.getLogger("phri_intent.runtime.server")


@dataclass
class ServeSummary:
    """What a :func:`serve` session did.

    Attributes:
        requests: Requests answered.
        errors: ERROR replies among them.
        episodes_recorded: Episodes written to the record folder.
        load_error: Why the model did not load (None when it did).
        efforts: Efforts sent (to samples that asked for one).
        efforts_limited: Of those, scaled down by the guard to its force or rate bound.
        efforts_safe: Of those, the safe effort (the sample was not accepted, or the
            controller's effort was not finite, or the controller failed).
    """

    requests: int = 0
    errors: int = 0
    episodes_recorded: int = 0
    load_error: str | None = None
    efforts: int = 0
    efforts_limited: int = 0
    efforts_safe: int = 0
    wrench_samples: int = 0
    wrench_dropped: int = 0


class ForecastServer:
    """The request handler, independent of the socket (so it can be tested directly).

    Args:
        online: The online predictor, or None when the model did not load.
        load_error: Why it did not load (sent back in every ERROR reply).
        recorder: Keeps samples and forecasts, if recording.
        model_name: Name reported by INFO.
        assist: The controller whose effort a sample may ask for (``serve --controller``),
            or None.
        view: A live view (:mod:`.view`) given each answered sample, or None.
        wrench_stale_s: A sample that takes u_h from the WRENCH stream gets NaN (the
            counted fallback) when the stream's latest sample is older than this (s).
    """

    def __init__(
        self,
        online: OnlinePredictor | None,
        *,
        load_error: str | None = None,
        recorder: Recorder | None = None,
        model_name: str = "",
        assist: OnlineAssist | None = None,
        view: ForecastView | None = None,
        wrench_stale_s: float = 0.05,
    ) -> None:
        self.online = online
        self.wrench = (
            WrenchStream(online.layout.dof, stale_after_s=wrench_stale_s)
            if online is not None
            else None
        )
        self.assist = assist
        self.view = view
        self.load_error = load_error
        self.recorder = recorder
        self.model_name = model_name
        self.summary = ServeSummary(load_error=load_error)

    def info(self) -> dict[str, Any]:
        """What INFO replies with."""
        d: dict[str, Any] = {"protocol_version": wire.VERSION, "model": self.model_name}
        if self.online is not None:
            d["layout"] = self.online.layout.to_dict()
            d["predictor"] = self.online.predictor.name
            d["mode"] = "streaming" if self.online.streaming else "window"
            d["reference_index"] = self.online.reference_index
            d["fallback"] = self.online.fallback_name
        d["controller"] = None if self.assist is None else self.assist.controller.name
        d["wrench_stream"] = {
            "samples": self.summary.wrench_samples,
            "dropped": self.summary.wrench_dropped,
            "stale_after_s": None if self.wrench is None else self.wrench.stale_after_s,
        }
        if self.assist is not None:
            g = self.assist.controller.guard.config
            d["effort_guard"] = {
                "max_force_n": g.max_force_n,
                "max_force_step_n": g.max_force_step_n,
                "efforts": self.summary.efforts,
                "limited": self.summary.efforts_limited,
                "safe": self.summary.efforts_safe,
            }
        if self.load_error:
            d["error"] = self.load_error
        return d

    def handle(self, frame: bytes) -> bytes:
        """Answer one request frame with one reply frame (never raises)."""
        self.summary.requests += 1
        seq = 0
        try:
            h = wire.decode_header(frame)
            seq = h.seq
            if h.type == wire.MsgType.INFO:
                return wire.encode_info_reply(seq, self.info())
            if h.type not in (wire.MsgType.SAMPLE, wire.MsgType.RESET, wire.MsgType.WRENCH):
                raise wire.ProtocolError(
                    f"unknown request type {h.type}; expected SAMPLE (1), RESET (2), INFO (3) "
                    "or WRENCH (4)"
                )
            if self.online is None:
                return self._error(
                    seq, wire.ErrorCode.MODEL, f"model not loaded: {self.load_error}"
                )
            if h.type == wire.MsgType.WRENCH:
                return self._wrench(frame, h)
            if h.type == wire.MsgType.RESET:
                self._end_episode()
                self.online.reset()
                assert self.wrench is not None
                self.wrench.reset()
                if self.assist is not None:
                    self.assist.reset()
                return wire.encode_ok(seq)
            return self._sample(frame, h)
        except wire.ProtocolError as exc:
            return self._error(seq, exc.code, str(exc))
        except Exception as exc:  # the server must stay up whatever happens
            log.exception("internal error on request %d", seq)
            return self._error(seq, wire.ErrorCode.INTERNAL, f"{type(exc).__name__}: {exc}")

    def _wrench(self, frame: bytes, h: wire.Header) -> bytes:
        assert self.online is not None and self.wrench is not None
        if h.dof != self.online.layout.dof:
            raise wire.ProtocolError(
                f"WRENCH has dof={h.dof}, the model expects dof={self.online.layout.dof}",
                wire.ErrorCode.DOF,
            )
        msg = wire.decode_wrench(frame, h)
        note = self.wrench.push(msg.t, msg.u_h)
        self.summary.wrench_samples = self.wrench.accepted
        self.summary.wrench_dropped = self.wrench.dropped
        if note:
            log.warning("%s", note)
        return wire.encode_ok(h.seq)

    def _sample(self, frame: bytes, h: wire.Header) -> bytes:
        assert self.online is not None
        layout = self.online.layout
        if h.dof != layout.dof:
            raise wire.ProtocolError(
                f"sample has dof={h.dof}, the model {self.model_name!r} expects dof={layout.dof}",
                wire.ErrorCode.DOF,
            )
        wants = bool(h.flags & wire.FLAG_EFFORT)
        if wants and self.assist is None:
            return self._error(
                h.seq,
                wire.ErrorCode.INPUT,
                "the sample asks for the controller's effort, but this server runs no "
                "controller: start it with --controller cgt|imp|mg|mpc",
            )
        try:
            return self._accepted_sample(frame, h)
        except wire.ProtocolError as exc:
            code, message = exc.code, str(exc)
        except TimeError as exc:
            code, message = wire.ErrorCode.TIME, str(exc)
        except OnlineInputError as exc:
            code, message = wire.ErrorCode.INPUT, str(exc)
        # Rejected: a sample that asked for the effort gets the safe one with the error.
        effort = self._effort_safe(f"sample rejected: {message}") if wants else None
        return self._error(h.seq, code, message, effort)

    def _accepted_sample(self, frame: bytes, h: wire.Header) -> bytes:
        assert self.online is not None
        layout = self.online.layout
        if h.n not in (0, layout.horizon):
            raise wire.ProtocolError(
                f"ref_future has {h.n} rows; expected 0 (none) or N = {layout.horizon}"
            )
        msg = wire.decode_sample(frame, h)
        note = ""
        if msg.wrench_stream:  # u_h from the WRENCH stream, aligned onto t
            assert self.wrench is not None
            u_h, note = self.wrench.value_at(msg.t)
            msg = replace(msg, u_h=u_h)
        fc = self.online.step(msg.t, msg.x, msg.xd, msg.u_h, msg.x_ref_r, msg.ref_future)
        if self.recorder is not None:
            if fc.accepted:
                sample = np.concatenate([msg.x, msg.xd, msg.u_h, msg.x_ref_r])
                self.recorder.add(msg.t, sample, fc)
            else:
                self.recorder.dropped()
        effort = None
        limited = safe = False
        reason = "; ".join(r for r in (note, fc.reason) if r)
        if msg.want_effort and self.assist is not None:
            if not fc.accepted:
                effort = self.assist.safe("sample not accepted")
            else:
                try:
                    effort = self.assist.step(
                        msg.x, msg.xd, msg.u_h, msg.x_ref_r, msg.ref_future, fc.horizon
                    )
                except Exception as exc:  # the reply must carry a safe effort whatever happens
                    log.exception("controller failed on request %d", h.seq)
                    effort = self.assist.safe(f"controller failed: {type(exc).__name__}: {exc}")
            self._count_effort()
            out = self.assist.last
            limited, safe = out.limited, out.safe
            if safe:
                reason = f"{reason}; " if reason else ""
                reason += f"safe effort sent ({out.reason})"
        if self.view is not None and fc.accepted:
            self._view_step(msg, fc.horizon, effort)
        return wire.encode_forecast(
            h.seq,
            fc.t,
            fc.latency_s,
            fc.horizon,
            fc.reference,
            fallback=fc.source == "fallback",
            reason=reason,
            effort=effort,
            effort_limited=limited,
            effort_safe=safe,
        )

    def _view_step(
        self, msg: wire.SampleMsg, forecast: np.ndarray, effort: np.ndarray | None
    ) -> None:
        """Give the view one answered sample; a failing view is dropped, never the reply."""
        assert self.view is not None
        alpha = None if self.assist is None else controller_alpha(self.assist.controller)
        try:
            self.view.log_step(msg.t, msg.x, forecast, msg.x_ref_r, msg.u_h, effort, alpha)
        except Exception:  # the view must never cost the robot its forecast
            log.exception("the view failed; serving on without it")
            self.view = None

    def flush_view(self) -> None:
        """Send what the view holds (the server is idle); a failing view is dropped."""
        if self.view is None:
            return
        try:
            self.view.flush()
        except Exception:  # as in _view_step: never at the robot's cost
            log.exception("the view failed; serving on without it")
            self.view = None

    def _effort_safe(self, reason: str) -> np.ndarray:
        """The safe effort for a sample that must not reach the controller (counted)."""
        assert self.assist is not None
        effort = self.assist.safe(reason)
        self._count_effort()
        return effort

    def _count_effort(self) -> None:
        assert self.assist is not None
        out = self.assist.last
        self.summary.efforts += 1
        self.summary.efforts_limited += int(out.limited)
        self.summary.efforts_safe += int(out.safe)

    def _error(
        self, seq: int, code: wire.ErrorCode, message: str, effort: np.ndarray | None = None
    ) -> bytes:
        self.summary.errors += 1
        log.warning("error reply (%s): %s", code.name, message)
        return wire.encode_error(seq, code, message, effort)

    def _end_episode(self) -> None:
        if self.recorder is not None and self.recorder.end_episode() is not None:
            self.summary.episodes_recorded += 1

    def close(self) -> None:
        """End the episode in progress (recorded if recording)."""
        self._end_episode()
