"""The ``serve --record`` half of the kill -9 bench (:mod:`.kill9`)."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

import phri_intent.experiment.protocols.kill9.disk as disk
from phri_intent.data import storage
from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.protocols.soak import motion, tiny_streaming
from phri_intent.predict.checkpoint import save_checkpoint
from phri_intent.runtime.client import Client


def recording_state(root: Path) -> dict[str, Any]:
    """Does ``root/dataset`` load, and do its forecasts match its episodes one to one?"""
    ds = root / "dataset"
    state = disk.dataset_state(ds)
    state.update(mismatched=[], orphan_forecasts=[], missing_forecasts=[], other_entries=[])
    state["other_entries"] = sorted(
        p.name for p in root.iterdir() if not p.name.startswith(".") and p.name != "dataset"
    )
    if not state["loads"]:
        return state
    eps = storage.load_dataset(ds)
    fc_dir = ds / "forecasts"
    files = {p.stem for p in fc_dir.glob("*.npz")} if fc_dir.is_dir() else set()
    for ep in eps:
        eid = ep.meta.episode_id
        if eid not in files:
            state["missing_forecasts"].append(eid)
            continue
        with np.load(fc_dir / f"{eid}.npz") as fc:
            t, horizon = fc["t"], fc["horizon"]
        if len(t) != len(ep) or horizon.shape[0] != len(ep) or not np.array_equal(t, ep.t):
            state["mismatched"].append(f"{eid}: {len(t)} forecasts, {len(ep)} samples")
    state["orphan_forecasts"] = sorted(files - {ep.meta.episode_id for ep in eps})
    state["samples"] = int(sum(len(ep) for ep in eps))
    return state


def recording_ok(state: dict[str, Any]) -> bool:
    """No dataset at all, or one that loads with every forecast matching its episode."""
    if not state["exists"]:
        return not state["other_entries"]
    return bool(
        state["loads"]
        and not state["mismatched"]
        and not state["orphan_forecasts"]
        and not state["missing_forecasts"]
        and not state["other_entries"]
    )


def serve_cmd(ckpt: Path, port: int, root: Path, flush_every: int) -> list[str]:
    """The ``phri-intent serve --record`` command line of one run."""
    return disk.CLI + [
        "serve", "--model", str(ckpt), "--endpoint", f"tcp://127.0.0.1:{port}", "--record",
        str(root), "--flush-every", str(flush_every),
    ]  # fmt: skip


def wait_ready(client: Any, proc: subprocess.Popen[bytes], limit_s: float = 60.0) -> float:
    """Seconds until the server answers INFO (it imports torch first)."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < limit_s:
        if proc.poll() is not None:
            raise RuntimeError(f"serve exited with {proc.returncode} before answering")
        try:
            client.info()
            return time.perf_counter() - t0
        except TimeoutError:
            continue
    raise RuntimeError(f"serve did not answer within {limit_s} s")


class WriteKiller(threading.Thread):
    """Watches a record folder; kills the server a drawn delay after its n-th write starts.

    Polls ``root`` every ms for new ``.dataset.tmp-<pid>-*`` folders (one per
    :func:`~phri_intent.data.storage.save_dataset` call) and records when each appeared and
    went. With ``kill_on`` set, ``kill -9`` goes ``delay`` s after the ``kill_on``-th write
    started, or at ``deadline_s`` if that many writes never came.
    """

    def __init__(
        self,
        proc: subprocess.Popen[bytes],
        root: Path,
        *,
        kill_on: int | None,
        delay: float = 0.0,
        deadline_s: float = 60.0,
    ) -> None:
        super().__init__(daemon=True)
        self.proc, self.root, self.kill_on, self.delay = proc, root, kill_on, delay
        self.deadline_s = deadline_s
        self.writes: dict[str, list[float]] = {}  # tmp name -> [appeared, went] (s)
        self.killed_by: str | None = None
        self.done = threading.Event()
        self.stop = threading.Event()

    def run(self) -> None:
        """Poll until the server ends, ``stop`` is set, or the kill has been sent."""
        t0 = time.perf_counter()
        prefix = f".dataset.tmp-{self.proc.pid}-"
        kill_at: float | None = None
        while self.proc.poll() is None and not self.stop.is_set():
            now = time.perf_counter() - t0
            present = {h for h in disk.hidden(self.root) if h.startswith(prefix)}
            for name in present - set(self.writes):
                self.writes[name] = [now, math.nan]
            for name, span in self.writes.items():
                if name not in present and math.isnan(span[1]):
                    span[1] = now
            if kill_at is None and self.kill_on and len(self.writes) >= self.kill_on:
                kill_at = now + self.delay
            if self.kill_on and (
                (kill_at is not None and now >= kill_at) or now >= self.deadline_s
            ):
                self.killed_by = "write" if kill_at is not None else "deadline"
                disk.kill9(self.proc)
                break
            time.sleep(0.001)
        self.done.set()

    def durations(self) -> list[float]:
        """Lengths of the writes seen start and end (s)."""
        return [b - a for a, b in self.writes.values() if not math.isnan(b)]


