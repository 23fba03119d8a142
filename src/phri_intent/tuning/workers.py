"""Who runs a trial, and what happens to the trials of a worker that died.

Each trial records which process runs it (host, boot, pid, process start time) and, for
storages without a native heartbeat (journal files), refreshes a heartbeat in its user
attributes (:class:`Heartbeat`). Every worker, before each trial, fails RUNNING trials
whose process is gone (same host) or whose heartbeat is older than the grace period (any
host) (:func:`fail_dead_trials`), and takes over a reservation whose worker died before
starting it (:func:`claim_trial`).
"""

from __future__ import annotations

import contextlib
import os
import socket
import threading
import time
import warnings
from pathlib import Path
from typing import Any

import optuna
from optuna.study import Study
from optuna.trial import Trial, TrialState

#: User attribute of a trial: the identity of the worker that claimed it.
ATTR_WORKER = "phri_worker"
#: User attribute of a trial: the time (s since the epoch) of its last heartbeat.
ATTR_HEARTBEAT = "phri_heartbeat"


def _boot_id() -> str:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return ""


def _process_start(pid: int) -> str | None:
    """Start time of a process (clock ticks since boot) or None if unknown / not running."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    # Field 22; the command name (field 2) may hold spaces, so split after its ')'.
    return stat.rsplit(")", 1)[1].split()[19]


def worker_identity() -> dict[str, Any]:
    """This process: host, boot id, pid and start time (clock ticks since boot)."""
    pid = os.getpid()
    return {
        "host": socket.gethostname(),
        "boot": _boot_id(),
        "pid": pid,
        "start": _process_start(pid),
    }


def same_host(worker: dict[str, Any]) -> bool:
    """True when ``worker`` (a :func:`worker_identity`) ran on this host since its boot."""
    return worker.get("host") == socket.gethostname() and worker.get("boot") == _boot_id()


def process_alive(worker: dict[str, Any]) -> bool:
    """True when the process of ``worker`` (on this host) still runs."""
    pid = int(worker.get("pid", -1))
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # exists, owned by someone else
    start = worker.get("start")
    # A recycled pid belongs to a process that started at another time.
    return start is None or _process_start(pid) in (start, None)


def fail_dead_trials(study: Study, *, grace_period: int = 120) -> list[int]:
    """Mark RUNNING trials whose worker is gone as FAIL, so the study stays usable.

    A trial is dead when its worker ran on this host (same boot) and that process no
    longer exists, or, for storages without a native heartbeat (journal files), when its
    last heartbeat is older than ``grace_period``. RDB storages also run Optuna's own
    heartbeat check (:func:`optuna.storages.fail_stale_trials`).

    Args:
        study: The study to clean.
        grace_period: Seconds without heartbeat after which a trial counts as dead.

    Returns:
        The numbers of the trials that this call marked FAIL.
    """
    native = isinstance(study._storage, optuna.storages._heartbeat.BaseHeartbeat)  # noqa: SLF001
    if native:
        with contextlib.suppress(Exception), warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            optuna.storages.fail_stale_trials(study)
    now = time.time()
    failed: list[int] = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        worker = t.user_attrs.get(ATTR_WORKER)
        if isinstance(worker, dict) and same_host(worker):
            dead = not process_alive(worker)
        elif native:
            dead = False  # left to the database heartbeat
        else:
            beat = t.user_attrs.get(ATTR_HEARTBEAT)
            if beat is None and t.datetime_start is not None:
                beat = t.datetime_start.timestamp()
            dead = beat is not None and now - float(beat) > grace_period
        if dead:
            try:
                study.tell(t.number, state=TrialState.FAIL, skip_if_finished=True)
            except Exception:  # another worker failed it first
                continue
            failed.append(t.number)
    return failed


class Heartbeat:
    """Refreshes a trial's heartbeat user attribute from a daemon thread."""

    def __init__(self, trial: Trial, interval: float):
        self._trial = trial
        self._interval = interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="phri-heartbeat")

    def _run(self) -> None:
        while not self._stop.wait(self._interval):
            with contextlib.suppress(Exception):  # storage hiccup: next beat retries
                self._trial.set_user_attr(ATTR_HEARTBEAT, time.time())

    def __enter__(self) -> Heartbeat:
        self._trial.set_user_attr(ATTR_HEARTBEAT, time.time())
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def claim_trial(study: Study, n_trials: int, me: dict[str, Any]) -> bool:
    """Reserve one trial of the budget as a WAITING trial (call under the claim lock).

    Returns:
        False when the study's budget is used up.
    """
    live = study.get_trials(
        deepcopy=False,
        states=(TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING, TrialState.WAITING),
    )
    for t in live:
        # A reservation whose worker died before it started the trial: take it over.
        claim = t.user_attrs.get(ATTR_WORKER)
        if t.state == TrialState.WAITING and isinstance(claim, dict) and same_host(claim):
            if not process_alive(claim):
                study._storage.set_trial_user_attr(t._trial_id, ATTR_WORKER, me)  # noqa: SLF001
                return True
    if len(live) >= n_trials:
        return False
    study.enqueue_trial({}, user_attrs={ATTR_WORKER: me})
    return True
