"""Local forecast server: a robot controller sends samples, gets forecasts back at 125 Hz.

ZeroMQ REQ/REP on a local endpoint (``tcp://127.0.0.1:PORT`` or ``ipc:///path``; another
interface only with ``allow_remote`` and authentication, :mod:`.exposure`), one frame per
message in the versioned binary format of :mod:`phri_intent.runtime.protocol` (the choice
is argued in ``docs/runtime.md``). Each request gets exactly one reply; bad input (a
malformed or truncated frame, a wrong dof, a rejected time) gets an ERROR reply that says
what was wrong, and the server keeps serving. Bad options (a model, memory or backend
that does not load, a reference index outside the horizon) are refused by
:func:`build_server` before anything is served (:class:`ServeError` naming the option).

With a controller (``controller=``) every effort sent has passed the effort guard
(:mod:`phri_intent.control.guard`) and was computed only from a sample the online
predictor accepted; any other sample that asks for the effort gets the safe effort,
flagged (:mod:`phri_intent.runtime.assist`, :mod:`phri_intent.runtime.protocol`).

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
from pathlib import Path
from typing import Any

from phri_intent.control import CONTROLLERS
from phri_intent.control.guard import EffortGuardConfig
from phri_intent.predict.base import REFERENCE_INDEX
from phri_intent.predict.baselines import BASELINES
from phri_intent.predict.load import load_predictor
from phri_intent.predict.memory import TaskMemory, check_fitted_on, with_memory
from phri_intent.runtime import protocol as wire
from phri_intent.runtime.assist import build_assist
from phri_intent.runtime.exposure import Exposure, secure_server
from phri_intent.runtime.handler import ForecastServer, ServeSummary
from phri_intent.runtime.online import OnlinePredictor
from phri_intent.runtime.onnx_backend import to_onnx
from phri_intent.runtime.protocol import DEFAULT_ENDPOINT, ServeError, check_endpoint
from phri_intent.runtime.recorder import Recorder
from phri_intent.runtime.view import ForecastView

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


def build_server(
    model_path: str | Path,
    *,
    record_dir: str | Path | None = None,
    fallback: str = "constant-velocity",
    reference_index: int = REFERENCE_INDEX,
    flush_every: int = 0,
    backend: str = "torch",
    memory_path: str | Path | None = None,
    controller: str | None = None,
    guard: EffortGuardConfig | None = None,
    view: ForecastView | None = None,
) -> ForecastServer:
    """Load the model and build the handler; every option is checked before it serves.

    Args:
        model_path: Checkpoint (window or streaming).
        record_dir: Session folder to record into, or None.
        fallback: Baseline used when the model cannot be.
        reference_index: Horizon index of the reference point sent back, in [0, N).
        flush_every: Write the episode in progress every this many samples (0: off).
        backend: ``torch`` (the checkpoint's PyTorch model) or ``onnx`` (exported to
            ONNX Runtime at start-up, one thread; several times faster per step).
        memory_path: A task memory (``.npz``, :mod:`phri_intent.predict.memory`) fitted on
            this model, added to its forecasts; None: none.
        controller: ``cgt``, ``imp``, ``mg`` or ``mpc`` (the paper's robot, default
            settings): a sample may then ask for its effort (:mod:`.assist`); None: none.
        guard: Bounds of the controller's effort guard (None: the defaults,
            :data:`phri_intent.control.guard.DEFAULT_GUARD`).
        view: A live view given each answered sample (``serve --view``), or None.

    Raises:
        ServeError: A bad option, named in :attr:`ServeError.option`: a model that does not
            load (missing, not a checkpoint, non-finite weights), a memory that does not
            load or was fitted on another model, a backend the model cannot run on, a
            reference index outside the horizon, an unknown fallback or controller.
        FileExistsError: The record folder already holds a dataset.
    """
    if backend not in BACKENDS:
        raise ServeError(f"backend must be one of {list(BACKENDS)}, got {backend!r}", "backend")
    if controller is not None and controller not in CONTROLLERS:
        raise ServeError(
            f"controller must be one of {list(CONTROLLERS)}, got {controller!r}", "controller"
        )
    if fallback not in BASELINES:
        raise ServeError(f"fallback must be one of {list(BASELINES)}, got {fallback!r}", "fallback")
    if isinstance(flush_every, bool) or not isinstance(flush_every, int) or flush_every < 0:
        raise ServeError(f"flush_every must be an integer >= 0, got {flush_every!r}", "flush_every")
    if isinstance(reference_index, bool) or not isinstance(reference_index, int):
        raise ServeError(f"reference_index must be an integer, got {reference_index!r}")
    try:
        predictor = load_predictor(model_path)
    except Exception as exc:  # any failure to load is a refusal at start
        raise ServeError(f"{model_path}: {exc}", "model") from exc
    horizon = predictor.layout.horizon
    if not 0 <= reference_index < horizon:
        raise ServeError(
            f"{reference_index} is outside the forecast horizon of {model_path}: expected "
            f"0 <= index < N = {horizon} (19 is the paper's 20th point)",
            "reference_index",
        )
    memory = None
    if memory_path is not None:
        try:
            memory = TaskMemory.load(memory_path)
            check_fitted_on(memory, predictor, str(memory_path))
        except Exception as exc:  # random bytes, a truncated file, another model's memory
            raise ServeError(f"{memory_path}: {exc}", "memory") from exc
    if backend == "onnx":
        try:
            predictor = to_onnx(predictor, threads=1)
        except Exception as exc:  # e.g. a ridge model has no ONNX export
            raise ServeError(
                f"onnx cannot run {model_path} ({predictor.name}): {type(exc).__name__}: {exc}",
                "backend",
            ) from exc
    if memory is not None:
        predictor = with_memory(predictor, memory)
    online = OnlinePredictor(predictor, fallback=fallback, reference_index=reference_index)
    recorder = None
    if record_dir is not None:
        recorder = Recorder(
            record_dir,
            dof=online.layout.dof,
            reference_index=reference_index,
            extra_meta={
                "model": str(model_path),
                "predictor": online.predictor.name,
                "protocol_version": wire.VERSION,
            },
            flush_every=flush_every,
        )
    assist = None
    if controller is not None:
        assist = build_assist(
            controller, online.layout.dof, reference_index=reference_index, guard=guard
        )
    return ForecastServer(
        online, recorder=recorder, model_name=str(model_path), assist=assist, view=view
    )


def serve(
    model_path: str | Path,
    endpoint: str = DEFAULT_ENDPOINT,
    record_dir: str | Path | None = None,
    stop_event: threading.Event | None = None,
    *,
    fallback: str = "constant-velocity",
    reference_index: int = REFERENCE_INDEX,
    flush_every: int = 0,
    backend: str = "torch",
    threads: int = 1,
    poll_ms: int = 100,
    memory_path: str | Path | None = None,
    controller: str | None = None,
    guard: EffortGuardConfig | None = None,
    exposure: Exposure | None = None,
    server: ForecastServer | None = None,
    view: ForecastView | None = None,
) -> ServeSummary:
    """Serve forecasts on ``endpoint`` until ``stop_event`` is set, Ctrl-C or SIGTERM.

    On any of the three the episode in progress is written (when recording) before the
    function returns; SIGTERM is handled so only when ``serve`` runs in the main thread.

    Args:
        model_path: Checkpoint (window or streaming); it must load (see
            :func:`build_server`).
        endpoint: ZeroMQ endpoint to bind, e.g. ``tcp://127.0.0.1:5557`` or
            ``ipc:///tmp/phri-intent.ipc``; another interface than loopback needs
            ``exposure`` (:mod:`.exposure`).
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
        guard: Bounds of its effort guard (None: the defaults).
        exposure: Who may connect (None: loopback, ipc or inproc only, unauthenticated).
        server: A handler :func:`build_server` already built (then ``model_path`` and the
            options above it are not read again), or None.
        view: A live view given each answered sample (when ``server`` is None; the caller
            closes it).

    Returns:
        What the session did.

    Raises:
        ServeError: A bad or busy endpoint, a bad option (see :func:`build_server`),
            threads < 1, or a bad record folder.
    """
    import torch
    import zmq

    check_endpoint(endpoint)
    exposure = exposure or Exposure()
    exposure.check(endpoint)
    if threads < 1:
        raise ServeError(f"threads must be >= 1, got {threads}", "threads")
    torch.set_num_threads(threads)
    if server is None:
        server = build_server(
            model_path,
            record_dir=record_dir,
            fallback=fallback,
            reference_index=reference_index,
            flush_every=flush_every,
            backend=backend,
            memory_path=memory_path,
            controller=controller,
            guard=guard,
            view=view,
        )
    # An authenticated server gets a context of its own (one ZAP handler per context).
    ctx: zmq.Context[zmq.Socket[bytes]] = (
        zmq.Context() if exposure.secured else zmq.Context.instance()
    )
    sock = ctx.socket(zmq.REP)
    sock.setsockopt(zmq.LINGER, 0)
    auth = secure_server(ctx, sock, exposure)
    try:
        sock.bind(endpoint)
    except zmq.ZMQError as exc:
        sock.close(0)
        _stop_auth(auth, ctx, exposure)
        raise ServeError(f"endpoint {endpoint!r}: cannot bind ({exc})", "endpoint") from exc
    log.info("serving %s on %s", model_path, endpoint)
    poller = zmq.Poller()
    poller.register(sock, zmq.POLLIN)
    undo_sigterm = _stop_on_sigterm()
    try:
        while stop_event is None or not stop_event.is_set():
            if not poller.poll(poll_ms):
                server.flush_view()  # idle: show the last steps of an episode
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
        _stop_auth(auth, ctx, exposure)
        try:
            server.close()
        finally:
            undo_sigterm()
    return server.summary


def _stop_auth(auth: Any, ctx: Any, exposure: Exposure) -> None:
    if auth is not None:
        auth.stop()
    if exposure.secured:
        ctx.term()
