"""The robot side: the client needs the wire format only, never torch or a predictor."""

from __future__ import annotations

import inspect
import subprocess
import sys

from phri_intent.runtime import protocol as wire
from phri_intent.runtime.client import Client


def test_client_import_pulls_in_no_torch():
    code = (
        "import sys\n"
        "import phri_intent.runtime.client\n"
        "heavy = [m for m in ('torch', 'phri_intent.predict', 'phri_intent.runtime.online') "
        "if m in sys.modules]\n"
        "print(heavy)\n"
        "assert 'torch' not in sys.modules, heavy\n"
        "assert not heavy, heavy\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.strip() == "[]"


def test_client_default_endpoint_is_the_protocol_one():
    default = inspect.signature(Client).parameters["endpoint"].default
    assert default == wire.DEFAULT_ENDPOINT == "tcp://127.0.0.1:5557"
