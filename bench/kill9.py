"""kill -9 in the middle of writes: ``phri-intent simulate``, ``serve --record`` and ``train``.

Usage::

    nice -n 10 python bench/kill9.py --runs 20 --json bench/results/kill9.json

The protocol (calibration runs, kill delays, what is checked after each kill and after the
next run) is :mod:`phri_intent.experiment.protocols.kill9`. ``--json FILE`` writes the counts and
every run's details (with the provenance header of :func:`phri_intent.records.write_record`);
``--only simulate|serve|train`` reruns one part and keeps the others of an existing
``--json`` file.
"""

from __future__ import annotations

import argparse
import json
import shutil
import signal
import tempfile
import time
from pathlib import Path
from typing import Any

from phri_intent.experiment.protocols.kill9 import run_kill9
from phri_intent.records import write_record


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run every part and return (and optionally write) the record."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=20, help="killed runs of each command")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--port", type=int, default=5700, help="first of 2 * runs + 2 TCP ports")
    p.add_argument(
        "--only",
        choices=("simulate", "serve", "train"),
        default=None,
        help="run one part; an existing --json file keeps the others",
    )
    p.add_argument("--json", default=None, metavar="FILE")
    a = p.parse_args(argv)
    if a.runs < 1:
        p.error(f"--runs must be >= 1, got {a.runs}")
    # A shell starting this driver in the background (``cmd &``, nohup) leaves SIGINT
    # ignored, and children inherit that: the servers could then not be stopped with
    # Ctrl-C. A handled signal is reset to its default on exec, so handle it here.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    base = Path(tempfile.mkdtemp(prefix="phri-kill9-"))
    t0 = time.perf_counter()
    record: dict[str, Any] = {"runs": a.runs, "seed": a.seed}
    if a.only and a.json and Path(a.json).is_file():
        # Rerunning one half keeps the other half of the file (each half has its wall_s).
        old = json.loads(Path(a.json).read_text())
        parts = ("simulate", "serve_record", "train")
        record.update({k: v for k, v in old.items() if k in parts})

    def write(record: dict[str, Any]) -> None:
        record["wall_s"] = time.perf_counter() - t0
        if a.json:
            write_record(a.json, record)

    try:
        run_kill9(a.runs, base, seed=a.seed, port=a.port, only=a.only, record=record, on_half=write)
    finally:
        shutil.rmtree(base, ignore_errors=True)
    write(record)
    summary = {
        k: {kk: vv for kk, vv in v.items() if kk != "runs_detail"} if isinstance(v, dict) else v
        for k, v in record.items()
    }
    print(json.dumps(summary, indent=2))
    return record


if __name__ == "__main__":
    main()
