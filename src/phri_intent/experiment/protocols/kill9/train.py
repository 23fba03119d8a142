"""The ``phri-intent train`` half of the kill -9 bench (:mod:`.kill9`).

A small simulated dataset (2 episodes, written once) is fitted with ``train --mode ridge``
(seconds: the run is dominated by start-up, the write of the checkpoint takes
milliseconds). Every run writes ``models/model.pt``. Three calibration runs, not killed,
measure the run length and the write window (from the moment the checkpoint's hidden
``.model.pt.tmp-<pid>-*`` appears until it is renamed away; the driver polls every
0.5 ms). Odd runs are killed at a uniformly random moment of [0, 0.95 x the run length]
(start-up, loading, fitting, writing); even runs a random delay in [0, 1.25 x the write
window] after their temporary appears (a run whose temporary the poller misses ends on its
own and counts as not killed). Runs go on until ``runs`` of them were killed (at most
``2 * runs`` runs). After the kill: is ``model.pt`` missing (the first write never
completed), or a checkpoint that loads, byte-identical to the previous run's or complete
from the killed one? Then the next start is a ``train`` into the same folder under
another name (``next-<i>.pt``): it must succeed, and every temporary of the killed run
must be gone (removed at that start, not only by a later write of the same name).
"""

from __future__ import annotations

import hashlib
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np

from phri_intent.experiment.protocols.kill9.disk import (
    CLI,
    hidden,
    kill_after,
    temporaries_of,
    watch_temporary,
)
from phri_intent.predict.checkpoint import CheckpointError, read_checkpoint


def train_cmd(data: Path, out: Path) -> list[str]:
    """The ``phri-intent train`` command line of one run."""
    return CLI + ["train", "--data", str(data), "--mode", "ridge", "--out", str(out)]


def checkpoint_state(path: Path) -> dict[str, Any]:
    """Whether ``path`` exists, loads as a checkpoint, and its sha256."""
    if not path.exists():
        return {"exists": False, "loads": False, "sha256": None, "error": None}
    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    try:
        read_checkpoint(path)
    except CheckpointError as exc:
        return {"exists": True, "loads": False, "sha256": sha, "error": str(exc)}
    return {"exists": True, "loads": True, "sha256": sha, "error": None}


def _watch(proc: subprocess.Popen[bytes], folder: Path, name: str) -> tuple[float, float]:
    """Poll until ``proc`` ends: when its temporary appeared and went (s after start)."""
    on, off, end = watch_temporary(proc, folder, name, 0.0005)
    if on is None:
        return end, end  # the write was shorter than one poll
    return on, (end if off is None else off)


def run_train(runs: int, base: Path, rng: np.random.Generator) -> dict[str, Any]:
    """The train half of the bench (see the module docstring)."""
    data = base / "data"
    sim = CLI + ["simulate", "--trajectory", "linear", "--controller", "imp", "--episodes", "2"]
    subprocess.run([*sim, "--out", str(data)], check=True, capture_output=True)
    models = base / "models"
    models.mkdir()
    target = models / "model.pt"
    spans = []
    for _ in range(3):
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            train_cmd(data, target), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        on, off = _watch(proc, models, target.name)
        if proc.returncode != 0:
            raise RuntimeError(f"calibration run of train failed (exit {proc.returncode})")
        spans.append((time.perf_counter() - t0, on, off - on))
    run_s, write_at, write_s = (float(np.median([s[j] for s in spans])) for j in range(3))
    write_s = max(write_s, 0.002)
    previous = checkpoint_state(target)["sha256"]
    detail: list[dict[str, Any]] = []
    i = 0
    while sum(not d["exit_before_kill"] for d in detail) < runs and i < 2 * runs:
        aimed = i % 2 == 0
        delay = float(rng.uniform(0, 1.25 * write_s if aimed else 0.95 * run_s))
        proc = subprocess.Popen(
            train_cmd(data, target), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        seen_at, completed = kill_after(
            proc, models, target.name, delay, aimed=aimed, hung_s=5 * run_s
        )
        left = temporaries_of(models, target.name, proc.pid)
        after_kill = checkpoint_state(target)
        consistent = (not after_kill["exists"] and previous is None) or (
            after_kill["loads"] and after_kill["sha256"] is not None
        )
        nxt_out = models / f"next-{i}.pt"
        nxt = subprocess.run(train_cmd(data, nxt_out), capture_output=True, text=True)
        leftovers = [h for h in hidden(models) if ".tmp-" in h or ".old-" in h]
        detail.append({
            "kill_at": "write" if aimed else "any moment",
            "delay_s": delay,
            "write_seen": seen_at is not None,
            "exit_before_kill": completed,
            "temporaries_at_kill": left,
            "after_kill": after_kill,
            "consistent_after_kill": bool(consistent),
            "unchanged": after_kill["sha256"] == previous,
            "next_run_exit": nxt.returncode,
            "next_run_error": nxt.stderr.strip().splitlines()[-1:] if nxt.returncode else [],
            "next_run_consistent": bool(nxt.returncode == 0 and checkpoint_state(nxt_out)["loads"]),
            "leftovers_after_next_run": leftovers,
        })  # fmt: skip
        nxt_out.unlink(missing_ok=True)
        if after_kill["loads"]:
            previous = after_kill["sha256"]
        i += 1
    return {
        "calibration": {
            "runs": 3,
            "run_s": run_s,
            "write_start_s": write_at,
            "write_s": write_s,
            "write_s_each": [s[2] for s in spans],
        },
        "runs": len(detail),
        "killed": sum(not d["exit_before_kill"] for d in detail),
        "landed_mid_write": sum(bool(d["temporaries_at_kill"]) for d in detail),
        "loadable_after_kill": sum(d["after_kill"]["loads"] for d in detail),
        "unchanged_after_kill": sum(d["unchanged"] for d in detail),
        "inconsistent_after_kill": sum(not d["consistent_after_kill"] for d in detail),
        "next_run_ok": sum(d["next_run_consistent"] for d in detail),
        "leftovers_after_next_run": sum(bool(d["leftovers_after_next_run"]) for d in detail),
        "runs_detail": detail,
    }
