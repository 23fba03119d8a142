"""Fuzz ``serve --controller`` for every controller: bounded efforts, every message answered.

Usage::

    nice -n 10 python bench/server_fuzz.py --json bench/results/server_fuzz.json

The protocol (a real server on loopback per controller, valid samples of a smooth motion
mixed with fuzzed values, times, frames and controls, what is checked in each reply) is
:mod:`phri_intent.experiment.protocols.server_fuzz`. Defaults: ``--valid`` 5,000 and ``--fuzzed``
10,000 messages per controller (cgt, imp, mg, mpc). ``--json FILE`` writes the per-controller
tallies and their totals (``non_finite``, ``out_of_bound``, ``unanswered``, ``missing_effort``
must be 0) with the record's provenance.
"""

from __future__ import annotations

import argparse
import json
import logging
from typing import Any

import torch

from phri_intent.control import CONTROLLERS
from phri_intent.experiment.protocols.server_fuzz import run_server_fuzz
from phri_intent.records import write_record


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the fuzz and return (and optionally write) its record."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--valid", type=int, default=5000, help="valid samples per controller")
    p.add_argument("--fuzzed", type=int, default=10000, help="fuzzed messages per controller")
    p.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--port", type=int, default=5620, help="first of one TCP port per controller")
    p.add_argument("--json", default=None, metavar="FILE")
    a = p.parse_args(argv)
    if a.valid < 0 or a.fuzzed < 0:
        p.error("--valid and --fuzzed must be >= 0")
    torch.set_num_threads(1)
    logging.getLogger("phri_intent.runtime").setLevel(logging.ERROR)  # one line per error
    record = run_server_fuzz(
        valid=a.valid,
        fuzzed=a.fuzzed,
        controllers=tuple(a.controllers),
        seed=a.seed,
        port=a.port,
    )
    if a.json:
        record = write_record(a.json, record)
    print(json.dumps(record["totals"], indent=2))
    return record


if __name__ == "__main__":
    main()
