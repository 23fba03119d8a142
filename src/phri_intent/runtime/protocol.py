"""Wire format between a robot controller and the forecast server (version 1).

Every message, request or reply, is one ZeroMQ frame: a fixed 16-byte header followed by
a payload. All numbers are little-endian; floats are IEEE-754 float64. A controller in
C++ can read and write it with ``memcpy`` (see ``examples/cpp_client/``).

Header (16 bytes, ``struct`` format ``<4sBBBBIHH``):

====== ====== ==========================================================================
offset type   field
====== ====== ==========================================================================
0      4 char magic ``b"PHRI"``
4      uint8  version (:data:`VERSION`)
5      uint8  message type (:class:`MsgType`)
6      uint8  dof
7      uint8  flags: SAMPLE bit 1 = asks for the controller's effort (:data:`FLAG_EFFORT`),
              bit 2 = u_h from the WRENCH stream (:data:`FLAG_WRENCH_STREAM`);
              FORECAST bit 0 = fallback forecast, bit 1 = carries the effort, bit 2 =
              the effort was limited by the guard (:data:`FLAG_EFFORT_LIMITED`), bit 3 =
              the effort is the safe effort (:data:`FLAG_EFFORT_SAFE`); ERROR bits 1 and
              3 = carries the safe effort
8      uint32 seq: chosen by the client, echoed in the reply
12     uint16 n: SAMPLE: rows of ref_future (0 or N); FORECAST: horizon N; WRENCH: rows;
              else 0
14     uint16 code: ERROR: :class:`ErrorCode`; else 0
====== ====== ==========================================================================

Payloads:

* ``SAMPLE`` (client -> server): ``t`` (s), then ``x, xd, u_h, x_ref_r`` (``4*dof``
  values, m, m/s, N, m), then ``n * dof`` values of ``ref_future`` (m) row by row.
  Size ``8 * (1 + 4*dof + n*dof)``. Flag bit 1 asks for the controller's effort in the
  reply; a server started without a controller answers such a sample with an ``INPUT``
  error.
* ``WRENCH`` (client -> server): a force sensor's own samples, at its own rate (100 Hz to
  1 kHz, not in step with the samples): ``n`` rows of ``t, u_h[dof]`` (s, N), stamps
  increasing. Reply ``OK``. A SAMPLE with flag bit 2 (:data:`FLAG_WRENCH_STREAM`) takes
  its u_h from this stream instead of its own u_h values (ignored): interpolated at the
  sample's ``t`` between the stream's samples around it, as the log readers align a
  topic (:func:`phri_intent.data.alignment.align_onto`), or the latest one held when none
  has come at or after ``t`` yet (NaN, so the counted fallback, when that is older than
  the server's ``wrench_stale_s``). A client without the flag is served as before.
* ``RESET`` (client -> server): empty. Ends the episode (the recorder flushes it) and
  clears the wrench stream.
* ``INFO`` (client -> server): empty. The reply is ``INFO`` with a UTF-8 JSON payload
  (protocol version, model name, layout).
* ``FORECAST`` (server -> client): ``t`` (s, echoed), ``latency_s`` (server-side step
  time, s), ``n * dof`` horizon values (m) row by row, ``dof`` values of the reference
  point (m), then, only when flag bit 1 is set (the sample asked for it), ``dof`` values
  of the controller's effort u_r (N, eq. 1: the force the robot should add this period,
  from the forecast just sent), then a UTF-8 ``reason`` (the rest of the frame; empty when
  none). A sample that does not ask gets the reply of before, byte for byte. Every effort
  sent has passed the effort guard (:mod:`phri_intent.control.guard`): finite, within the
  force bound and the rate bound. Bit 2 says the guard scaled the controller's effort
  down to a bound; bit 3 says the effort is the safe effort (zero, reached at the rate
  bound) because the sample was not accepted, the controller's effort was not finite or
  the controller failed.
* ``OK`` (server -> client): empty, acknowledges RESET.
* ``ERROR`` (server -> client): UTF-8 message saying what was wrong; ``code`` in the
  header. The reply to a sample that asked for the effort and was rejected (time, input;
  the header's dof right) carries the safe effort: flag bits 1 and 3 set, ``dof`` in the
  header, and ``dof`` float64 values of the effort (N) before the message.

The endpoint (:data:`DEFAULT_ENDPOINT`, :data:`TRANSPORTS`, :func:`check_endpoint`) is part
of the protocol too, so that a client needs nothing but this module (no torch).
"""