def stream_until(client: Any, rng: np.random.Generator, done: threading.Event) -> dict[str, int]:
    """Send episodes (RESET between) until ``done`` is set or the server stops answering."""
    sent = {"samples": 0, "episodes_ended": 0, "no_reply": 0}
    while not done.is_set():
        n = int(rng.integers(150, 401))
        phase = float(rng.uniform(0, 6.28))
        try:
            for i in range(n):
                if done.is_set():
                    return sent
                client.step(i * 0.008, *motion(i, phase))
                sent["samples"] += 1
            client.reset()
        except TimeoutError:
            sent["no_reply"] += 1
            return sent
        sent["episodes_ended"] += 1
    return sent


def run_serve(runs: int, base: Path, rng: np.random.Generator, port: int) -> dict[str, Any]:
    """The serve --record half of the bench (see the module docstring)."""
    ckpt = save_checkpoint(base / "tiny.pt", tiny_streaming(FeatureLayout()))  # type: ignore[arg-type]
    log = base / "serve.log"
    env = dict(os.environ, PYTHONFAULTHANDLER="1")  # SIGABRT dumps every thread's stack
    stops: list[dict[str, Any]] = []

    def start(p: int, root: Path, flush: int) -> subprocess.Popen[bytes]:
        with open(log, "ab") as fh:
            return subprocess.Popen(serve_cmd(ckpt, p, root, flush), stdout=fh, stderr=fh, env=env)

    def stop(proc: subprocess.Popen[bytes]) -> None:
        """SIGINT (Ctrl-C) and wait; a server still running after 60 s is a finding."""
        t0 = time.perf_counter()
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=60)
            stops.append({"exit": proc.returncode, "stop_s": time.perf_counter() - t0})
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGABRT)
            proc.wait()
            tail = log.read_text(errors="replace").splitlines()[-60:]
            stops.append({"exit": None, "hung": True, "stacks": tail})

    # Calibration: start-up time and write lengths; a SIGINT stop must leave a consistent
    # recording.
    root = base / "rec-calibration"
    proc = start(port, root, 64)
    watcher = WriteKiller(proc, root, kill_on=None)
    with Client(f"tcp://127.0.0.1:{port}", timeout_s=2.0) as client:
        ready_s = wait_ready(client, proc)
        watcher.start()
        timer = threading.Timer(3.0, watcher.done.set)
        timer.start()
        cal_sent = stream_until(client, rng, watcher.done)
    stop(proc)
    watcher.stop.set()
    watcher.join()
    write_s = float(np.median(watcher.durations())) if watcher.durations() else 0.05
    calibration = {
        "ready_s": ready_s,
        "sent": cal_sent,
        "writes_seen": len(watcher.writes),
        "write_s_median": write_s,
        "exit": proc.returncode,
        "state": recording_state(root),
        "consistent": recording_ok(recording_state(root)),
    }
    detail: list[dict[str, Any]] = []
    for i in range(runs):
        root = base / f"rec{i:02d}"
        flush = 64 if i % 2 else 0
        p = port + 1 + 2 * i
        proc = start(p, root, flush)
        kill_on = int(rng.integers(1, 5))
        delay = float(rng.uniform(0, 1.25 * write_s))
        with Client(f"tcp://127.0.0.1:{p}", timeout_s=1.0) as client:
            wait_ready(client, proc)
            killer = WriteKiller(proc, root, kill_on=kill_on, delay=delay, deadline_s=10.0)
            killer.start()
            sent = stream_until(client, rng, killer.done)
            killer.join()
        completed = killer.killed_by is None
        disk.kill9(proc)
        left = disk.temporaries_of(root, "dataset", proc.pid)
        after_kill = recording_state(root)
        # Next run into the same folder: refused when it holds a recording, else recorded.
        nxt = start(p + 1, root, 0)
        next_sent: dict[str, int] | None = None
        if after_kill["exists"]:
            try:
                nxt.wait(timeout=120)  # it should refuse the folder
            except subprocess.TimeoutExpired:
                pass
        if nxt.poll() is None:
            with Client(f"tcp://127.0.0.1:{p + 1}", timeout_s=2.0) as client:
                wait_ready(client, nxt)
                enough = threading.Event()
                threading.Timer(0.5, enough.set).start()
                next_sent = stream_until(client, rng, enough)
            stop(nxt)
        after_next = recording_state(root)
        refused = nxt.returncode == 2 and after_kill["exists"]
        detail.append({
            "flush_every": flush,
            "kill_on_write": kill_on,
            "kill_after_write_start_s": delay,
            "killed_by": killer.killed_by,
            "writes_seen": len(killer.writes),
            "sent": sent,
            "exit_before_kill": completed,
            "temporaries_at_kill": left,
            "after_kill": after_kill,
            "consistent_after_kill": recording_ok(after_kill),
            "next_run": (
                "refused" if refused else ("recorded" if next_sent else f"exit {nxt.returncode}")
            ),
            "after_next_run": after_next,
            "next_run_consistent": recording_ok(after_next) and (refused or next_sent is not None),
            "leftovers_after_next_run": disk.hidden(root) + disk.hidden(root / "dataset"),
        })  # fmt: skip
    refusals = [ln for ln in log.read_text().splitlines() if "record folder" in ln]
    return {
        "calibration": calibration,
        **disk.summarise(detail),
        "sigint_stops": len(stops),
        "sigint_hung": sum(bool(st.get("hung")) for st in stops),
        "sigint_stop_details": stops,
        "next_run_refusal_example": refusals[:1],
        "runs_detail": detail,
    }
