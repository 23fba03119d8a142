"""kill -9 in the middle of writes: ``phri-intent simulate``, ``serve --record`` and ``train``.

The protocol of ``bench/kill9.py`` (:func:`run_kill9`; parts in
:mod:`~.kill9.simulate`, :mod:`~.kill9.record` and :mod:`~.kill9.train`, what is checked on
disk in :mod:`~.kill9.disk`).

``simulate`` (one dataset folder, every run with ``--force`` so the overwrite path with its
two renames is exercised): three calibration runs of 4 episodes (the smallest, so the
shortest write), not killed, measure the run length and the write window (medians; from
the moment the hidden ``.ds.tmp-<pid>-*`` folder of
:func:`phri_intent.data.storage.save_dataset` appears until it is renamed away; the
driver polls the folder every millisecond). Each killed run (4-20 episodes, drawn) is
watched the same way and gets ``kill -9`` a random delay in [0, 1.25 x the measured
write window] after its temporary appears, so most kills land inside the write and the
rest just after it (a kill before the write finds nothing on disk to break; a run whose
temporary the poller missed ends on its own and counts as not killed). After the kill:
does the dataset load (every sample and episode count checked by
:func:`~phri_intent.data.storage.load_dataset`), and does it hold the episodes of the
previous run or of the killed one, whole (episode count and seed in its metadata)? Then
a next run, not killed, into the same folder: does it load with its own episodes, and
are the hidden temporaries gone?

``serve --record`` (a new record folder per run, a tiny streaming LSTM with random
weights): a client streams episodes of 150-400 samples as fast as the server answers,
with a RESET between them (each one rewrites the dataset with the forecasts, atomically);
odd runs also pass ``--flush-every 64`` (background writes of the episode in progress). A
calibration run, stopped with SIGINT, measures the start-up time and the median write
length (the driver polls the folder every ms, :class:`WriteKiller`). Each run then gets
``kill -9`` a random delay in [0, 1.25 x that length] after its n-th write started (n
drawn in 1-4), or after 10 s of streaming if n writes never came. After the kill: does
``DIR/dataset`` load, does every episode have ``forecasts/<id>.npz`` with the same times,
is there a forecast file without an episode? The next run is ``serve --record`` into the
same folder: it must refuse a folder that holds a recording (exit 2, naming it) or, when
the kill came before the first write, start, record and stop on SIGINT; either way it
must remove the temporaries.

Every SIGINT stop (the calibration, the next runs that record) must end within 60 s; one
that does not is counted in ``sigint_hung``, with the stacks of its threads (SIGABRT with
``PYTHONFAULTHANDLER=1``).

``train`` (``--mode ridge`` on a small simulated dataset, one checkpoint file): half the
runs are killed at a random moment of the whole run, half inside the write of the
checkpoint; after each kill the checkpoint must be missing (never written) or load, and the
next start, a ``train`` to another name in the same folder, must leave no temporary
(:mod:`~phri_intent.experiment.protocols.kill9.train`).

A kill "landed mid-write" when a temporary of the killed process was on disk right after
it died. The record holds the counts and every run's details.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from phri_intent.experiment.protocols.kill9.disk import (
    dataset_state,
    hidden,
    summarise,
    temporaries_of,
)
from phri_intent.experiment.protocols.kill9.record import recording_ok, recording_state, run_serve
from phri_intent.experiment.protocols.kill9.simulate import run_simulate
from phri_intent.experiment.protocols.kill9.train import checkpoint_state, run_train

__all__ = [
    "checkpoint_state",
    "dataset_state",
    "hidden",
    "recording_ok",
    "recording_state",
    "run_kill9",
    "run_serve",
    "run_simulate",
    "run_train",
    "summarise",
    "temporaries_of",
]


def run_kill9(
    runs: int,
    base: Path,
    *,
    seed: int = 0,
    port: int = 5700,
    only: str | None = None,
    record: dict[str, Any] | None = None,
    on_half: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Every part (or one, ``only="simulate"`` / ``"serve"`` / ``"train"``), one random stream.

    Args:
        runs: Killed runs of each command (>= 1).
        base: An empty scratch folder (the datasets, checkpoint and logs go there).
        seed: Seed of the one ``numpy`` generator both halves draw from, in order.
        port: First of ``2 * runs + 2`` TCP ports of the servers.
        only: Run one part; the others are kept from ``record``.
        record: The record to fill (default a new one, ``{"runs", "seed"}``).
        on_half: Called with the record after each part, so that a failure in a later part
            keeps the earlier ones.

    Returns:
        The record with ``simulate``, ``serve_record`` and / or ``train`` (each with its
        ``wall_s``).
    """
    if only not in (None, "simulate", "serve", "train"):
        raise ValueError(f"only must be None, 'simulate', 'serve' or 'train', got {only!r}")
    rng = np.random.default_rng(seed)
    if record is None:
        record = {"runs": runs, "seed": seed}
    if only in (None, "simulate"):
        t_half = time.perf_counter()
        record["simulate"] = run_simulate(runs, _mkdir(base / "simulate"), rng)
        record["simulate"]["wall_s"] = time.perf_counter() - t_half
        if on_half is not None:
            on_half(record)
    if only in (None, "serve"):
        t_half = time.perf_counter()
        record["serve_record"] = run_serve(runs, _mkdir(base / "serve"), rng, port)
        record["serve_record"]["wall_s"] = time.perf_counter() - t_half
        if on_half is not None:
            on_half(record)
    if only in (None, "train"):
        t_half = time.perf_counter()
        record["train"] = run_train(runs, _mkdir(base / "train"), rng)
        record["train"]["wall_s"] = time.perf_counter() - t_half
    return record


def _mkdir(path: Path) -> Path:
    """Create ``path`` and return it."""
    path.mkdir(parents=True, exist_ok=True)
    return path
