"""The sim-to-real results page (``docs/results-sim-to-real.md``), from its record alone.

The record is what :func:`phri_intent.experiment.protocols.sim_to_real.run_sim_to_real`
returns plus the bench's context (``command``, ``created_utc``, ``threads``,
``total_wall_s``). Rows are keyed as in the record and shown by their descriptive names
(:data:`ROW_LABELS`, in table order); nothing of the protocol is imported.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from phri_intent.metrics import HORIZONS
from phri_intent.report.notes import NOTES_MARK, preserved_notes

#: A descriptive name of every row the record may hold (its keys), in table order.
ROW_LABELS: dict[str, str] = {
    "sim+ft-fc": "sim + fine-tune FC",
    "sim+ft-all": "sim + fine-tune all",
    "sim+twin": "sim + twins + fine-tune all",
    "real-only": "real trials only",
    "sim-only": "sim only",
    "constant-velocity": "constant velocity",
    "constant-acceleration": "constant acceleration",
    "impedance": "impedance rollout (no learned parameter)",
    "sim+ft-fc+mem": "sim + fine-tune FC + task memory",
    "real-only+mem": "real trials only + task memory",
    "constant-velocity+mem": "constant velocity + task memory",
}
#: The rows in table order.
_ROWS: tuple[str, ...] = tuple(ROW_LABELS)

#: Short names of the learned rows, for compact prose.
FT_FC, FT_ALL, TWIN = ROW_LABELS["sim+ft-fc"], ROW_LABELS["sim+ft-all"], ROW_LABELS["sim+twin"]
REAL, CV = ROW_LABELS["real-only"], ROW_LABELS["constant-velocity"]


def _fmt(v: dict[str, float], metric: str) -> str:
    return f"{v[metric + '_mm']:.2f} ± {v[metric + '_std_mm']:.2f}"


def _table(group: dict[str, Any], metric: str) -> list[str]:
    head = ["row", *(f"H{h} ({h * 8} ms)" for h in HORIZONS), "val H50"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in (r for r in _ROWS if r in group["rows"]):  # older records: fewer rows
        hz = group["rows"][row]
        cells = [ROW_LABELS[row], *(_fmt(hz[str(h)], metric) for h in HORIZONS)]
        cells.append(f"{group['val_e_rms_h50_mm'][row]:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def robots_text(robots: list[dict[str, Any]]) -> str:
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


def _operators_text(c: Mapping[str, Any]) -> str:
    """The operator randomisation of the base dataset, as a clause (may be empty)."""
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
    return operators


def _method(record: Mapping[str, Any]) -> list[str]:
    """The bullet list that says how the record was made."""
    c, mc, w = record["config"], record["model_config"], record["wall_s"]
    blocks = c.get("val_blocks", 1)
    where = (
        "the middle"
        if blocks == 1
        else f"{blocks} blocks centred at "
        + ", ".join(f"{(i + 0.5) / blocks:.0%}" for i in range(blocks))
        + " of the trial"
    )
    return [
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
        f"{', '.join(c['trajectories'])}; subjects {', '.join(c['subjects'])}"
        f"{_operators_text(c)}; robots: {robots_text(c['robots'])}; "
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
        f"- Twins (row '{TWIN}', `simulate_twins`): {c['twins']} simulated twins of each "
        "training trial: its own reference, and the person's recorded path (smoothed, "
        f"{c['twin_lead_s'][0]:g}-{c['twin_lead_s'][1]:g} s ahead) as the simulated "
        "person's intent, on a robot and with an arm drawn from the base dataset's, at the "
        "recording's pace; a draw is kept if its mean force is within a factor "
        f"{c['twin_force_ratio']:g} of the trial's. The pre-trained model is fine-tuned, "
        f"every layer, on the whole training trials plus their twins: {c['twin_epochs']} "
        f"epochs, lr {c['twin_lr']:g}, the last kept (the twins run the validation blocks' "
        "paths, so the blocks cannot pick the epoch, and the row's `val H50` is not a fair "
        "score to choose by: the recipe was chosen on pairs of training trials, "
        "`bench/twin_pairs.py`).",
    ]


def _group(g: str, group: Mapping[str, Any]) -> list[str]:
    """One person's (or the pooled) section: tables, gains and wins."""
    title = "All held-out trials pooled" if g == "pooled" else f"Person: {g}"
    gain, wins, n = group["gain_h50"], group["wins_h50"], group["n_trials"]
    return [
        f"## {title} ({n} held-out trials)",
        "",
        "e_RMS (mm):",
        "",
        *_table(dict(group), "e_rms"),
        "",
        "e_MAX (mm):",
        "",
        *_table(dict(group), "e_max"),
        "",
        f"Relative improvement of '{FT_FC}' at H50 (1 - e_row / e_other, mean e_RMS): over "
        f"'{REAL}' **{gain['vs_real_only']:+.1%}**, over '{CV}' "
        f"**{gain['vs_constant_velocity']:+.1%}** (target: >= +20 % for both). '{FT_ALL}': "
        f"{gain['ft_all_vs_real_only']:+.1%} over '{REAL}', "
        f"{gain['ft_all_vs_constant_velocity']:+.1%} over '{CV}'. Per trial at H50, "
        f"'{FT_FC}' beats '{REAL}' on {wins['sim+ft-fc_beats_real-only']}/{n} and '{CV}' on "
        f"{wins['sim+ft-fc_beats_constant-velocity']}/{n}; '{FT_ALL}' beats '{REAL}' on "
        f"{wins['sim+ft-all_beats_real-only']}/{n} and '{CV}' on "
        f"{wins['sim+ft-all_beats_constant-velocity']}/{n}.",
        "",
        f"'{TWIN}': over '{REAL}' **{gain['twin_vs_real_only']:+.1%}** "
        f"({wins['sim+twin_beats_real-only']}/{n} trials), over '{CV}' "
        f"**{gain['twin_vs_constant_velocity']:+.1%}** "
        f"({wins['sim+twin_beats_constant-velocity']}/{n}).",
        "",
        f"With a task memory of the training trials on each: '{FT_FC}' + memory over "
        f"'{REAL}' + memory **{gain['mem_vs_real_only_mem']:+.1%}** "
        f"({wins['sim+ft-fc+mem_beats_real-only+mem']}/{n} trials), over '{CV}' "
        f"**{gain['mem_vs_constant_velocity']:+.1%}** "
        f"({wins['sim+ft-fc+mem_beats_constant-velocity']}/{n}), over '{REAL}' without memory "
        f"{gain['mem_vs_real_only']:+.1%}, over '{CV}' + memory (a plain nearest-neighbour "
        f"library) {gain['mem_vs_constant_velocity_mem']:+.1%}.",
        "",
    ]


