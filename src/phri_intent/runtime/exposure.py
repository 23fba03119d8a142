"""Who may talk to the forecast server: loopback by default, anything else authenticated.

The server binds loopback (``tcp://127.0.0.1:PORT``, ``tcp://[::1]:PORT``,
``tcp://localhost:PORT``), an ``ipc://`` path or an ``inproc://`` name unless
:attr:`Exposure.allow_remote` is set (``serve --allow-remote``). A non-loopback endpoint
(``tcp://*:PORT``, ``tcp://0.0.0.0:PORT``, an interface's address or name) also needs
ZeroMQ's own security, one of:

* **CURVE** (:attr:`Exposure.curve_dir`, ``serve --curve-dir DIR``): encrypted and
  authenticated. ``DIR`` holds the server's key pair (``server.key`` and
  ``server.key_secret``, as ``zmq.auth.create_certificates(DIR, "server")`` writes them)
  and the public keys (``*.key``) of the clients allowed in; a client needs its own key
  pair and the server's public key (:func:`secure_client`). Needs libzmq with libsodium
  (``zmq.has("curve")``).
* **a shared secret** (:attr:`Exposure.secret_file`, ``serve --secret-file FILE``): ZeroMQ's
  PLAIN mechanism, user :data:`PLAIN_USER` with the file's content (stripped, at least
  :data:`MIN_SECRET_CHARS` characters) as the password. It authenticates but does not
  encrypt (the secret crosses the network in clear): use it on a trusted network only,
  CURVE elsewhere.

Either may also be given on a local endpoint. A client whose credentials do not match is
dropped by the server's ZAP handler without a reply (its request times out). This module
imports ZeroMQ only (no torch): the client uses it too.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from phri_intent.runtime.protocol import ServeError

#: PLAIN user name of the shared-secret mechanism.
PLAIN_USER = "phri"
#: Shortest shared secret accepted (characters).
MIN_SECRET_CHARS = 16


def is_local(endpoint: str) -> bool:
    """Whether ``endpoint`` can be reached from this machine only.

    ``ipc://`` and ``inproc://`` are; a ``tcp://`` endpoint is when its host is a loopback
    address (``127.0.0.0/8``, ``::1``) or ``localhost``.
    """
    if not endpoint.startswith("tcp://"):
        return endpoint.startswith(("ipc://", "inproc://"))
    host = endpoint[len("tcp://") :].rpartition(":")[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # "*", an interface name, a host name
        return False


def read_secret(path: str | Path) -> str:
    """The shared secret in ``path`` (stripped).

    Raises:
        ServeError: The file is missing, unreadable, not UTF-8 or too short (option
            ``secret_file``).
    """
    p = Path(path)
    try:
        secret = p.read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise ServeError(f"{p}: cannot read the shared secret ({exc})", "secret_file") from exc
    if len(secret) < MIN_SECRET_CHARS:
        raise ServeError(
            f"{p}: the shared secret has {len(secret)} characters; at least "
            f"{MIN_SECRET_CHARS} are needed",
            "secret_file",
        )
    return secret


def _curve_keys(folder: Path) -> tuple[bytes, bytes]:
    """The server's (public, secret) CURVE keys in ``folder``; ServeError otherwise."""
    import zmq
    import zmq.auth

    if not zmq.has("curve"):
        raise ServeError(
            "this libzmq has no CURVE support (zmq.has('curve') is False; it needs "
            "libsodium): use --secret-file, or a pyzmq wheel built with libsodium",
            "curve_dir",
        )
    secret_file = folder / "server.key_secret"
    if not folder.is_dir() or not secret_file.is_file():
        raise ServeError(
            f"{folder}: expected a folder with server.key_secret and the clients' public "
            "*.key files (zmq.auth.create_certificates)",
            "curve_dir",
        )
    try:
        public, secret = zmq.auth.load_certificate(secret_file)
    except (OSError, ValueError) as exc:
        raise ServeError(f"{secret_file}: not a CURVE secret key ({exc})", "curve_dir") from exc
    if secret is None:
        raise ServeError(f"{secret_file}: holds no secret key", "curve_dir")
    clients = [k for k in folder.glob("*.key") if k.name != "server.key"]
    if not clients:
        raise ServeError(
            f"{folder}: no client public key (*.key besides server.key): nobody could connect",
            "curve_dir",
        )
    return public, secret


