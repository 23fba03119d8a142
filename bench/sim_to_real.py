"""Sim-to-real transfer on the real UR5 recordings (issue "Experiments", item 2).

Simulates a base dataset (linear, curved, sine; several simulated subjects and robots),
pre-trains the window LSTM+FC on it, and for each real person and each of their trials
held out in turn compares, on the held-out trial: the pre-trained model fine-tuned on the
person's other trials (LSTM frozen, FC only), the same with every layer fine-tuned, the
same architecture trained on those real trials alone, the pre-trained model without
fine-tuning, and constant velocity. See :mod:`phri_intent.experiment.sim_to_real`.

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
from typing import Any

import torch

from phri_intent.data.io import load_episodes
from phri_intent.experiment.sim_to_real import (
    LAGGED_ROBOTS,
    MIXED_ROBOTS,
    PAPER_ROBOTS,
    ROWS,
    FoldResult,
    SimToRealConfig,
    load_base,
    random_robots,
    run_sim_to_real,
)
from phri_intent.metrics import HORIZONS
from shared_data import real_data_dir

#: ``--robots`` choices besides ``random`` (drawn with ``--random-robots`` and ``--robot-seed``).
ROBOT_SETS = {"mixed": MIXED_ROBOTS, "lagged": LAGGED_ROBOTS, "paper": PAPER_ROBOTS}

NOTES_MARK = "<!-- notes -->"

#: Row labels in the tables.
LABELS = {
    "sim+ft-fc": "(a) sim + fine-tune FC",
    "sim+ft-all": "(e) sim + fine-tune all",
    "sim+twin": "(f) sim + twins + fine-tune all",
    "real-only": "(b) real trials only",
    "sim-only": "(d) sim only",
    "constant-velocity": "(c) constant velocity",
    "constant-acceleration": "constant acceleration",
    "impedance": "impedance rollout (no learned parameter)",
    "sim+ft-fc+mem": "(a) + task memory",
    "real-only+mem": "(b) + task memory",
    "constant-velocity+mem": "(c) + task memory",
}


def _fmt(v: dict[str, float], metric: str) -> str:
    return f"{v[metric + '_mm']:.2f} ± {v[metric + '_std_mm']:.2f}"


def _table(group: dict[str, Any], metric: str) -> list[str]:
    head = ["row", *(f"H{h} ({h * 8} ms)" for h in HORIZONS), "val H50"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in (r for r in ROWS if r in group["rows"]):  # older records: fewer rows
        hz = group["rows"][row]
        cells = [LABELS[row], *(_fmt(hz[str(h)], metric) for h in HORIZONS)]
        cells.append(f"{group['val_e_rms_h50_mm'][row]:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _robots_text(robots: list[dict[str, Any]]) -> str:
    """The robots of the base dataset: each one, or a summary of a randomised set."""
    if len(robots) <= 4:
        return ", ".join(
            f"{r['name']} ({r['controller']}"
            + (f", R_r {r['r_r']:g}" if r["controller"] == "cgt" else "")
            + f", M {r['M']:g} kg, C {r['C']:g} N s/m"
            + (f", force logged {r['force_lead_s']:g} s early" if r["force_lead_s"] else "")
            + ")"
            for r in robots
        )
    cgt = [r for r in robots if r["controller"] == "cgt"]
    lead = [r["force_lead_s"] for r in robots if r["force_lead_s"]]

    def span(key: str, rows: list[dict[str, Any]], fmt: str) -> str:
        vals = [r[key] for r in rows]
        return f"{min(vals):{fmt}}-{max(vals):{fmt}}"

    text = (
        f"{len(robots)} drawn at random (the JSON record lists each): {len(cgt)} CGT "
        f"(R_r {span('r_r', cgt, '.2g')}) and {len(robots) - len(cgt)} plain mass-dampers; "
        f"M {span('M', robots, '.1f')} kg, C {span('C', robots, '.0f')} N s/m"
    )
    if lead:
        text += f"; {len(lead)} log the force {min(lead):g}-{max(lead):g} s early"
    return text


def render_markdown(record: dict[str, Any], notes: str) -> str:
    """The results page, from the JSON record alone (plus preserved notes)."""
    c = record["config"]
    mc = record["model_config"]
    w = record["wall_s"]
    s = record["summary"]
    robots = _robots_text(c["robots"])
    blocks = c.get("val_blocks", 1)
    where = (
        "the middle"
        if blocks == 1
        else f"{blocks} blocks centred at "
        + ", ".join(f"{(i + 0.5) / blocks:.0%}" for i in range(blocks))
        + " of the trial"
    )
    intermittent = c.get("intermittent_fraction", 0.0)
    operators = (
        f"; in {intermittent:.0%} of the batches the subject moves intermittently "
        f"(intermittency {c['intermittency'][0]:g}-{c['intermittency'][1]:g}, bursts "
        f"{c['burst_s'][0]:g}-{c['burst_s'][1]:g} s)"
        if intermittent
        else ""
    )
    for key, range_key, text in (
        (
            "wide_fraction",
            "wide_obstacle",
            "the obstacle is wide (half-width {} m instead of 0.02-0.04 m)",
        ),
        ("pace_fraction", "pace", "the subject's speed is scaled by {} (log-uniform)"),
    ):
        if c.get(key, 0.0):
            span = "-".join(f"{v:g}" for v in c[range_key])
            operators += f"; in {c[key]:.0%} of the batches " + text.format(span)
    if c.get("round_trip_fraction", 0.0):
        operators += (
            f"; in {c['round_trip_fraction']:.0%} of the batches the task goes there and back "
            "(a longer, faster path with a 3-10 s wait at the far end)"
        )
    out = [
        "# Sim-to-real transfer on the real UR5 recordings",
        "",
        "Generated by `bench/sim_to_real.py` from its JSON record; do not edit above the notes "
        "marker.",
        "",
        f"- Command: `python bench/{record['command']}` ({record['created_utc']}, "
        f"{record['threads']} torch thread(s) on a shared 2-core machine).",
        (
            f"- Wall time: {record['total_wall_s'] / 60:.1f} min in total (simulation "
            f"{w.get('simulate', 0):.0f} s, pre-training {w.get('pretrain', 0):.0f} s, "
            f"twins {w.get('twins', 0):.0f} s, {len(record['folds'])} folds {w['folds']:.0f} s)."
            if "simulate" in w
            else f"- Wall time: {record['total_wall_s'] / 60:.1f} min (twins "
            f"{w.get('twins', 0):.0f} s, {len(record['folds'])} folds {w['folds']:.0f} s): the "
            f"pre-trained model was loaded with `--base`; "
            + record.get("base_from", "it was not simulated or pre-trained in this run")
            + "."
        ),
        f"- Base dataset: {record['sim'].get('episodes', '?')} simulated episodes "
        f"({record['sim'].get('robot_time_s', 0) / 60:.0f} min of robot time): trajectories "
        f"{', '.join(c['trajectories'])}; subjects {', '.join(c['subjects'])}{operators}; "
        f"robots: {robots}; "
        f"{c['episodes']} episode(s) each, no model in the loop, seed {c['seed']}; each "
        f"episode copied at spatial scale(s) {', '.join(f'{v:g}' for v in c['scales'])}.",
        f"- Model: preset `{c['preset']}`: LSTM {mc['layers']} x {mc['hidden']}, FC {mc['fc']} "
        f"-> 50 x 2, output `{mc['output']}` over `{mc['base']}`, inputs `{mc['inputs']}`. "
        f"Pre-trained {c['pretrain_epochs']} epochs (stride {c['pretrain_stride']}, best epoch "
        f"{record['pretrain'].get('best_epoch', '?')} on {c['sim_val_fraction']:.0%} held-out "
        "simulated episodes).",
        f"- Folds: leave-one-trial-out inside each person; the training trials of a fold are "
        f"the person's other trials; {c['val_fraction']:.0%} of each ({where}) is cut out for "
        "validation (it picks the epoch of every learned row; not the tail, because the "
        "trials end at rest, where every model is near-perfect) and the pieces around it are "
        "trained on. The held-out trial is never seen in training or model selection. "
        "Fine-tuning keeps the "
        f"base model's normaliser: {c['finetune_epochs']} epochs, lr {c['finetune_lr']:g} (FC "
        f"only) / {c['finetune_all_lr']:g} (all layers); real-only: {c['scratch_epochs']} "
        f"epochs, normaliser fitted on its training pieces; real windows stride "
        f"{c['real_stride']}.",
        f"- Scores: every window (stride {c['eval_stride']}) of the held-out trial; mean ± "
        "sample std across held-out trials of the per-trial e_RMS / e_MAX (eq. 14, mm). "
        "`val H50` is the e_RMS at H50 on the validation blocks of the training trials, the "
        "only score settings may be chosen by.",
        f"- Task memory (`+mem` rows, `phri_intent.predict.memory`): the row's model's errors "
        f"over every {c.get('memory_stride', 2)}th window of the training pieces, keyed by "
        f"(x_T, {c.get('memory_tau', 1.0):g} s x xd_T); the mean error of the "
        f"{c.get('memory_k', 20)} nearest stored states is added to the forecast, faded by "
        "exp(-(d / radius)^2); each fold keeps, per row, the radius in "
        f"{c.get('memory_radii', [])} m with the lowest `val H50`.",
        f"- Twins (row (f), `simulate_twins`): {c['twins']} simulated twins of each training "
        "trial: its own reference, and the person's recorded path (smoothed, "
        f"{c['twin_lead_s'][0]:g}-{c['twin_lead_s'][1]:g} s ahead) as the simulated "
        "person's intent, on a robot and with an arm drawn from the base dataset's, at the "
        "recording's pace; a draw is kept if its mean force is within a factor "
        f"{c['twin_force_ratio']:g} of the trial's. The pre-trained model is fine-tuned, "
        f"every layer, on the whole training trials plus their twins: {c['twin_epochs']} "
        f"epochs, lr {c['twin_lr']:g}, the last kept (the twins run the validation blocks' "
        "paths, so the blocks cannot pick the epoch, and the row's `val H50` is not a fair "
        "score to choose by: the recipe was chosen on pairs of training trials, "
        "`bench/twin_pairs.py`).",
        "",
    ]
    for g, group in s.items():
        title = "All held-out trials pooled" if g == "pooled" else f"Person: {g}"
        gain = group["gain_h50"]
        wins = group["wins_h50"]
        n = group["n_trials"]
        out += [
            f"## {title} ({n} held-out trials)",
            "",
            "e_RMS (mm):",
            "",
            *_table(group, "e_rms"),
            "",
            "e_MAX (mm):",
            "",
            *_table(group, "e_max"),
            "",
            f"Relative improvement of (a) at H50 (1 - e_a / e_other, mean e_RMS): over (b) "
            f"real-only **{gain['vs_real_only']:+.1%}**, over (c) constant velocity "
            f"**{gain['vs_constant_velocity']:+.1%}** (target: >= +20 % for both). (e) full "
            f"fine-tuning: {gain['ft_all_vs_real_only']:+.1%} over (b), "
            f"{gain['ft_all_vs_constant_velocity']:+.1%} over (c). Per trial at H50, (a) beats "
            f"(b) on {wins['sim+ft-fc_beats_real-only']}/{n} and (c) on "
            f"{wins['sim+ft-fc_beats_constant-velocity']}/{n}; (e) beats (b) on "
            f"{wins['sim+ft-all_beats_real-only']}/{n} and (c) on "
            f"{wins['sim+ft-all_beats_constant-velocity']}/{n}.",
            "",
            f"(f) twins: over (b) real-only **{gain['twin_vs_real_only']:+.1%}** "
            f"({wins['sim+twin_beats_real-only']}/{n} trials), over (c) constant velocity "
            f"**{gain['twin_vs_constant_velocity']:+.1%}** "
            f"({wins['sim+twin_beats_constant-velocity']}/{n}).",
            "",
            f"With a task memory of the training trials on each: (a) + memory over (b) + memory "
            f"**{gain['mem_vs_real_only_mem']:+.1%}** ({wins['sim+ft-fc+mem_beats_real-only+mem']}"
            f"/{n} trials), over (c) constant velocity **{gain['mem_vs_constant_velocity']:+.1%}**"
            f" ({wins['sim+ft-fc+mem_beats_constant-velocity']}/{n}), over (b) without memory "
            f"{gain['mem_vs_real_only']:+.1%}, over (c) + memory (a plain nearest-neighbour "
            f"library) {gain['mem_vs_constant_velocity_mem']:+.1%}.",
            "",
        ]
    rows = [r for r in ROWS if all(r in f["e_rms_mm"] for f in record["folds"])]
    out += [
        "## Per held-out trial, e_RMS at H50 (mm)",
        "",
        "| held-out | " + " | ".join(LABELS[r] for r in rows) + " | best epochs (a / e / b) |",
        "|" + "---|" * (len(rows) + 2),
    ]
    for f in record["folds"]:
        be = f["best_epoch"]
        out.append(
            f"| {f['test']} | "
            + " | ".join(f"{f['e_rms_mm'][r]['50']:.2f}" for r in rows)
            + f" | {be['sim+ft-fc']} / {be['sim+ft-all']} / {be['real-only']} |"
        )
    out += ["", NOTES_MARK, notes.strip("\n"), ""]
    return "\n".join(out)


def _write_md(md: Path, record: dict[str, Any]) -> None:
    """Write the page, keeping the notes of an existing one."""
    notes = ""
    if md.is_file() and NOTES_MARK in md.read_text():
        notes = md.read_text().split(NOTES_MARK, 1)[1]
    md.write_text(render_markdown(record, notes))


def _log(f: FoldResult) -> None:
    e = {r: f.scores[r].trials[0].e_rms_mm[50] for r in ROWS}
    print(
        f"[{time.strftime('%H:%M:%S')}] {f.test}: H50 "
        + ", ".join(f"{r} {v:.2f}" for r, v in e.items())
        + " mm",
        file=sys.stderr,
        flush=True,
    )


def _floats(text: str, flag: str) -> tuple[float, ...]:
    """Comma-separated numbers of a command-line flag; SystemExit naming the flag if not."""
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise SystemExit(f"{flag} must be comma-separated numbers, got {text!r}") from None


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, run the comparison, write JSON / markdown."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    d = SimToRealConfig()
    p.add_argument("--data", default=None, help="folder of real trials (default: shared data)")
    p.add_argument("--preset", default=d.preset, help="paper, quick, or a TOML file")
    p.add_argument("--episodes", type=int, default=d.episodes, help="per trajectory/subject/robot")
    p.add_argument("--pretrain-epochs", type=int, default=d.pretrain_epochs)
    p.add_argument("--pretrain-stride", type=int, default=d.pretrain_stride)
    p.add_argument("--finetune-epochs", type=int, default=d.finetune_epochs)
    p.add_argument("--finetune-lr", type=float, default=d.finetune_lr)
    p.add_argument("--finetune-all-lr", type=float, default=d.finetune_all_lr)
    p.add_argument("--scratch-epochs", type=int, default=d.scratch_epochs)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--memory-k", type=int, default=d.memory_k, help="task memory neighbours")
    p.add_argument("--twins", type=int, default=d.twins, help="simulated twins per trial")
    p.add_argument("--twin-epochs", type=int, default=d.twin_epochs)
    p.add_argument("--twin-lr", type=float, default=d.twin_lr)
    p.add_argument(
        "--memory-tau", type=float, default=d.memory_tau, help="task memory velocity scale (s)"
    )
    p.add_argument(
        "--scales",
        default=",".join(f"{v:g}" for v in d.scales),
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
        "--random-robots",
        type=int,
        default=len(d.robots),
        help="how many robots --robots random draws",
    )
    p.add_argument("--robot-seed", type=int, default=0, help="seed of --robots random")
    p.add_argument(
        "--intermittent-fraction",
        type=float,
        default=d.intermittent_fraction,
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
            default=getattr(d, f"{flag}_fraction"),
            help=f"fraction of simulated batches whose {what} (by --{range_flag})",
        )
        p.add_argument(
            f"--{range_flag}",
            default=",".join(f"{v:g}" for v in getattr(d, range_flag.replace("-", "_"))),
            help=f"{range_help}: LOW,HIGH",
        )
    p.add_argument(
        "--round-trip-fraction",
        type=float,
        default=d.round_trip_fraction,
        help="fraction of simulated batches whose tasks go there and back (adriano's kind)",
    )
    p.add_argument(
        "--val-blocks",
        type=int,
        default=d.val_blocks,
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
    args = p.parse_args(argv)
    if args.from_json:
        if not args.md:
            raise SystemExit("--from-json needs --md (the page to write)")
        _write_md(Path(args.md), json.loads(Path(args.from_json).read_text()))
        return 0
    torch.set_num_threads(args.threads)
    data = real_data_dir(args.data)
    if not data.is_dir():
        raise SystemExit(
            f"real recordings not found at {data}: pass --data or set PHRI_SHARED_DATA to the "
            "shared data folder holding real/<subject>/trial_N"
        )
    config = SimToRealConfig(
        preset=args.preset,
        episodes=args.episodes,
        pretrain_epochs=args.pretrain_epochs,
        pretrain_stride=args.pretrain_stride,
        finetune_epochs=args.finetune_epochs,
        finetune_lr=args.finetune_lr,
        finetune_all_lr=args.finetune_all_lr,
        scratch_epochs=args.scratch_epochs,
        memory_k=args.memory_k,
        memory_tau=args.memory_tau,
        twins=args.twins,
        twin_epochs=args.twin_epochs,
        twin_lr=args.twin_lr,
        seed=args.seed,
        robots=(
            random_robots(args.random_robots, args.robot_seed)
            if args.robots == "random"
            else ROBOT_SETS[args.robots]
        ),
        scales=_floats(args.scales, "--scales"),
        intermittent_fraction=args.intermittent_fraction,
        wide_fraction=args.wide_fraction,
        wide_obstacle=_floats(args.wide_obstacle, "--wide-obstacle"),
        pace_fraction=args.pace_fraction,
        pace=_floats(args.pace, "--pace"),
        round_trip_fraction=args.round_trip_fraction,
        val_blocks=args.val_blocks,
    )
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
        Path(args.json).write_text(json.dumps(record, indent=1))
    if args.md:
        _write_md(Path(args.md), record)
    for g, s in record["summary"].items():
        gain = s["gain_h50"]
        print(
            f"{g}: H50 "
            + ", ".join(f"{r} {s['rows'][r]['50']['e_rms_mm']:.2f}" for r in ROWS)
            + f" mm; (a) vs real-only {gain['vs_real_only']:+.1%}, vs constant velocity "
            f"{gain['vs_constant_velocity']:+.1%}; (f) {gain['twin_vs_real_only']:+.1%}, "
            f"{gain['twin_vs_constant_velocity']:+.1%}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