from __future__ import annotations

import enum
import json
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

MAGIC = b"PHRI"
VERSION = 1
HEADER = struct.Struct("<4sBBBBIHH")
HEADER_SIZE = HEADER.size  # 16
FLAG_FALLBACK = 0x01
#: SAMPLE: the client asks for the effort; FORECAST / ERROR: the reply carries it.
FLAG_EFFORT = 0x02
#: FORECAST: the guard scaled the controller's effort down to its force or rate bound.
FLAG_EFFORT_LIMITED = 0x04
#: FORECAST / ERROR: the effort is the safe effort, not one computed from the sample.
FLAG_EFFORT_SAFE = 0x08
#: SAMPLE: take u_h from the WRENCH stream at the sample's time (its own u_h is ignored).
FLAG_WRENCH_STREAM = 0x04

#: Default endpoint: TCP on the loopback interface (works on every OS; ``ipc://`` is a
#: little faster on Linux).
DEFAULT_ENDPOINT = "tcp://127.0.0.1:5557"

#: ZeroMQ transports the server binds to.
TRANSPORTS = ("tcp://", "ipc://", "inproc://")


class ServeError(ValueError):
    """The server cannot start: a bad endpoint or option, an endpoint in use, a bad record folder.

    Attributes:
        option: The :func:`phri_intent.runtime.server.serve` argument at fault (the CLI
            names its flag: ``reference_index`` is ``--reference-index``), or None.
    """

    def __init__(self, message: str, option: str | None = None) -> None:
        super().__init__(message)
        self.option = option


def check_endpoint(endpoint: str) -> str:
    """Refuse an endpoint ZeroMQ cannot bind before anything is loaded.

    Args:
        endpoint: ``tcp://HOST:PORT``, ``ipc://PATH`` or ``inproc://NAME``.

    Returns:
        The endpoint.

    Raises:
        ServeError: Another transport, or a TCP endpoint without a port in 1-65535.
    """
    if not isinstance(endpoint, str) or not endpoint.startswith(TRANSPORTS):
        raise ServeError(
            f"endpoint {endpoint!r}: expected tcp://HOST:PORT (e.g. {DEFAULT_ENDPOINT}), "
            "ipc://PATH or inproc://NAME",
            "endpoint",
        )
    rest = endpoint.split("://", 1)[1]
    if not rest:
        raise ServeError(f"endpoint {endpoint!r}: nothing after the transport", "endpoint")
    if endpoint.startswith("tcp://"):
        host, _, port = rest.rpartition(":")
        if not host or not (port.isdigit() and 1 <= int(port) <= 65535) and port != "*":
            raise ServeError(
                f"endpoint {endpoint!r}: expected tcp://HOST:PORT with a port in 1-65535",
                "endpoint",
            )
    return endpoint


class MsgType(enum.IntEnum):
    """Message types (header byte 5)."""

    SAMPLE = 1
    RESET = 2
    INFO = 3
    WRENCH = 4
    FORECAST = 0x81
    OK = 0x82
    INFO_REPLY = 0x83
    ERROR = 0xFF


class ErrorCode(enum.IntEnum):
    """Codes of an ERROR reply (header bytes 14-15)."""

    MALFORMED = 1  # too short, bad magic, unknown type, payload size mismatch
    VERSION = 2  # unsupported protocol version
    DOF = 3  # dof differs from the model's
    TIME = 4  # time not after the previous sample's (send RESET first)
    INPUT = 5  # other unusable input (e.g. non-finite time, first sample non-finite)
    MODEL = 6  # the model did not load; every request gets this
    INTERNAL = 7  # unexpected server error


class ProtocolError(ValueError):
    """A frame does not follow the wire format; ``code`` says which way."""

    def __init__(self, message: str, code: ErrorCode = ErrorCode.MALFORMED) -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class Header:
    """The decoded 16-byte header."""

    version: int
    type: int
    dof: int
    flags: int
    seq: int
    n: int
    code: int


