"""Local forecast server: a robot controller sends samples, gets forecasts back at 125 Hz.

ZeroMQ REQ/REP on a local endpoint (``tcp://127.0.0.1:PORT`` or ``ipc:///path``), one
frame per message in the versioned binary format of :mod:`phri_intent.runtime.protocol`
(the choice is argued in ``docs/runtime.md``). Each request gets exactly one reply; bad
input (a malformed or truncated frame, a wrong dof, time going backwards, a model that
did not load) gets an ERROR reply that says what was wrong, and the server keeps serving.

With a record folder every accepted sample and the forecast sent back are kept, and each
episode (ended by a RESET request or by the server stopping) is written as a project
dataset (:func:`phri_intent.data.storage.save_dataset`, atomic) so a session on the real
robot becomes the next iteration's D_k:

* ``DIR/dataset/``: the episodes (``u_r`` and ``x_ref_h`` NaN: unknown to the server);
  ``phri_intent.data.io.load_episodes(DIR)`` finds it.
* ``DIR/dataset/forecasts/<episode_id>.npz``: ``t (T,)``, ``horizon (T, N, dof)``,
  ``reference (T, dof)``, ``fallback (T,)`` bool, aligned with the episode's samples.
  They are written inside the dataset folder by the same atomic rename as the episodes
  (``save_dataset(attachments=...)``), so after a kill -9 at any moment either both an
  episode and its forecasts are there, with the same number of samples, or neither is.
  Temporaries a killed server left are removed when a recorder starts.

With ``flush_every`` > 0 the episode in progress is also written every that many samples
(by a background thread, so the control loop does not wait on the disk).
"""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from phri_intent.control import CONTROLLERS
from phri_intent.predict.load import load_predictor
from phri_intent.predict.memory import TaskMemory, check_fitted_on, with_memory
from phri_intent.runtime import protocol as wire
from phri_intent.runtime.assist import OnlineAssist, build_assist
from phri_intent.runtime.online import OnlineInputError, OnlinePredictor, TimeOrderError
from phri_intent.runtime.onnx_backend import to_onnx
from phri_intent.runtime.protocol import DEFAULT_ENDPOINT, ServeError, check_endpoint
from phri_intent.runtime.recorder import Recorder
from phri_intent.runtime.view import ForecastView, controller_alpha

# DEFAULT_ENDPOINT, ServeError and check_endpoint moved to runtime.protocol, Recorder and
# check_record_dir to runtime.recorder; they stay importable from here until the lead's
# import sweep (check_record_dir only for that).
__all__ = ["BACKENDS", "ForecastServer", "ServeSummary", "build_server", "serve"]

log = logging.getLogger(__name__)

#: Inference backends of the server.
BACKENDS = ("torch", "onnx")


