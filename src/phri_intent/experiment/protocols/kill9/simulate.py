"""The ``phri-intent simulate`` half of the kill -9 bench (:mod:`.kill9`)."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np

from phri_intent.experiment.protocols.kill9.disk import (
    CLI,
    dataset_state,
    hidden,
    kill_after,
    summarise,
    temporaries_of,
    watch_temporary,
)


def simulate_cmd(ds: Path, episodes: int, seed: int) -> list[str]:
    """The ``phri-intent simulate`` command line of one run."""
    return CLI + [
        "simulate", "--trajectory", "linear", "--controller", "imp", "--episodes",
        str(episodes), "--seed", str(seed), "--out", str(ds), "--force",
    ]  # fmt: skip


def watch_write(
    proc: subprocess.Popen[bytes], folder: Path, name: str
) -> tuple[float | None, float | None]:
    """Poll ``folder`` every ms until ``proc`` ends: when its temporary appeared / went (s)."""
    on, off, end = watch_temporary(proc, folder, name, 0.001)
    if on is not None and off is None:
        off = end
    return on, off


def run_simulate(runs: int, base: Path, rng: np.random.Generator) -> dict[str, Any]:
    """The simulate half of the bench (see the module docstring)."""
    ds = base / "ds"
    spans: list[tuple[float, float, float]] = []  # (run, write start, write length) s
    for seed in range(3):  # the smallest runs (4 episodes): the shortest writes
        proc = subprocess.Popen(
            simulate_cmd(ds, 4, seed), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        t0 = time.perf_counter()
        on, off = watch_write(proc, base, "ds")
        if proc.returncode != 0 or on is None or off is None:
            raise RuntimeError(
                f"calibration run of simulate failed (exit {proc.returncode}, write seen: {on})"
            )
        spans.append((time.perf_counter() - t0, on, off - on))
    run_s, on, write_s = (float(np.median([sp[j] for sp in spans])) for j in range(3))
    previous: tuple[Any, Any] = (4, 2)  # (episodes, seed) of the dataset on disk
    detail: list[dict[str, Any]] = []
    for i in range(runs):
        n_eps = int(rng.integers(4, 21))
        proc = subprocess.Popen(
            simulate_cmd(ds, n_eps, i + 1), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        delay = float(rng.uniform(0, 1.25 * write_s))
        seen_at, completed = kill_after(proc, base, "ds", delay, aimed=True, hung_s=5 * run_s)
        left = temporaries_of(base, "ds", proc.pid)
        after_kill = dataset_state(ds)
        # The dataset on disk is the previous run's or the killed run's, whole.
        found = (after_kill["episodes"], after_kill.get("seed"))
        consistent = after_kill["loads"] and found in (previous, (n_eps, i + 1))
        if consistent:
            previous = found
        n_next = int(rng.integers(4, 21))
        nxt = subprocess.run(simulate_cmd(ds, n_next, 1000 + i), capture_output=True, text=True)
        after_next = dataset_state(ds)
        detail.append({
            "episodes": n_eps,
            "write_seen": seen_at is not None,
            "kill_after_write_start_s": delay if seen_at is not None else None,
            "exit_before_kill": completed,
            "temporaries_at_kill": left,
            "after_kill": after_kill,
            "consistent_after_kill": bool(consistent),
            "next_run_exit": nxt.returncode,
            "next_run_error": nxt.stderr.strip().splitlines()[-1:] if nxt.returncode else [],
            "after_next_run": after_next,
            "next_run_consistent": bool(
                after_next["loads"] and (after_next["episodes"], after_next["seed"])
                == (n_next, 1000 + i)
            ),
            "leftovers_after_next_run": hidden(base),
        })  # fmt: skip
        if after_next["loads"]:
            previous = (after_next["episodes"], after_next["seed"])
    return {
        "calibration": {
            "runs": 3,
            "episodes": 4,
            "run_s": run_s,
            "write_start_s": on,
            "write_s": write_s,
            "write_s_each": [sp[2] for sp in spans],
        },
        **summarise(detail),
        "runs_detail": detail,
    }