@dataclass(frozen=True, eq=False)
class SampleMsg:
    """A decoded SAMPLE request: arrays of shape (dof,), ``ref_future`` (n, dof) or None."""

    seq: int
    t: float
    x: np.ndarray
    xd: np.ndarray
    u_h: np.ndarray
    x_ref_r: np.ndarray
    ref_future: np.ndarray | None
    want_effort: bool = False
    wrench_stream: bool = False


@dataclass(frozen=True, eq=False)
class WrenchMsg:
    """A decoded WRENCH request: ``t`` (n,) s and ``u_h`` (n, dof) N."""

    seq: int
    t: np.ndarray
    u_h: np.ndarray


@dataclass(frozen=True, eq=False)
class ForecastMsg:
    """A decoded FORECAST reply.

    ``horizon`` (n, dof) m, ``reference`` (dof,) m, ``effort`` (dof,) N when the sample
    asked for it, else None; ``effort_limited`` / ``effort_safe``: flag bits 2 / 3.
    """

    seq: int
    t: float
    latency_s: float
    horizon: np.ndarray
    reference: np.ndarray
    fallback: bool
    reason: str
    effort: np.ndarray | None = None
    effort_limited: bool = False
    effort_safe: bool = False


def _header(
    mtype: MsgType, dof: int, seq: int, *, flags: int = 0, n: int = 0, code: int = 0
) -> bytes:
    return HEADER.pack(MAGIC, VERSION, int(mtype), dof, flags, seq & 0xFFFFFFFF, n, code)


def decode_header(frame: bytes) -> Header:
    """Decode and check the header of any frame.

    Raises:
        ProtocolError: Shorter than 16 bytes, wrong magic, or an unsupported version.
    """
    if len(frame) < HEADER_SIZE:
        raise ProtocolError(
            f"frame of {len(frame)} bytes is shorter than the {HEADER_SIZE}-byte header"
        )
    magic, version, mtype, dof, flags, seq, n, code = HEADER.unpack_from(frame)
    if magic != MAGIC:
        raise ProtocolError(f"bad magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise ProtocolError(
            f"protocol version {version} not supported, this server speaks {VERSION}",
            ErrorCode.VERSION,
        )
    return Header(version, mtype, dof, flags, seq, n, code)


def _floats(frame: bytes, offset: int, count: int) -> np.ndarray:
    return np.frombuffer(frame, dtype="<f8", count=count, offset=offset).astype(np.float64)


# ---------------------------------------------------------------------- requests
def encode_sample(
    seq: int,
    t: float,
    x: np.ndarray,
    xd: np.ndarray,
    u_h: np.ndarray,
    x_ref_r: np.ndarray,
    ref_future: np.ndarray | None = None,
    *,
    want_effort: bool = False,
    wrench_stream: bool = False,
) -> bytes:
    """Encode a SAMPLE request (arrays (dof,), ``ref_future`` (n, dof)).

    ``want_effort`` asks for the controller's effort in the reply (flag bit 1);
    ``wrench_stream`` for u_h from the WRENCH stream (flag bit 2; ``u_h`` is then sent
    but not used).
    """
    parts = [np.asarray(a, dtype="<f8").ravel() for a in (x, xd, u_h, x_ref_r)]
    dof = parts[0].size
    for name, p in zip(("xd", "u_h", "x_ref_r"), parts[1:], strict=True):
        if p.size != dof:
            raise ProtocolError(f"{name} has {p.size} values, x has {dof}", ErrorCode.DOF)
    n = 0
    body = [np.array([t], dtype="<f8"), *parts]
    if ref_future is not None:
        rf = np.asarray(ref_future, dtype="<f8")
        if rf.ndim != 2 or rf.shape[1] != dof:
            raise ProtocolError(f"ref_future must have shape (n, {dof}), got {rf.shape}")
        n = rf.shape[0]
        body.append(rf.ravel())
    flags = (FLAG_EFFORT if want_effort else 0) | (FLAG_WRENCH_STREAM if wrench_stream else 0)
    return _header(MsgType.SAMPLE, dof, seq, flags=flags, n=n) + np.concatenate(body).tobytes()


