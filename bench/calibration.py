"""Calibrate the simulated operator against the real UR5 recordings.

A thin driver: the protocol is :mod:`phri_intent.experiment.protocols.calibration` (``calibrate``,
``rollout_comparison``), the pages are :mod:`phri_intent.report.calibration`.

Usage::

    python bench/calibration.py --json calibration.json --md docs/calibration.md
    python bench/calibration.py --rollout-only --rollout-json \
        bench/results/calibration_rollout.json --md docs/calibration.md

The real data folder is ``$PHRI_SHARED_DATA`` or ``/work/shared/data`` (``--data``).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

import torch

from phri_intent.experiment.protocols.calibration import calibrate, rollout_comparison
from phri_intent.records import write_record
from phri_intent.report.calibration import (
    ROLLOUT_BEGIN,
    ROLLOUT_END,
    markdown,
    rollout_markdown,
    write_section,
)


def default_data_dir() -> Path:
    """``$PHRI_SHARED_DATA`` or ``/work/shared/data``."""
    return Path(os.environ.get("PHRI_SHARED_DATA", "/work/shared/data"))


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=default_data_dir(), help="shared data dir")
    parser.add_argument("--json", type=Path, help="write the results here")
    parser.add_argument("--md", type=Path, help="write the markdown page here")
    parser.add_argument("--episodes", type=int, default=10, help="simulated trials per row")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--rollout-json", type=Path, help="also compare the physical baselines; write them here"
    )
    parser.add_argument(
        "--rollout-only", action="store_true", help="only the physical baselines' comparison"
    )
    parser.add_argument(
        "--base-every",
        type=int,
        default=1,
        help="base-dataset rows: every N-th of its robots (1: the whole pre-training set)",
    )
    parser.add_argument(
        "--rollout-stride", type=int, default=4, help="step between scored windows (samples)"
    )
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.base_every < 1:
        parser.error(f"--base-every must be >= 1, got {args.base_every}")
    if args.rollout_stride < 1:
        parser.error(f"--rollout-stride must be >= 1, got {args.rollout_stride}")
    torch.set_num_threads(1)
    command = "python bench/calibration.py " + " ".join(
        a for a in (argv if argv is not None else sys.argv[1:])
    )
    if args.rollout_only or args.rollout_json:
        try:
            rollout = rollout_comparison(
                args.data, args.episodes, args.seed, args.base_every, args.rollout_stride
            )
        except (FileNotFoundError, ValueError) as err:
            print(f"calibration: {err}", file=sys.stderr)
            return 2
        if args.rollout_json:
            write_record(args.rollout_json, rollout)
        text = rollout_markdown(rollout, command)
        if args.md:
            write_section(args.md, text, ROLLOUT_BEGIN, ROLLOUT_END)
        print(text)
        if args.rollout_only:
            return 0
    try:
        results = calibrate(args.data, args.episodes, args.seed)
    except (FileNotFoundError, ValueError) as err:
        print(f"calibration: {err}", file=sys.stderr)
        return 2
    if args.json:
        write_record(args.json, results)
    text = markdown(results, command)
    if args.md:
        write_section(args.md, text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