def render_markdown(record: Mapping[str, Any], notes: str) -> str:
    """The results page, from the JSON record alone (plus preserved notes)."""
    out = [
        "# Sim-to-real transfer on the real UR5 recordings",
        "",
        "Generated by `bench/sim_to_real.py` from its JSON record; do not edit above the notes "
        "marker.",
        "",
        *_method(record),
        "",
    ]
    for g, group in record["summary"].items():
        out += _group(g, group)
    rows = [r for r in _ROWS if all(r in f["e_rms_mm"] for f in record["folds"])]
    out += [
        "## Per held-out trial, e_RMS at H50 (mm)",
        "",
        "| held-out | "
        + " | ".join(ROW_LABELS[r] for r in rows)
        + " | best epochs (fine-tune FC / fine-tune all / real only) |",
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


def write_page(page: Path, record: Mapping[str, Any]) -> None:
    """Write the results page, keeping the notes of an existing one."""
    page.write_text(render_markdown(record, preserved_notes(page)))


def fold_line(test: str, e_rms_h50_mm: Mapping[str, float]) -> str:
    """A progress line for one held-out trial: each row's e_RMS at H50."""
    return (
        f"[{time.strftime('%H:%M:%S')}] {test}: H50 "
        + ", ".join(f"{r} {v:.2f}" for r, v in e_rms_h50_mm.items())
        + " mm"
    )


def summary_line(group: str, summary: Mapping[str, Any]) -> str:
    """One group's H50 errors and headline gains, on one line."""
    gain = summary["gain_h50"]
    return (
        f"{group}: H50 "
        + ", ".join(f"{r} {summary['rows'][r]['50']['e_rms_mm']:.2f}" for r in _ROWS)
        + f" mm; {FT_FC} vs real-only {gain['vs_real_only']:+.1%}, vs constant velocity "
        f"{gain['vs_constant_velocity']:+.1%}; {TWIN} {gain['twin_vs_real_only']:+.1%}, "
        f"{gain['twin_vs_constant_velocity']:+.1%}"
    )