@dataclass(frozen=True)
class Exposure:
    """Who may connect (see the module docstring).

    Attributes:
        allow_remote: Allow an endpoint reachable from other machines.
        secret_file: File holding the shared secret (PLAIN), or None.
        curve_dir: Folder of CURVE keys (the server's pair, the clients' public keys), or
            None.
    """

    allow_remote: bool = False
    secret_file: str | Path | None = None
    curve_dir: str | Path | None = None

    def check(self, endpoint: str) -> None:
        """Refuse an endpoint this exposure does not allow, before anything is loaded.

        Raises:
            ServeError: A non-loopback endpoint without ``allow_remote`` (option
                ``endpoint``), ``allow_remote`` without authentication or with both kinds
                (option ``allow_remote``), or a bad secret file or key folder.
        """
        if self.secret_file is not None and self.curve_dir is not None:
            raise ServeError("give a shared secret or CURVE keys, not both", "secret_file")
        if not is_local(endpoint):
            if not self.allow_remote:
                raise ServeError(
                    f"endpoint {endpoint!r} is reachable from other machines (not loopback); "
                    "pass --allow-remote with --curve-dir DIR or --secret-file FILE to open "
                    f"it, or bind loopback (e.g. tcp://127.0.0.1:PORT)",
                    "endpoint",
                )
            if self.secret_file is None and self.curve_dir is None:
                raise ServeError(
                    f"endpoint {endpoint!r} is open to other machines: it needs "
                    "authentication, --curve-dir DIR (CURVE, encrypted) or --secret-file "
                    "FILE (a shared secret)",
                    "allow_remote",
                )
        if self.secret_file is not None:
            read_secret(self.secret_file)
        if self.curve_dir is not None:
            _curve_keys(Path(self.curve_dir))

    @property
    def secured(self) -> bool:
        """Whether connections are authenticated."""
        return self.secret_file is not None or self.curve_dir is not None


def secure_server(ctx: Any, sock: Any, exposure: Exposure) -> Any:
    """Start ZeroMQ's authenticator on ``ctx`` and make ``sock`` (not yet bound) require it.

    Args:
        ctx: The socket's ``zmq.Context`` (one authenticator per context).
        sock: The server socket, before ``bind``.
        exposure: A checked exposure with a secret or CURVE keys.

    Returns:
        The running ``ThreadAuthenticator`` (call ``stop()`` when the server stops), or
        None when ``exposure`` authenticates nobody.
    """
    if not exposure.secured:
        return None
    import zmq
    from zmq.auth.thread import ThreadAuthenticator

    auth = ThreadAuthenticator(ctx)
    auth.start()
    if exposure.curve_dir is not None:
        folder = Path(exposure.curve_dir)
        public, secret = _curve_keys(folder)
        auth.configure_curve(domain="*", location=str(folder))
        sock.setsockopt(zmq.CURVE_SERVER, 1)
        sock.setsockopt(zmq.CURVE_PUBLICKEY, public)
        sock.setsockopt(zmq.CURVE_SECRETKEY, secret)
    else:
        assert exposure.secret_file is not None
        auth.configure_plain(domain="*", passwords={PLAIN_USER: read_secret(exposure.secret_file)})
        sock.setsockopt(zmq.PLAIN_SERVER, 1)
    return auth


def secure_client(
    sock: Any,
    *,
    secret: str | None = None,
    curve_secret_file: str | Path | None = None,
    curve_server_public_file: str | Path | None = None,
) -> None:
    """Give a client socket (not yet connected) the credentials of a secured server.

    Args:
        sock: The REQ socket.
        secret: The shared secret (PLAIN), or None.
        curve_secret_file: The client's ``*.key_secret`` (CURVE), or None.
        curve_server_public_file: The server's ``server.key`` (CURVE), with the above.

    Raises:
        ValueError: Both kinds, or only one of the two CURVE files.
    """
    import zmq
    import zmq.auth

    curve = (curve_secret_file, curve_server_public_file)
    if secret is not None and any(c is not None for c in curve):
        raise ValueError("give a shared secret or CURVE keys, not both")
    if secret is not None:
        sock.setsockopt(zmq.PLAIN_USERNAME, PLAIN_USER.encode())
        sock.setsockopt(zmq.PLAIN_PASSWORD, secret.encode("utf-8"))
        return
    if all(c is None for c in curve):
        return
    if curve_secret_file is None or curve_server_public_file is None:
        raise ValueError("CURVE needs the client's secret key file and the server's public key")
    public, private = zmq.auth.load_certificate(curve_secret_file)
    server_public, _ = zmq.auth.load_certificate(curve_server_public_file)
    if private is None:
        raise ValueError(f"{curve_secret_file}: holds no secret key")
    sock.setsockopt(zmq.CURVE_PUBLICKEY, public)
    sock.setsockopt(zmq.CURVE_SECRETKEY, private)
    sock.setsockopt(zmq.CURVE_SERVERKEY, server_public)
