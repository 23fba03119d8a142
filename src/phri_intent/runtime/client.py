"""Small Python client of the forecast server (the reference for other languages).

It imports the wire format (:mod:`phri_intent.runtime.protocol`) and ZeroMQ only: no torch
and no predictor on the robot side.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from phri_intent.runtime import protocol as wire
from phri_intent.runtime.exposure import secure_client


class ServerError(RuntimeError):
    """The server answered with an ERROR reply.

    Attributes:
        code: The :class:`~phri_intent.runtime.protocol.ErrorCode` (or the raw number).
        message: What the server said was wrong.
        effort: (dof,) the safe effort (N) the reply carries when the rejected sample asked
            for the controller's effort, else None.
    """

    def __init__(
        self, code: wire.ErrorCode | int, message: str, effort: np.ndarray | None = None
    ) -> None:
        name = code.name if isinstance(code, wire.ErrorCode) else str(code)
        super().__init__(f"server error {name}: {message}")
        self.code = code
        self.message = message
        self.effort = effort


class Client:
    """ZeroMQ REQ client: one request, one reply.

    Args:
        endpoint: The server's endpoint.
        timeout_s: How long to wait for a reply; on a timeout the socket is rebuilt (a
            REQ socket cannot send again before it got its reply) and TimeoutError raised.
        secret: The shared secret of a server started with ``--secret-file``, or None.
        curve_secret_file: This client's CURVE ``*.key_secret`` for a server started with
            ``--curve-dir`` (whose folder holds this client's public key), or None.
        curve_server_public_file: That server's public ``server.key``.
    """

    def __init__(
        self,
        endpoint: str = wire.DEFAULT_ENDPOINT,
        *,
        timeout_s: float = 2.0,
        secret: str | None = None,
        curve_secret_file: str | None = None,
        curve_server_public_file: str | None = None,
    ) -> None:
        import zmq

        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be positive, got {timeout_s}")
        self._security: dict[str, Any] = {
            "secret": secret,
            "curve_secret_file": curve_secret_file,
            "curve_server_public_file": curve_server_public_file,
        }
        self._zmq = zmq
        self.endpoint = endpoint
        self.timeout_ms = int(timeout_s * 1000)
        self._ctx: zmq.Context[zmq.Socket[bytes]] = zmq.Context.instance()
        self._seq = 0
        self._connect()

    def _connect(self) -> None:
        zmq = self._zmq
        self._sock = self._ctx.socket(zmq.REQ)
        self._sock.setsockopt(zmq.LINGER, 0)
        self._sock.setsockopt(zmq.RCVTIMEO, self.timeout_ms)
        secure_client(self._sock, **self._security)
        self._sock.connect(self.endpoint)

    def close(self) -> None:
        """Close the socket."""
        self._sock.close(0)

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        return self._seq

    def request(self, frame: bytes) -> bytes:
        """Send a raw frame and return the raw reply (no checking).

        Raises:
            TimeoutError: No reply within the timeout.
        """
        self._sock.send(frame)
        try:
            return bytes(self._sock.recv())
        except self._zmq.Again as exc:
            self._sock.close(0)
            self._connect()
            raise TimeoutError(
                f"no reply from {self.endpoint} within {self.timeout_ms} ms"
            ) from exc

    def _checked(self, frame: bytes, want: wire.MsgType) -> bytes:
        reply = self.request(frame)
        h = wire.decode_header(reply)
        if h.type == wire.MsgType.ERROR:
            raise ServerError(*wire.decode_error(reply), wire.decode_error_effort(reply))
        if h.type != want:
            raise wire.ProtocolError(f"expected reply type {want.name}, got {h.type}")
        return reply

    def step(
        self,
        t: float,
        x: ArrayLike,
        xd: ArrayLike,
        u_h: ArrayLike,
        x_ref_r: ArrayLike,
        ref_future: ArrayLike | None = None,
        *,
        want_effort: bool = False,
        wrench_stream: bool = False,
    ) -> wire.ForecastMsg:
        """Send one sample (arrays (dof,), SI units) and return the forecast.

        The arguments are those of :meth:`phri_intent.runtime.online.OnlinePredictor.step`
        (the server hands them to it); anything numpy reads as float64 will do. With
        ``want_effort`` the reply's ``effort`` holds the server's controller's u_r (N) for
        this sample (a server started with ``--controller``; else a ServerError), and its
        ``effort_limited`` / ``effort_safe`` what the server's effort guard did. With
        ``wrench_stream`` the server takes u_h from the samples sent by :meth:`wrench`,
        aligned onto ``t`` (``u_h`` is sent but not used).

        Raises:
            ServerError: The server rejected the sample (the message says why; with
                ``want_effort`` its ``effort`` is the safe effort to apply).
            TimeoutError: No reply in time.
        """
        x, xd, u_h, x_ref_r = (np.asarray(a, dtype=np.float64) for a in (x, xd, u_h, x_ref_r))
        rf = None if ref_future is None else np.asarray(ref_future, dtype=np.float64)
        frame = wire.encode_sample(
            self._next_seq(),
            t,
            x,
            xd,
            u_h,
            x_ref_r,
            rf,
            want_effort=want_effort,
            wrench_stream=wrench_stream,
        )
        return wire.decode_forecast(self._checked(frame, wire.MsgType.FORECAST))

    def wrench(self, t: ArrayLike, u_h: ArrayLike) -> None:
        """Send force-sensor samples at their own rate: ``t`` (n,) s, ``u_h`` (n, dof) N.

        A later :meth:`step` with ``wrench_stream=True`` uses them. Samples the server
        cannot use (not finite, stamps not increasing) are dropped and counted there
        (``info()["wrench_stream"]``).
        """
        ts = np.atleast_1d(np.asarray(t, dtype=np.float64))
        u = np.asarray(u_h, dtype=np.float64)
        u = u.reshape(1, -1) if u.ndim == 1 and ts.size == 1 else u
        self._checked(wire.encode_wrench(self._next_seq(), ts, u), wire.MsgType.OK)

    def reset(self) -> None:
        """End the episode (the server resets its history and flushes a recording)."""
        self._checked(wire.encode_reset(self._next_seq()), wire.MsgType.OK)

    def info(self) -> dict[str, Any]:
        """The server's protocol version, model and layout."""
        reply = self._checked(wire.encode_info(self._next_seq()), wire.MsgType.INFO_REPLY)
        info: dict[str, Any] = json.loads(reply[wire.HEADER_SIZE :].decode("utf-8"))
        return info