def encode_wrench(seq: int, t: np.ndarray, u_h: np.ndarray) -> bytes:
    """Encode a WRENCH request: ``t`` (n,) s, ``u_h`` (n, dof) N, n in [1, 65535]."""
    t = np.asarray(t, dtype="<f8").ravel()
    u = np.asarray(u_h, dtype="<f8")
    if not 1 <= t.size <= 0xFFFF:
        raise ProtocolError(f"WRENCH carries 1 to 65535 samples, got {t.size}")
    if u.ndim != 2 or u.shape[0] != t.size:
        raise ProtocolError(f"u_h must have shape ({t.size}, dof), got {u.shape}")
    rows = np.concatenate([t[:, None], u], axis=1)
    return _header(MsgType.WRENCH, u.shape[1], seq, n=t.size) + rows.tobytes()


def decode_wrench(frame: bytes, h: Header) -> WrenchMsg:
    """Decode a WRENCH request.

    Raises:
        ProtocolError: No rows, or a payload size that does not match dof and n.
    """
    d, n = h.dof, h.n
    want = 8 * n * (1 + d)
    if d < 1 or n < 1 or len(frame) - HEADER_SIZE != want:
        raise ProtocolError(
            f"WRENCH payload is {len(frame) - HEADER_SIZE} bytes for dof={d}, n={n}: expected "
            f"{want} = 8 * n * (1 + dof), n >= 1 rows of t, u_h"
        )
    rows = _floats(frame, HEADER_SIZE, n * (1 + d)).reshape(n, 1 + d)
    return WrenchMsg(seq=h.seq, t=rows[:, 0].copy(), u_h=rows[:, 1:].copy())


def encode_reset(seq: int = 0, dof: int = 0) -> bytes:
    """Encode a RESET request."""
    return _header(MsgType.RESET, dof, seq)


def encode_info(seq: int = 0) -> bytes:
    """Encode an INFO request."""
    return _header(MsgType.INFO, 0, seq)


def decode_sample(frame: bytes, h: Header | None = None) -> SampleMsg:
    """Decode a SAMPLE request.

    Raises:
        ProtocolError: The payload size does not match the header's dof and n.
    """
    h = decode_header(frame) if h is None else h
    if h.type != MsgType.SAMPLE:
        raise ProtocolError(f"message type {h.type} is not SAMPLE ({int(MsgType.SAMPLE)})")
    d = h.dof
    if d < 1:
        raise ProtocolError("SAMPLE with dof = 0", ErrorCode.DOF)
    want = 8 * (1 + 4 * d + h.n * d)
    got = len(frame) - HEADER_SIZE
    if got != want:
        raise ProtocolError(
            f"SAMPLE payload is {got} bytes, expected {want} = 8 * (1 + 4*dof + n*dof) for "
            f"dof={d}, n={h.n} (truncated or wrong dof?)"
        )
    v = _floats(frame, HEADER_SIZE, 1 + 4 * d + h.n * d)
    ref = v[1 + 4 * d :].reshape(h.n, d) if h.n else None
    return SampleMsg(
        seq=h.seq,
        t=float(v[0]),
        x=v[1 : 1 + d],
        xd=v[1 + d : 1 + 2 * d],
        u_h=v[1 + 2 * d : 1 + 3 * d],
        x_ref_r=v[1 + 3 * d : 1 + 4 * d],
        ref_future=ref,
        want_effort=bool(h.flags & FLAG_EFFORT),
        wrench_stream=bool(h.flags & FLAG_WRENCH_STREAM),
    )


# ---------------------------------------------------------------------- replies
def encode_forecast(
    seq: int,
    t: float,
    latency_s: float,
    horizon: np.ndarray,
    reference: np.ndarray,
    *,
    fallback: bool,
    reason: str | None,
    effort: np.ndarray | None = None,
    effort_limited: bool = False,
    effort_safe: bool = False,
) -> bytes:
    """Encode a FORECAST reply (``horizon`` (n, dof), ``reference`` (dof,)).

    ``effort`` (dof,) N, or None: without it the frame is that of a server without a
    controller, byte for byte. ``effort_limited`` / ``effort_safe`` set flag bits 2 / 3
    (with an effort only).
    """
    hz = np.asarray(horizon, dtype="<f8")
    n, dof = hz.shape
    flags = (FLAG_FALLBACK if fallback else 0) | (FLAG_EFFORT if effort is not None else 0)
    if effort is not None:
        flags |= (FLAG_EFFORT_LIMITED if effort_limited else 0) | (
            FLAG_EFFORT_SAFE if effort_safe else 0
        )
    head = _header(MsgType.FORECAST, dof, seq, flags=flags, n=n)
    parts = [
        np.array([t, latency_s], dtype="<f8"),
        hz.ravel(),
        np.asarray(reference, "<f8").ravel(),
    ]
    if effort is not None:
        eff = np.asarray(effort, "<f8").ravel()
        if eff.size != dof:
            raise ProtocolError(f"effort has {eff.size} values, the forecast has dof {dof}")
        parts.append(eff)
    nums = np.concatenate(parts)
    return head + nums.tobytes() + (reason or "").encode("utf-8")


