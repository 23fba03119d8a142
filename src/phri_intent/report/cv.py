"""Markdown of the unseen-trials protocol (:mod:`~phri_intent.experiment.protocols.real_cv`).

Computing never draws: this module reads only the JSON record the bench writes
(``bench/unseen_trials.py``), so a page can be re-rendered from a committed record.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from phri_intent.metrics import H_LONG_KEY, HORIZON_KEYS

#: Section titles per fold kind, in report order.
KIND_TITLES = {
    "new-shape": "New path shape (inside a person: every trial of one shape held out)",
    "new-person": "New person (every trial of one person held out)",
    "trial": "Leave one trial out (inside a person)",
}


def _pct(v: float) -> str:
    return f"{v * 100:+.1f} %"


def kind_table(kind_summary: Mapping[str, Any]) -> list[str]:
    """One fold kind: e_RMS / e_MAX per horizon, and the gains over the rollout and ridge."""
    rows = kind_summary["rows"]  # keys are strings: the record went through JSON
    lines = [
        "| row | H5 | H10 | H20 | H50 | H50 vs impedance | H50 vs ridge | val H50 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        cells = [f"{r['e_rms_mm'][h]:.3f} / {r['e_max_mm'][h]:.1f}" for h in HORIZON_KEYS]
        vi = r.get("vs_impedance", {})
        vr = r.get("vs_ridge", {})
        h50 = H_LONG_KEY
        lines.append(
            f"| {name} | "
            + " | ".join(cells)
            + f" | {_pct(vi[h50]) if vi else '-'} | {_pct(vr[h50]) if vr else '-'} | "
            f"{r['val_e_rms_mm'][h50]:.2f} |"
        )
    return lines


def gains_table(kind_summary: Mapping[str, Any], reference: str) -> list[str]:
    """Gain of every row over ``reference`` at each horizon (positive: the row is better)."""
    key = {"impedance": "vs_impedance", "ridge": "vs_ridge"}[reference]
    lines = [
        f"| row | H5 vs {reference} | H10 | H20 | H50 |",
        "|---|---|---|---|---|",
    ]
    for name, r in kind_summary["rows"].items():
        g = r.get(key)
        if not g:
            continue
        vals = [g[h] for h in HORIZON_KEYS]
        lines.append(f"| {name} | " + " | ".join(_pct(v) for v in vals) + " |")
    return lines


def render_unseen(record: Mapping[str, Any]) -> str:
    """The whole page: how it was run, the chosen recipe, then each fold kind's tables.

    ``record`` is the bench's JSON record as read back (string horizon keys).
    """
    out = [
        "# Predictions on unseen trials: new shapes, new persons",
        "",
        f"Measured by `{record['command']}` on {record['date']} ({record['wall_min']:.0f} min "
        "on this 2-core machine). e_RMS / e_MAX in mm over the test trials' windows pooled, "
        "then averaged over the folds of a kind; gains are `1 - row / reference` of that "
        "mean e_RMS (positive: the row is better). `val H50` is the row's e_RMS on the "
        "validation blocks cut from the fold's *training* trials: what recipes are chosen on.",
        "",
    ]
    chosen = record.get("chosen")
    if chosen:
        out += [
            f"**Chosen on validation** (mean val e_RMS at H50 over the new-shape and "
            f"new-person folds, learned rows only): `{chosen['row']}`.",
            "",
            "| row | mean val e_RMS H50 (mm) |",
            "|---|---|",
        ]
        out += [f"| {n} | {v:.3f} |" for n, v in chosen["scores"].items()]
        out.append("")
    for kind, title in KIND_TITLES.items():
        s = record["summary"].get(kind)
        if not s:
            continue
        out += [f"## {title}", "", f"{s['folds']} folds.", ""]
        out += kind_table(s)
        out += ["", *gains_table(s, "impedance"), ""]
        folds = [f for f in record["folds"] if f["kind"] == kind]
        out += ["Per fold, e_RMS at H50 (mm):", ""]
        names = list(folds[0]["rows"]) if folds else []
        out.append("| fold | " + " | ".join(names) + " |")
        out.append("|---|" + "---|" * len(names))
        for f in folds:
            out.append(
                f"| {f['name']} | "
                + " | ".join(f"{f['rows'][n]['e_rms_mm']['50']:.2f}" for n in names)
                + " |"
            )
        out.append("")
    return "\n".join(out)