def _stop_on_sigterm() -> Callable[[], None]:
    """Make SIGTERM stop :func:`serve` like Ctrl-C; returns the undo.

    ``systemctl stop``, ``docker stop`` and a plain ``kill`` send SIGTERM, whose default
    ends the process at once: the episode in progress would never be written. Only the
    main thread can install a signal handler, so elsewhere (a server in a thread) this
    does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, handler)

    def undo() -> None:
        signal.signal(signal.SIGTERM, previous)

    return undo


@dataclass
class ServeSummary:
    """What a :func:`serve` session did.

    Attributes:
        requests: Requests answered.
        errors: ERROR replies among them.
        episodes_recorded: Episodes written to the record folder.
        load_error: Why the model did not load (None when it did).
    """

    requests: int = 0
    errors: int = 0
    episodes_recorded: int = 0
    load_error: str | None = None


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
    ) -> None:
        self.online = online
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
            if h.type not in (wire.MsgType.SAMPLE, wire.MsgType.RESET):
                raise wire.ProtocolError(
                    f"unknown request type {h.type}; expected SAMPLE (1), RESET (2) or INFO (3)"
                )
            if self.online is None:
                return self._error(
                    seq, wire.ErrorCode.MODEL, f"model not loaded: {self.load_error}"
                )
            if h.type == wire.MsgType.RESET:
                self._end_episode()
                self.online.reset()
                if self.assist is not None:
                    self.assist.reset()
                return wire.encode_ok(seq)
            return self._sample(frame, h)
        except wire.ProtocolError as exc:
            return self._error(seq, exc.code, str(exc))
        except Exception as exc:  # the server must stay up whatever happens
            log.exception("internal error on request %d", seq)
            return self._error(seq, wire.ErrorCode.INTERNAL, f"{type(exc).__name__}: {exc}")

    def _sample(self, frame: bytes, h: wire.Header) -> bytes:
        assert self.online is not None
        layout = self.online.layout
        if h.dof != layout.dof:
            raise wire.ProtocolError(
                f"sample has dof={h.dof}, the model {self.model_name!r} expects dof={layout.dof}",
                wire.ErrorCode.DOF,
            )
        if h.n not in (0, layout.horizon):
            raise wire.ProtocolError(
                f"ref_future has {h.n} rows; expected 0 (none) or N = {layout.horizon}"
            )
        msg = wire.decode_sample(frame, h)
        if msg.want_effort and self.assist is None:
            return self._error(
                h.seq,
                wire.ErrorCode.INPUT,
                "the sample asks for the controller's effort, but this server runs no "
                "controller: start it with --controller cgt|imp|mg|mpc",
            )
        try:
            fc = self.online.step(msg.t, msg.x, msg.xd, msg.u_h, msg.x_ref_r, msg.ref_future)
        except TimeOrderError as exc:
            return self._error(h.seq, wire.ErrorCode.TIME, str(exc))
        except OnlineInputError as exc:
            return self._error(h.seq, wire.ErrorCode.INPUT, str(exc))
        if self.recorder is not None:
            sample = np.concatenate([msg.x, msg.xd, msg.u_h, msg.x_ref_r])
            if np.all(np.isfinite(sample)):
                self.recorder.add(msg.t, sample, fc)
            else:
                self.recorder.dropped()
        effort = None
        if msg.want_effort and self.assist is not None:
            effort = self.assist.step(
                msg.x, msg.xd, msg.u_h, msg.x_ref_r, msg.ref_future, fc.horizon
            )
        if self.view is not None:
            alpha = None if self.assist is None else controller_alpha(self.assist.controller)
            try:
                self.view.log_step(msg.t, msg.x, fc.horizon, msg.x_ref_r, msg.u_h, effort, alpha)
            except Exception:  # the view must never cost the robot its forecast
                log.exception("the view failed; serving on without it")
                self.view = None
        return wire.encode_forecast(
            h.seq,
            fc.t,
            fc.latency_s,
            fc.horizon,
            fc.reference,
            fallback=fc.source == "fallback",
            reason=fc.reason,
            effort=effort,
        )

    def _error(self, seq: int, code: wire.ErrorCode, message: str) -> bytes:
        self.summary.errors += 1
        log.warning("error reply (%s): %s", code.name, message)
        return wire.encode_error(seq, code, message)

    def _end_episode(self) -> None:
        if self.recorder is not None and self.recorder.end_episode() is not None:
            self.summary.episodes_recorded += 1

    def close(self) -> None:
        """End the episode in progress (recorded if recording)."""
        self._end_episode()


def build_server(
    model_path: str | Path,
    *,
    record_dir: str | Path | None = None,
    fallback: str = "constant-velocity",
    reference_index: int = 19,
    flush_every: int = 0,
    backend: str = "torch",
    memory_path: str | Path | None = None,
    controller: str | None = None,
    view: ForecastView | None = None,
) -> ForecastServer:
    """Load the model and build the handler; a model that does not load is kept as an error.

    Args:
        model_path: Checkpoint (window or streaming).
        record_dir: Session folder to record into, or None.
        fallback: Baseline used when the model cannot be.
        reference_index: Horizon index of the reference point sent back.
        flush_every: Write the episode in progress every this many samples (0: off).
        backend: ``torch`` (the checkpoint's PyTorch model) or ``onnx`` (exported to
            ONNX Runtime at start-up, one thread; several times faster per step).
        memory_path: A task memory (``.npz``, :mod:`phri_intent.predict.memory`) fitted on
            this model, added to its forecasts; None: none. One that does not load or was
            fitted on another model is a load error like a bad checkpoint.
        controller: ``cgt``, ``imp``, ``mg`` or ``mpc`` (the paper's robot, default
            settings): a sample may then ask for its effort (:mod:`.assist`); None: none.
        view: A live view given each answered sample (``serve --view``), or None.

    Raises:
        FileExistsError: The record folder already holds a dataset.
        ValueError: Unknown backend or controller.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if controller is not None and controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {list(CONTROLLERS)}, got {controller!r}")
    online: OnlinePredictor | None = None
    load_error: str | None = None
    try:
        predictor = load_predictor(model_path)
        memory = None
        if memory_path is not None:
            memory = TaskMemory.load(memory_path)
            check_fitted_on(memory, predictor, str(memory_path))
        if backend == "onnx":
            predictor = to_onnx(predictor, threads=1)
        if memory is not None:
            predictor = with_memory(predictor, memory)
        online = OnlinePredictor(predictor, fallback=fallback, reference_index=reference_index)
    except Exception as exc:  # reported to every client instead of crashing the robot side
        load_error = f"{model_path}: {exc}"
        log.error("model did not load: %s", load_error)
    recorder = None
    if record_dir is not None:
        dof = online.layout.dof if online is not None else 0
        recorder = Recorder(
            record_dir,
            dof=dof,
            reference_index=reference_index,
            extra_meta={
                "model": str(model_path),
                "predictor": online.predictor.name if online is not None else "none",
                "protocol_version": wire.VERSION,
            },
            flush_every=flush_every,
        )
    assist = None
    if controller is not None and online is not None:
        assist = build_assist(controller, online.layout.dof, reference_index=reference_index)
    return ForecastServer(
        online,
        load_error=load_error,
        recorder=recorder,
        model_name=str(model_path),
        assist=assist,
        view=view,
    )