def decode_forecast(frame: bytes) -> ForecastMsg:
    """Decode a FORECAST reply.

    Raises:
        ProtocolError: Not a FORECAST frame or truncated.
    """
    h = decode_header(frame)
    if h.type != MsgType.FORECAST:
        raise ProtocolError(f"message type {h.type} is not FORECAST")
    n, d = h.n, h.dof
    has_effort = bool(h.flags & FLAG_EFFORT)
    count = 2 + n * d + d + (d if has_effort else 0)
    if len(frame) < HEADER_SIZE + 8 * count:
        raise ProtocolError(f"FORECAST of {len(frame)} bytes is truncated (n={n}, dof={d})")
    v = _floats(frame, HEADER_SIZE, count)
    end = 2 + n * d + d
    return ForecastMsg(
        seq=h.seq,
        t=float(v[0]),
        latency_s=float(v[1]),
        horizon=v[2 : 2 + n * d].reshape(n, d),
        reference=v[2 + n * d : end],
        fallback=bool(h.flags & FLAG_FALLBACK),
        reason=frame[HEADER_SIZE + 8 * count :].decode("utf-8", errors="replace"),
        effort=v[end:] if has_effort else None,
        effort_limited=has_effort and bool(h.flags & FLAG_EFFORT_LIMITED),
        effort_safe=has_effort and bool(h.flags & FLAG_EFFORT_SAFE),
    )


def encode_ok(seq: int) -> bytes:
    """Encode an OK reply."""
    return _header(MsgType.OK, 0, seq)


def encode_error(
    seq: int, code: ErrorCode, message: str, effort: np.ndarray | None = None
) -> bytes:
    """Encode an ERROR reply; ``effort`` (dof,) N: the safe effort it carries, or None."""
    if effort is None:
        return _header(MsgType.ERROR, 0, seq, code=int(code)) + message.encode("utf-8")
    eff = np.asarray(effort, "<f8").ravel()
    head = _header(
        MsgType.ERROR, eff.size, seq, flags=FLAG_EFFORT | FLAG_EFFORT_SAFE, code=int(code)
    )
    return head + eff.tobytes() + message.encode("utf-8")


def encode_info_reply(seq: int, info: dict[str, Any]) -> bytes:
    """Encode an INFO reply carrying ``info`` as JSON."""
    return _header(MsgType.INFO_REPLY, 0, seq) + json.dumps(info).encode("utf-8")


def _error_effort_size(h: Header, frame: bytes) -> int:
    if not h.flags & FLAG_EFFORT:
        return 0
    if len(frame) < HEADER_SIZE + 8 * h.dof:
        raise ProtocolError(f"ERROR of {len(frame)} bytes is truncated (an effort of dof={h.dof})")
    return h.dof


def decode_error(frame: bytes) -> tuple[ErrorCode | int, str]:
    """Decode an ERROR reply into (code, message) (see :func:`decode_error_effort`)."""
    h = decode_header(frame)
    try:
        code: ErrorCode | int = ErrorCode(h.code)
    except ValueError:
        code = h.code
    start = HEADER_SIZE + 8 * _error_effort_size(h, frame)
    return code, frame[start:].decode("utf-8", errors="replace")


def decode_error_effort(frame: bytes) -> np.ndarray | None:
    """The safe effort (dof,) N an ERROR reply carries, or None."""
    h = decode_header(frame)
    d = _error_effort_size(h, frame)
    return _floats(frame, HEADER_SIZE, d) if d else None
