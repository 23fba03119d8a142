"""Soak test of the online path: fault-injected streams through OnlinePredictor and a server.

Usage::

    nice -n 10 python bench/soak.py --json bench/results/soak.json [--steps 1000000]

The protocol (streams, faults, interleaving, statistics) is
:mod:`phri_intent.experiment.protocols.soak`.
Defaults: ``--steps`` 1,000,000 baseline samples, ``--stream-steps`` 50,000 through the
tiny streaming LSTM, ``--server-steps`` 20,000 requests, ``--fault-rate`` 1 %, one torch
thread; run ``nice -n 10`` (the machine is shared). The faults include the time faults of
issue 22 (absurd stamps, a day's jump once or for good, -1e308 after a reset, a clock
restarted without a reset): ``exceptions`` (anything but a counted ``OnlineInputError``),
``non_finite`` and the server's ``internal_errors`` must be 0, ``recovery_max_steps`` at
most one window (125).

``--json FILE`` writes ``{"steps", "non_finite", "exceptions", "fallbacks", "p99_ms",
"p99_clean_ms", "server": {"messages", "no_reply", "alive", "internal_errors"}, ...}``
(``steps`` and the counts are the faulted streams'; ``latency`` adds the medians and the
control) with the record's provenance (:func:`phri_intent.records.write_record`); the p99
figures are over every step of one run.
"""

from __future__ import annotations

import argparse
import json
import logging
from typing import Any

import torch

from phri_intent.experiment.protocols.soak import run_soak
from phri_intent.records import write_record


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the soak and return (and optionally write) its record."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=1_000_000)
    p.add_argument("--stream-steps", type=int, default=50_000)
    p.add_argument("--server-steps", type=int, default=20_000)
    p.add_argument("--fault-rate", type=float, default=0.01)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--port", type=int, default=5599)
    p.add_argument("--json", default=None, metavar="FILE")
    a = p.parse_args(argv)
    if a.steps < 1 or a.stream_steps < 0 or a.server_steps < 0:
        p.error("--steps must be >= 1 and --stream-steps, --server-steps >= 0")
    if not 0 <= a.fault_rate <= 1:
        p.error(f"--fault-rate must be in [0, 1], got {a.fault_rate}")
    torch.set_num_threads(1)
    logging.getLogger("phri_intent.runtime").setLevel(logging.ERROR)  # one line per error
    record = run_soak(a.steps, a.stream_steps, a.server_steps, a.fault_rate, a.seed, a.port)
    if a.json:
        record = write_record(a.json, record)
    summary = {k: v for k, v in record.items() if k not in ("exception_examples",)}
    print(json.dumps(summary, indent=2))
    return record


if __name__ == "__main__":
    main()
