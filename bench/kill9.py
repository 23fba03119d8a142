"""kill -9 in the middle of writes: ``phri-intent simulate`` and ``phri-intent serve --record``.

Usage::

    nice -n 10 python bench/kill9.py --runs 20 --json bench/results/kill9.json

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

A kill "landed mid-write" when a temporary of the killed process was on disk right after
it died. ``--json FILE`` writes the counts and every run's details.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from phri_intent.data import storage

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


# ---------------------------------------------------------------------------- simulate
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
        time.sleep(0.001)
    if on is not None and off is None:
        off = time.perf_counter() - t0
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
        start = time.perf_counter()
        prefix = f".ds.tmp-{proc.pid}-"
        delay = float(rng.uniform(0, 1.25 * write_s))
        seen_at = None
        while proc.poll() is None:
            now = time.perf_counter()
            if seen_at is None and any(h.startswith(prefix) for h in hidden(base)):
                seen_at = now
            if seen_at is not None and now - seen_at >= delay:
                break
            if now - start >= 5 * run_s:
                break  # a hung run: kill it anyway
            time.sleep(0.0005)
        completed = proc.poll() is not None
        kill9(proc)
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


# ---------------------------------------------------------------------------- serve --record
def recording_state(root: Path) -> dict[str, Any]:
    """Does ``root/dataset`` load, and do its forecasts match its episodes one to one?"""
    ds = root / "dataset"
    state = dataset_state(ds)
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
    return CLI + [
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
            present = {h for h in hidden(self.root) if h.startswith(prefix)}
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
                kill9(self.proc)
                break
            time.sleep(0.001)
        self.done.set()

    def durations(self) -> list[float]:
        """Lengths of the writes seen start and end (s)."""
        return [b - a for a, b in self.writes.values() if not math.isnan(b)]


def stream_until(client: Any, rng: np.random.Generator, done: threading.Event) -> dict[str, int]:
    """Send episodes (RESET between) until ``done`` is set or the server stops answering."""
    from soak import motion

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
    from phri_intent.data.layout import FeatureLayout
    from phri_intent.predict.checkpoint import save_checkpoint
    from phri_intent.runtime.client import Client
    from soak import tiny_streaming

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
        kill9(proc)
        left = temporaries_of(root, "dataset", proc.pid)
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
            "leftovers_after_next_run": hidden(root) + hidden(root / "dataset"),
        })  # fmt: skip
    refusals = [ln for ln in log.read_text().splitlines() if "record folder" in ln]
    return {
        "calibration": calibration,
        **summarise(detail),
        "sigint_stops": len(stops),
        "sigint_hung": sum(bool(st.get("hung")) for st in stops),
        "sigint_stop_details": stops,
        "next_run_refusal_example": refusals[:1],
        "runs_detail": detail,
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run both halves and return (and optionally write) the record."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=20, help="killed runs of each command")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--port", type=int, default=5700, help="first of 2 * runs + 2 TCP ports")
    p.add_argument(
        "--only",
        choices=("simulate", "serve"),
        default=None,
        help="run one half; an existing --json file keeps the other",
    )
    p.add_argument("--json", default=None, metavar="FILE")
    a = p.parse_args(argv)
    if a.runs < 1:
        p.error(f"--runs must be >= 1, got {a.runs}")
    # A shell starting this driver in the background (``cmd &``, nohup) leaves SIGINT
    # ignored, and children inherit that: the servers could then not be stopped with
    # Ctrl-C. A handled signal is reset to its default on exec, so handle it here.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    rng = np.random.default_rng(a.seed)
    base = Path(tempfile.mkdtemp(prefix="phri-kill9-"))
    t0 = time.perf_counter()
    record: dict[str, Any] = {"runs": a.runs, "seed": a.seed}
    if a.only and a.json and Path(a.json).is_file():
        # Rerunning one half keeps the other half of the file (each half has its wall_s).
        old = json.loads(Path(a.json).read_text())
        record.update({k: v for k, v in old.items() if k in ("simulate", "serve_record")})

    def write() -> None:
        record["wall_s"] = time.perf_counter() - t0
        if a.json:
            Path(a.json).parent.mkdir(parents=True, exist_ok=True)
            Path(a.json).write_text(json.dumps(record, indent=2) + "\n")

    try:
        if a.only != "serve":
            t_half = time.perf_counter()
            record["simulate"] = run_simulate(a.runs, mkdir(base / "simulate"), rng)
            record["simulate"]["wall_s"] = time.perf_counter() - t_half
            write()  # a failure in the second half keeps the first
        if a.only != "simulate":
            t_half = time.perf_counter()
            record["serve_record"] = run_serve(a.runs, mkdir(base / "serve"), rng, a.port)
            record["serve_record"]["wall_s"] = time.perf_counter() - t_half
    finally:
        shutil.rmtree(base, ignore_errors=True)
    write()
    summary = {
        k: {kk: vv for kk, vv in v.items() if kk != "runs_detail"} if isinstance(v, dict) else v
        for k, v in record.items()
    }
    print(json.dumps(summary, indent=2))
    return record


def mkdir(path: Path) -> Path:
    """Create ``path`` and return it."""
    path.mkdir(parents=True, exist_ok=True)
    return path


if __name__ == "__main__":
    main()
