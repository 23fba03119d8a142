"""Who may connect: loopback unless --allow-remote, then CURVE or a shared secret."""

from __future__ import annotations

import shutil
import socket
import threading
from pathlib import Path

import pytest

from phri_intent.predict.checkpoint import save_checkpoint
from phri_intent.runtime.client import Client
from phri_intent.runtime.exposure import Exposure, is_local
from phri_intent.runtime.protocol import ServeError
from phri_intent.runtime.server import serve

SECRET = "correct horse battery staple"


@pytest.mark.parametrize(
    "endpoint,local",
    [
        ("tcp://127.0.0.1:5557", True),
        ("tcp://127.0.0.2:5557", True),
        ("tcp://localhost:5557", True),
        ("tcp://[::1]:5557", True),
        ("ipc:///tmp/x.ipc", True),
        ("inproc://x", True),
        ("tcp://*:5557", False),
        ("tcp://0.0.0.0:5557", False),
        ("tcp://192.168.1.10:5557", False),
        ("tcp://eth0:5557", False),
    ],
)
def test_loopback_is_told_from_the_rest(endpoint: str, local: bool) -> None:
    assert is_local(endpoint) is local


def test_a_remote_endpoint_needs_allow_remote_and_authentication(tmp_path: Path) -> None:
    with pytest.raises(ServeError, match="--allow-remote") as err:
        Exposure().check("tcp://*:5557")
    assert err.value.option == "endpoint"
    with pytest.raises(ServeError, match="needs authentication") as err:
        Exposure(allow_remote=True).check("tcp://0.0.0.0:5557")
    assert err.value.option == "allow_remote"
    secret = tmp_path / "s"
    secret.write_text(SECRET)
    Exposure(allow_remote=True, secret_file=secret).check("tcp://0.0.0.0:5557")
    with pytest.raises(ServeError, match="not both"):
        Exposure(True, secret, tmp_path).check("tcp://0.0.0.0:5557")
    secret.write_text("short")
    with pytest.raises(ServeError, match="at least 16") as err:
        Exposure(allow_remote=True, secret_file=secret).check("tcp://0.0.0.0:5557")
    assert err.value.option == "secret_file"
    with pytest.raises(ServeError, match="server.key_secret") as err:
        Exposure(allow_remote=True, curve_dir=tmp_path).check("tcp://0.0.0.0:5557")
    assert err.value.option == "curve_dir"


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _serving(tmp_path: Path, model: object, exposure: Exposure):  # noqa: ANN202
    ckpt = save_checkpoint(tmp_path / "model.pt", model)  # type: ignore[arg-type]
    endpoint = f"tcp://127.0.0.1:{_port()}"
    stop = threading.Event()
    th = threading.Thread(
        target=serve, args=(ckpt, endpoint, None, stop), kwargs={"exposure": exposure}
    )
    th.start()
    return endpoint, stop, th


def test_shared_secret_lets_in_only_who_knows_it(tmp_path: Path, small_lstm) -> None:
    secret = tmp_path / "secret"
    secret.write_text(SECRET + "\n")
    endpoint, stop, th = _serving(tmp_path, small_lstm, Exposure(secret_file=secret))
    try:
        with Client(endpoint, timeout_s=5.0, secret=SECRET) as ok:
            assert ok.info()["protocol_version"] == 1
        with Client(endpoint, timeout_s=0.5, secret="wrong " + SECRET) as bad:
            with pytest.raises(TimeoutError):
                bad.info()
        with Client(endpoint, timeout_s=0.5) as anonymous:
            with pytest.raises(TimeoutError):
                anonymous.info()
    finally:
        stop.set()
        th.join(10)
    assert not th.is_alive()


def test_curve_lets_in_only_the_listed_clients(tmp_path: Path, small_lstm) -> None:
    zmq = pytest.importorskip("zmq")
    if not zmq.has("curve"):
        pytest.skip("libzmq without CURVE")
    import zmq.auth

    keys, clients = tmp_path / "keys", tmp_path / "clients"
    keys.mkdir()
    clients.mkdir()
    zmq.auth.create_certificates(keys, "server")
    zmq.auth.create_certificates(clients, "robot")
    zmq.auth.create_certificates(clients, "intruder")
    shutil.copy(clients / "robot.key", keys / "robot.key")  # only the robot is listed
    endpoint, stop, th = _serving(tmp_path, small_lstm, Exposure(curve_dir=keys))
    try:
        robot = Client(
            endpoint,
            timeout_s=5.0,
            curve_secret_file=str(clients / "robot.key_secret"),
            curve_server_public_file=str(keys / "server.key"),
        )
        assert robot.info()["protocol_version"] == 1
        robot.close()
        intruder = Client(
            endpoint,
            timeout_s=0.5,
            curve_secret_file=str(clients / "intruder.key_secret"),
            curve_server_public_file=str(keys / "server.key"),
        )
        with pytest.raises(TimeoutError):
            intruder.info()
        intruder.close()
    finally:
        stop.set()
        th.join(10)
    assert not th.is_alive()
