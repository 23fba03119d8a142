"""What the kill -9 bench looks at on disk: the writers' temporaries and the dataset state."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from phri_intent.data import storage

#: The command line of the ``phri-intent`` CLI in this interpreter.
CLI = [sys.executable, "-m", "phri_intent.cli"]


def hidden(folder: Path) -> list[str]:
    """Names of the hidden entries of ``folder`` (the writers' temporaries)."""
    return (
        sorted(p.name for p in folder.iterdir() if p.name.startswith("."))
        if folder.is_dir()
        else []
    )


def temporaries_of(folder: Path, name: str, pid: int) -> list[str]:
    """The ``.<name>.tmp-<pid>-*`` / ``.<name>.old-<pid>-*`` entries of process ``pid``."""
    return [
        h for h in hidden(folder) if h.startswith((f".{name}.tmp-{pid}-", f".{name}.old-{pid}-"))
    ]


def watch_temporary(
    proc: subprocess.Popen[bytes], folder: Path, name: str, poll_s: float
) -> tuple[float | None, float | None, float]:
    """Poll ``folder`` every ``poll_s`` s until ``proc`` ends, watching its temporary.

    Returns:
        ``(on, off, end)``: when ``.<name>.tmp-<pid>-*`` first appeared and when it went
        (None where not seen), and when ``proc`` ended; s after the call.
    """
    t0 = time.perf_counter()
    on = off = None
    prefix = f".{name}.tmp-{proc.pid}-"
    while proc.poll() is None:
        present = any(h.startswith(prefix) for h in hidden(folder))
        now = time.perf_counter() - t0
        if present and on is None:
            on = now
        if on is not None and not present and off is None:
            off = now
        time.sleep(poll_s)
    return on, off, time.perf_counter() - t0


def kill_after(
    proc: subprocess.Popen[bytes],
    folder: Path,
    name: str,
    delay: float,
    *,
    aimed: bool,
    hung_s: float,
) -> tuple[float | None, bool]:
    """SIGKILL ``proc`` ``delay`` s after its temporary appears (``aimed``) or after it starts.

    Polls every 0.5 ms; a run still going ``hung_s`` s after the call is killed anyway.

    Returns:
        ``(seen_at, completed)``: the ``perf_counter`` time the temporary
        ``.<name>.tmp-<pid>-*`` was first seen (None where not, or not ``aimed``), and
        whether ``proc`` had exited before the kill.
    """
    start = time.perf_counter()
    prefix = f".{name}.tmp-{proc.pid}-"
    seen_at = None
    while proc.poll() is None:
        now = time.perf_counter()
        if aimed:
            if seen_at is None and any(h.startswith(prefix) for h in hidden(folder)):
                seen_at = now
            if seen_at is not None and now - seen_at >= delay:
                break
        elif now - start >= delay:
            break
        if now - start >= hung_s:
            break  # a hung run: kill it anyway
        time.sleep(0.0005)
    completed = proc.poll() is not None
    kill9(proc)
    return seen_at, completed


def kill9(proc: subprocess.Popen[bytes]) -> None:
    """SIGKILL ``proc`` (if it still runs) and reap it."""
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait()


def dataset_state(ds: Path) -> dict[str, Any]:
    """Whether ``ds`` loads, and how many episodes it holds."""
    if not ds.exists():
        return {"exists": False, "loads": False, "episodes": None, "error": None}
    try:
        eps = storage.load_dataset(ds)
    except Exception as exc:  # noqa: BLE001 - what the bench counts
        return {
            "exists": True,
            "loads": False,
            "episodes": None,
            "error": f"{type(exc).__name__}: {exc}",
        }
    extra = storage.read_metadata(ds)["extra"]
    seed = extra.get("simulate", {}).get("seed")  # which simulate run wrote it
    return {"exists": True, "loads": True, "episodes": len(eps), "error": None, "seed": seed}


def summarise(detail: list[dict[str, Any]]) -> dict[str, Any]:
    """The counts of one half of the bench."""
    return {
        "runs": len(detail),
        "killed": sum(not d["exit_before_kill"] for d in detail),
        "landed_mid_write": sum(bool(d["temporaries_at_kill"]) for d in detail),
        "loadable_after_kill": sum(d["after_kill"]["loads"] for d in detail),
        "no_dataset_after_kill": sum(not d["after_kill"]["exists"] for d in detail),
        "inconsistent_after_kill": sum(not d["consistent_after_kill"] for d in detail),
        "next_run_ok": sum(d["next_run_consistent"] for d in detail),
        "leftovers_after_next_run": sum(bool(d["leftovers_after_next_run"]) for d in detail),
    }
