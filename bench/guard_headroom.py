"""Does the effort guard ever bite in the simulations? With and without it, and its headroom.

Usage::

    nice -n 10 python bench/guard_headroom.py --json bench/results/guard_headroom.json

The protocol (207 seeded configurations, each simulated with the default guard and with
bounds that never bite) is :mod:`phri_intent.experiment.protocols.guard_headroom`. ``--json FILE``
writes ``episodes_differing`` (the target: 0), the largest effort and change of effort
per step and their headroom to the bounds, with the record's provenance.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from phri_intent.experiment.protocols.guard_headroom import guard_headroom
from phri_intent.records import write_record


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the check and return (and optionally write) its record."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=3, help="episodes per configuration")
    p.add_argument("--limit", type=int, default=None, help="first N configurations only")
    p.add_argument("--json", default=None, metavar="FILE")
    a = p.parse_args(argv)
    if a.episodes < 1 or (a.limit is not None and a.limit < 1):
        p.error("--episodes and --limit must be >= 1")
    record = guard_headroom(a.episodes, a.limit)
    if a.json:
        record = write_record(a.json, record)
    print(json.dumps({k: v for k, v in record.items() if k != "provenance"}, indent=2))
    return record


if __name__ == "__main__":
    main()
