"""Sim-to-real transfer on the real UR5 recordings (issue "Experiments", item 2).

Simulates a base dataset (linear, curved, sine; several simulated subjects and robots),
pre-trains the window LSTM+FC on it, and for each real person and each of their trials
held out in turn compares, on the held-out trial: the pre-trained model fine-tuned on the
person's other trials (LSTM frozen, FC only), the same with every layer fine-tuned, the
same architecture trained on those real trials alone, the pre-trained model without
fine-tuning, and constant velocity. The protocol is
:func:`phri_intent.experiment.protocols.sim_to_real.run_sim_to_real`; the page is rendered by
:mod:`phri_intent.report.sim_to_real`.

    python bench/sim_to_real.py --json /tmp/sim_to_real.json --md docs/results-sim-to-real.md

The markdown keeps whatever follows the line ``<!-- notes -->`` in an existing file;
``--from-json RECORD --md PAGE`` re-renders a page from an earlier run's record.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
import time
from pathlib import Path

import torch

from phri_intent.data.io import load_episodes
from phri_intent.experiment.protocols.sim_to_real import (
    ROBOT_SETS,
    ROWS,
    FoldConfig,
    FoldResult,
    MemoryConfig,
    PretrainConfig,
    ScheduleConfig,
    SimDataConfig,
    SimToRealConfig,
    TwinConfig,
    load_base,
    run_sim_to_real,
)
from phri_intent.records import write_record
from phri_intent.report.sim_to_real import fold_line, summary_line, write_page
from phri_intent.sim.robots import random_robots
from shared_data import real_data_dir


def _log(f: FoldResult) -> None:
    e = {r: f.scores[r].trials[0].e_rms_mm[50] for r in ROWS}
    print(fold_line(f.test, e), file=sys.stderr, flush=True)


def _floats(text: str, flag: str) -> tuple[float, ...]:
    """Comma-separated numbers of a command-line flag; SystemExit naming the flag if not."""
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise SystemExit(f"{flag} must be comma-separated numbers, got {text!r}") from None


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    d = SimToRealConfig()
    s, ft, tw = d.sim, d.schedule, d.twins
    p.add_argument("--data", default=None, help="folder of real trials (default: shared data)")
    p.add_argument("--preset", default=d.preset, help="paper, quick, or a TOML file")
    p.add_argument("--episodes", type=int, default=s.episodes, help="per trajectory/subject/robot")
    p.add_argument("--pretrain-epochs", type=int, default=d.pretrain.epochs)
    p.add_argument("--pretrain-stride", type=int, default=d.pretrain.stride)
    p.add_argument("--finetune-epochs", type=int, default=ft.epochs)
    p.add_argument("--finetune-lr", type=float, default=ft.fc_lr)
    p.add_argument("--finetune-all-lr", type=float, default=ft.all_lr)
    p.add_argument("--scratch-epochs", type=int, default=ft.scratch_epochs)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--memory-k", type=int, default=d.memory.k, help="task memory neighbours")
    p.add_argument("--twins", type=int, default=tw.count, help="simulated twins per trial")
    p.add_argument("--twin-epochs", type=int, default=tw.epochs)
    p.add_argument("--twin-lr", type=float, default=tw.lr)
    p.add_argument(
        "--memory-tau", type=float, default=d.memory.tau, help="task memory velocity scale (s)"
    )
    p.add_argument(
        "--scales",
        default=",".join(f"{v:g}" for v in s.scales),
        help="comma-separated spatial scales of the simulated episodes",
    )
    p.add_argument(
        "--robots",
        choices=["random", *sorted(ROBOT_SETS)],
        default="random",
        help="robots of the base dataset (random: domain randomisation, --random-robots drawn "
        "from RobotRanges; mixed: paper CGT + davide's pull + light mass-damper; lagged: "
        "davide's pull + force-lead mass-damper; paper: paper CGT only)",
    )
    p.add_argument(
        "--random-robots", type=int, default=len(s.robots), help="how many --robots random draws"
    )
    p.add_argument("--robot-seed", type=int, default=0, help="seed of --robots random")
    p.add_argument(
        "--intermittent-fraction",
        type=float,
        default=s.intermittent_fraction,
        help="fraction of simulated batches whose subject moves in stop-and-go bursts",
    )
    # operator randomisations drawn per batch: a fraction of the batches, and a range
    for flag, what, range_flag, range_help in (
        ("wide", "obstacle is wide", "wide-obstacle", "range (m) of a wide obstacle's half-width"),
        ("pace", "subject's speed is scaled", "pace", "range of that speed factor (log-uniform)"),
    ):
        p.add_argument(
            f"--{flag}-fraction",
            type=float,
            default=getattr(s, f"{flag}_fraction"),
            help=f"fraction of simulated batches whose {what} (by --{range_flag})",
        )
        p.add_argument(
            f"--{range_flag}",
            default=",".join(f"{v:g}" for v in getattr(s, range_flag.replace("-", "_"))),
            help=f"{range_help}: LOW,HIGH",
        )
    p.add_argument(
        "--round-trip-fraction",
        type=float,
        default=s.round_trip_fraction,
        help="fraction of simulated batches whose tasks go there and back (adriano's kind)",
    )
    p.add_argument(
        "--val-blocks",
        type=int,
        default=d.folds.val_blocks,
        help="validation blocks per training trial (1: the middle)",
    )
    p.add_argument("--save-base", default=None, help="save the pre-trained model here")
    p.add_argument("--base", default=None, help="reuse a pre-trained checkpoint (skips simulation)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--progress", action="store_true")
    p.add_argument("--json", default=None, help="write the JSON record here")
    p.add_argument("--md", default=None, help="write the markdown page here")
    p.add_argument(
        "--from-json",
        default=None,
        help="only re-render --md from this JSON record of an earlier run (runs nothing)",
    )
    return p


def _config(a: argparse.Namespace) -> SimToRealConfig:
    """The comparison's settings from the flags."""
    robots = random_robots(a.random_robots, a.robot_seed) if a.robots == "random" else None
    return SimToRealConfig(
        sim=SimDataConfig(
            robots=robots if robots is not None else ROBOT_SETS[a.robots],
            scales=_floats(a.scales, "--scales"),
            intermittent_fraction=a.intermittent_fraction,
            wide_fraction=a.wide_fraction,
            wide_obstacle=_floats(a.wide_obstacle, "--wide-obstacle"),  # type: ignore[arg-type]
            pace_fraction=a.pace_fraction,
            pace=_floats(a.pace, "--pace"),  # type: ignore[arg-type]
            round_trip_fraction=a.round_trip_fraction,
            episodes=a.episodes,
        ),
        pretrain=PretrainConfig(epochs=a.pretrain_epochs, stride=a.pretrain_stride),
        schedule=ScheduleConfig(
            epochs=a.finetune_epochs,
            fc_lr=a.finetune_lr,
            all_lr=a.finetune_all_lr,
            scratch_epochs=a.scratch_epochs,
        ),
        folds=FoldConfig(val_blocks=a.val_blocks),
        memory=MemoryConfig(k=a.memory_k, tau=a.memory_tau),
        twins=TwinConfig(count=a.twins, epochs=a.twin_epochs, lr=a.twin_lr),
        preset=a.preset,
        seed=a.seed,
    )


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, run the comparison, write JSON / markdown."""
    args = _parser().parse_args(argv)
    if args.from_json:
        if not args.md:
            raise SystemExit("--from-json needs --md (the page to write)")
        write_page(Path(args.md), json.loads(Path(args.from_json).read_text()))
        return 0
    torch.set_num_threads(args.threads)
    data = real_data_dir(args.data)
    if not data.is_dir():
        raise SystemExit(
            f"real recordings not found at {data}: pass --data or set PHRI_SHARED_DATA to the "
            "shared data folder holding real/<subject>/trial_N"
        )
    config = _config(args)
    t0 = time.perf_counter()
    record = run_sim_to_real(
        load_episodes(data),
        config,
        base=load_base(args.base) if args.base else None,
        save_base=args.save_base,
        on_fold=_log,
        progress=args.progress,
    )
    record.update(
        {
            "bench": "sim_to_real",
            "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
            "created_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
            "data": str(data),
            "threads": args.threads,
            "total_wall_s": time.perf_counter() - t0,
        }
    )
    if args.json:
        write_record(args.json, record)
    if args.md:
        write_page(Path(args.md), record)
    for g, s in record["summary"].items():
        print(summary_line(g, s))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
