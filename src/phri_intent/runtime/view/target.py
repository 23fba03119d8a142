"""Where a view goes: the native viewer, a ``.rrd`` file or a remote viewer (``--view``).

rerun-sdk is imported here only, inside :func:`import_rerun`; see :mod:`phri_intent.runtime.view`.
"""

from __future__ import annotations

import os
import socket
import sys
from pathlib import Path
from typing import Any

from phri_intent.runtime.view.sink import FLUSH_EVERY, TRAIL, TRAIL_EVERY, ForecastView

#: The ``--view`` value meaning "spawn or connect to the native viewer".
VIEWER = "viewer"
#: The port a local viewer listens on (rerun's default), where ``--view`` finds one.
VIEWER_PORT = 9876
_INSTALL = "pip install 'phri-intent[view]'  (or: pip install 'rerun-sdk>=0.46,<0.47')"


class ViewUnavailableError(ImportError):
    """rerun-sdk cannot be imported; the message says how to install it."""


class ViewTargetError(ValueError):
    """A ``--view`` target that is neither the viewer, a new ``.rrd`` file nor a URL."""


def import_rerun() -> Any:
    """Import rerun-sdk (lazily: only a view needs it).

    Raises:
        ViewUnavailableError: With how to install it.
    """
    try:
        import rerun
    except ImportError as e:
        raise ViewUnavailableError(
            f"--view needs rerun-sdk, which is not importable ({e}): {_INSTALL}"
        ) from e
    return rerun


def check_view_target(target: str, flag: str = "--view") -> tuple[str, str | Path]:
    """What a ``--view`` target means: ``("viewer", "")``, ``("file", path)`` or ``("url", url)``.

    Checked before any long work, so a bad target fails at once.

    Raises:
        ViewTargetError: Naming ``flag``, the value and what is allowed.
    """
    if target == VIEWER:
        return "viewer", ""
    if target.startswith(("rerun+http://", "rerun+https://", "rerun://")):
        return "url", target
    path = Path(target)
    if path.suffix != ".rrd":
        raise ViewTargetError(
            f"{flag} takes no value (open the viewer), FILE.rrd (record to a file) or "
            f"rerun+http://HOST:PORT/proxy (a running viewer), got {target!r}"
        )
    if path.is_dir():
        raise ViewTargetError(f"{flag} {path} is a folder; expected a new .rrd file")
    if path.exists():
        raise ViewTargetError(
            f"{flag} {path} exists; remove it or name another file (a recording is never "
            "overwritten)"
        )
    if not path.parent.is_dir():
        raise ViewTargetError(f"{flag} {path}: its folder {path.parent} does not exist")
    return "file", path


def _viewer_listening(port: int = VIEWER_PORT) -> bool:
    """Whether something accepts connections on the viewer's local port."""
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


def _has_display() -> bool:
    """Whether a native window can open (always assumed off Linux)."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def open_view(
    target: str = VIEWER,
    *,
    flag: str = "--view",
    name: str | None = None,
    flush_every: int = FLUSH_EVERY,
    trail: int = TRAIL,
    trail_every: int = TRAIL_EVERY,
) -> ForecastView:
    """Open a view: the native viewer, a ``.rrd`` recording or a remote viewer.

    Args:
        target: :data:`VIEWER`, ``FILE.rrd`` or ``rerun+http://HOST:PORT/proxy``.
        flag: The command-line flag that gave ``target``, for error messages.
        name: The recording's name in the viewer (e.g. the command).
        flush_every: Steps stored before they are sent (>= 1).
        trail: Samples each trail covers (>= 2).
        trail_every: A trail keeps one position in this many samples (>= 1).

    Raises:
        ViewTargetError: A bad target (named with ``flag``).
        ViewUnavailableError: rerun-sdk is not installed.
    """
    kind, where = check_view_target(target, flag)
    rr = import_rerun()
    if kind == "viewer" and not _viewer_listening() and not _has_display():
        raise ViewTargetError(
            f"{flag}: no viewer is running on port {VIEWER_PORT} and there is no display "
            "(DISPLAY / WAYLAND_DISPLAY unset) to start one on; record with "
            f"{flag} FILE.rrd, or stream to a viewer elsewhere with "
            f"{flag} rerun+http://HOST:{VIEWER_PORT}/proxy"
        )
    stream = rr.RecordingStream("phri_intent")
    try:
        if kind == "file":
            stream.save(str(where))
        elif kind == "url":
            stream.connect_grpc(str(where))
        else:  # connects to the viewer on VIEWER_PORT if there is one, else starts one
            stream.spawn(port=VIEWER_PORT)
    except Exception as e:  # a viewer that does not start, a file that cannot be made
        raise ViewTargetError(f"{flag} {target}: rerun could not open it: {e}") from e
    if name:
        stream.send_recording_name(name)
    return ForecastView(stream, rr, flush_every=flush_every, trail=trail, trail_every=trail_every)


def read_counts(path: str | Path) -> dict[str, int]:
    """Rows per entity of a ``.rrd`` recording, read with rerun's own reader.

    Args:
        path: The recording.

    Returns:
        ``{entity path without the leading '/': rows}``, static rows left out.

    Raises:
        ViewUnavailableError: rerun-sdk is not installed.
    """
    rr = import_rerun()
    counts: dict[str, int] = {}
    for chunk in rr.chunk.RrdReader(str(path)).stream():
        if chunk.is_static:
            continue
        key = chunk.entity_path.lstrip("/")
        counts[key] = counts.get(key, 0) + chunk.num_rows
    return counts