def serve(
    model_path: str | Path,
    endpoint: str = DEFAULT_ENDPOINT,
    record_dir: str | Path | None = None,
    stop_event: threading.Event | None = None,
    *,
    fallback: str = "constant-velocity",
    reference_index: int = 19,
    flush_every: int = 0,
    backend: str = "torch",
    threads: int = 1,
    poll_ms: int = 100,
    memory_path: str | Path | None = None,
    controller: str | None = None,
    view: ForecastView | None = None,
) -> ServeSummary:
    """Serve forecasts on ``endpoint`` until ``stop_event`` is set, Ctrl-C or SIGTERM.

    On any of the three the episode in progress is written (when recording) before the
    function returns; SIGTERM is handled so only when ``serve`` runs in the main thread.

    Args:
        model_path: Checkpoint (window or streaming). If it does not load, the server
            still runs and answers every SAMPLE / RESET with an ERROR saying why.
        endpoint: ZeroMQ endpoint to bind, e.g. ``tcp://127.0.0.1:5557`` or
            ``ipc:///tmp/phri-intent.ipc``.
        record_dir: Session folder to record into (see the module docstring), or None.
        stop_event: Set it (from another thread) to stop; checked every ``poll_ms``.
        fallback: Baseline used when the model cannot be (see :class:`OnlinePredictor`).
        reference_index: Horizon index of the reference point sent back (paper: 19).
        flush_every: Write the episode in progress every this many samples (0: off).
        backend: ``torch`` or ``onnx`` (see :func:`build_server`).
        threads: torch intra-op threads (1: the deterministic, low-jitter choice).
        poll_ms: How often the stop event is checked (ms).
        memory_path: Task memory added to the model (see :func:`build_server`).
        controller: The controller whose effort samples may ask for (see
            :func:`build_server`), or None.
        view: A live view given each answered sample (see :func:`build_server`); the
            caller closes it.

    Returns:
        What the session did.

    Raises:
        ServeError: A bad or busy endpoint, threads < 1, or a bad record folder.
    """
    import torch
    import zmq

    check_endpoint(endpoint)
    if threads < 1:
        raise ServeError(f"threads must be >= 1, got {threads}")
    torch.set_num_threads(threads)
    server = build_server(
        model_path,
        record_dir=record_dir,
        fallback=fallback,
        reference_index=reference_index,
        flush_every=flush_every,
        backend=backend,
        memory_path=memory_path,
        controller=controller,
        view=view,
    )
    ctx: zmq.Context[zmq.Socket[bytes]] = zmq.Context.instance()
    sock = ctx.socket(zmq.REP)
    sock.setsockopt(zmq.LINGER, 0)
    try:
        sock.bind(endpoint)
    except zmq.ZMQError as exc:
        sock.close(0)
        raise ServeError(f"endpoint {endpoint!r}: cannot bind ({exc})") from exc
    log.info("serving %s on %s", model_path, endpoint)
    poller = zmq.Poller()
    poller.register(sock, zmq.POLLIN)
    undo_sigterm = _stop_on_sigterm()
    try:
        while stop_event is None or not stop_event.is_set():
            if not poller.poll(poll_ms):
                if server.view is not None:  # idle: show the last steps of an episode
                    try:
                        server.view.flush()
                    except Exception:  # as in handle(): never at the robot's cost
                        log.exception("the view failed; serving on without it")
                        server.view = None
                continue
            frames = sock.recv_multipart(copy=True)
            if len(frames) != 1:
                reply = server._error(
                    0,
                    wire.ErrorCode.MALFORMED,
                    f"expected one frame per message, got {len(frames)}",
                )
                server.summary.requests += 1
            else:
                reply = server.handle(frames[0])
            sock.send(reply)
    except KeyboardInterrupt:
        log.info("interrupted")
    finally:
        sock.close(0)
        try:
            server.close()
        finally:
            undo_sigterm()
    return server.summary
