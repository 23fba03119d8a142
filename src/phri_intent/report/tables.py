"""Tables of the reproduction report, built from ``results.json`` alone.

A table is a header plus rows of strings, rendered to Markdown or HTML by
:mod:`phri_intent.report.render`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from phri_intent.metrics import HORIZON_KEYS

BASELINE_LABELS = {
    "hold": "hold",
    "constant-velocity": "const. vel.",
    "nominal": "nominal",
    "constant-acceleration": "const. acc.",
    "impedance": "impedance rollout",
}


def _baselines(scored: dict[str, Any]) -> list[str]:
    """The baselines a record holds, in :data:`BASELINE_LABELS` order (older records: fewer)."""
    return [b for b in BASELINE_LABELS if b in scored]


@dataclass(frozen=True)
class Table:
    """A titled table of strings."""

    title: str
    header: list[str]
    rows: list[list[str]]
    note: str = ""


def _pm(mean: float, std: float | None) -> str:
    return f"{mean:.2f}" if std is None else f"{mean:.2f} ± {std:.2f}"


def table_i(results: dict[str, Any]) -> Table:
    """Table I: e_MAX per model M_k and horizon, ours beside the paper's, with baselines."""
    its = results["iterations"]
    paper = results["paper"]["table_I_e_max_mm"]
    header = ["H"] + [f"{it['model']} (ours)" for it in its]
    header += [f"{m} (paper)" for m in paper]
    names = _baselines(its[-1]["baselines"])
    header += [f"{BASELINE_LABELS[b]} (last test set)" for b in names]
    rows = []
    for h in HORIZON_KEYS:
        row = [f"H{h}"]
        for it in its:
            std = it.get("e_max_std_mm", {}).get(h)
            row.append(_pm(it["e_max_mm"][h], std))
        row += [f"{paper[m][h]:.1f}" for m in paper]
        row += [f"{its[-1]['baselines'][b]['e_max_mm'][h]:.2f}" for b in names]
        rows.append(row)
    return Table(
        "Table I: e_MAX (mm) per model M_k and horizon",
        header,
        rows,
        "Each model is scored on test repetitions recorded with that model in the loop.",
    )


def table_e_rms(results: dict[str, Any]) -> Table:
    """e_RMS per model and horizon (the numbers behind Fig. 5), with the baselines."""
    its = results["iterations"]
    header = ["H"] + [it["model"] for it in its]
    names = [b for b in _baselines(its[0]["baselines"]) if all(b in it["baselines"] for it in its)]
    header += [f"{BASELINE_LABELS[b]} (per model's test set)" for b in names]
    rows = []
    for h in HORIZON_KEYS:
        row = [f"H{h}"] + [_pm(it["e_rms_mm"][h], it["e_rms_std_mm"][h]) for it in its]
        for b in names:
            row.append(" / ".join(f"{it['baselines'][b]['e_rms_mm'][h]:.2f}" for it in its))
        rows.append(row)
    note = "Mean ± std across test trials."
    if all("intent_e_rms_mm" in it for it in its):
        rows.append(
            ["vs intention H50"]
            + [f"{it['intent_e_rms_mm']['50']:.2f}" for it in its]
            + [""] * len(names)
        )
        note += (
            " The last row scores the same forecasts against the simulated person's hidden "
            "desired path x_ref,h, which only a simulation knows."
        )
    return Table("e_RMS (mm) per model and horizon (Fig. 5)", header, rows, note)


def table_ii(results: dict[str, Any]) -> Table:
    """Table II: Case I before and after transfer, ours beside the paper's."""
    c = results["transfer"]["case_I"]
    p = results["paper"]["table_II"]
    header = [
        "H",
        "M_K e_RMS",
        "M_K e_MAX",
        "M_TL e_RMS",
        "M_TL e_MAX",
        "paper M_3 e_RMS",
        "paper M_3 e_MAX",
        "paper M_TL e_RMS",
        "paper M_TL e_MAX",
    ]
    names = _baselines(c["baselines"])
    header += [f"{BASELINE_LABELS[b]} e_RMS" for b in names]
    rows = []
    for h in HORIZON_KEYS:
        rows.append(
            [
                f"H{h}",
                _pm(c["before"]["e_rms_mm"][h], c["before"]["e_rms_std_mm"][h]),
                f"{c['before']['e_max_mm'][h]:.2f}",
                _pm(c["after"]["e_rms_mm"][h], c["after"]["e_rms_std_mm"][h]),
                f"{c['after']['e_max_mm'][h]:.2f}",
                f"{p['before']['e_rms_mm'][h]:.2f}",
                f"{p['before']['e_max_mm'][h]:.2f}",
                f"{p['after']['e_rms_mm'][h]:.2f}",
                f"{p['after']['e_max_mm'][h]:.2f}",
            ]
            + [f"{c['baselines'][b]['e_rms_mm'][h]:.2f}" for b in names]
        )
    note = ""
    ca = results["transfer"].get("case_I_absolute")
    if ca is not None:
        for h in HORIZON_KEYS:
            rows.append(
                [
                    f"H{h} (absolute)",
                    f"{ca['before']['e_rms_mm'][h]:.2f}",
                    f"{ca['before']['e_max_mm'][h]:.2f}",
                    f"{ca['after']['e_rms_mm'][h]:.2f}",
                    f"{ca['after']['e_max_mm'][h]:.2f}",
                ]
                + [""] * (len(header) - 5)
            )
        note = (
            "Rows marked (absolute): the paper's own form of the model (absolute inputs and "
            "output), trained on data recorded with M_K in the loop and fine-tuned the same way."
        )
    return Table("Table II: transfer Case I (new trajectory), mm", header, rows, note)


def table_transfer_cases(results: dict[str, Any]) -> Table:
    """Cases II and III: e_RMS at H50 before/after transfer per subject and for the panel."""
    header = [
        "case",
        "who / what",
        "M_K e_RMS H50",
        "M_TL e_RMS H50",
        "M_K e_MAX H50",
        "M_TL e_MAX H50",
        "const. vel. e_RMS H50",
    ]
    rows = []
    c2 = results["transfer"]["case_II"]
    for name, s in c2.get("subjects", {}).items():
        rows.append(
            [
                "II",
                name,
                f"{s['before']['e_rms_mm']['50']:.2f}",
                f"{s['after']['e_rms_mm']['50']:.2f}",
                f"{s['before']['e_max_mm']['50']:.2f}",
                f"{s['after']['e_max_mm']['50']:.2f}",
                f"{s['baselines']['constant-velocity']['e_rms_mm']['50']:.2f}",
            ]
        )
    c3 = results["transfer"]["case_III"]
    rows.append(
        [
            "III",
            c3["label"],
            f"{c3['before']['e_rms_mm']['50']:.2f}",
            f"{c3['after']['e_rms_mm']['50']:.2f}",
            f"{c3['before']['e_max_mm']['50']:.2f}",
            f"{c3['after']['e_max_mm']['50']:.2f}",
            f"{c3['baselines']['constant-velocity']['e_rms_mm']['50']:.2f}",
        ]
    )
    return Table("Transfer Cases II (subjects) and III (panel), mm (Fig. 8)", header, rows)


def table_iii(results: dict[str, Any]) -> Table:
    """Table III: data collection and training time, ours beside the paper's."""
    t = results["timing_s"]
    p = results["paper"]["table_III_min"]
    rows = [
        [
            "dataset collection (robot time)",
            f"{t['iteration_collect'] / 60:.1f} min",
            f"{t['transfer_collect'] / 60:.1f} min",
            f"{p['iteration_collect']:.0f} ± 10 min",
            f"{p['transfer_collect']:.0f} ± 2 min",
        ],
        [
            "training (wall time, this machine)",
            f"{t['iteration_train'] / 60:.1f} min",
            f"{t['transfer_train'] / 60:.1f} min",
            f"{p['iteration_train']:.0f} ± 5 min",
            f"{p['transfer_train']:.0f} ± 1 min",
        ],
    ]
    return Table(
        "Table III: time for data collection and training",
        ["", "iteration (ours)", "transfer (ours)", "iteration (paper)", "transfer (paper)"],
        rows,
        "Ours: mean per iteration and per transfer of this run's preset; the paper's on a "
        "laptop GPU with 20 repetitions per trajectory.",
    )


def table_controllers(results: dict[str, Any]) -> Table:
    """Force RMS per controller and the t-tests (Fig. 9)."""
    c = results["controllers"]
    rows = []
    keys = [("mg", "MG"), ("imp", "IMP"), ("cgt_tl", "CGT + M_TL")]
    for k, lab in (
        ("mpc_tl", "MPC + M_TL"),
        ("mpc_tl_alpha", "MPC + M_TL, online alpha"),
        ("mpc_tl_alpha_max", "MPC + M_TL, alpha fixed at the policy's upper bound"),
        ("mpc_intention_alpha", "MPC + the intention's baseline, online alpha (0.8-0.99)"),
    ):
        if k in c["f_rms_n"]:
            keys.append((k, lab))
    for k, label in keys:
        v = c["f_rms_n"][k]
        mean = sum(v) / len(v)
        std = (sum((x - mean) ** 2 for x in v) / max(1, len(v) - 1)) ** 0.5
        di = c.get("intent_rms_mm", {}).get(k)
        row = [label, str(len(v)), f"{mean:.2f} ± {std:.2f}"]
        if "intent_rms_mm" in c:
            row.append("" if di is None else f"{sum(di) / len(di):.2f}")
        rows.append(row)
    width = 4 if "intent_rms_mm" in c else 3
    rows.append([""] * width)
    pi = c.get("p_values_intent", {})
    for k, v in c["p_values"].items():
        row = [
            f"p {k.replace('_vs_', ' vs ')}",
            "",
            f"{v:.3g} (paired {c['p_values_paired'][k]:.3g})",
        ]
        if width == 4:
            row.append(f"{pi[k]:.3g}" if k in pi else "")
        rows.append(row)
    header = ["controller", "trials", "f_RMS (N)"]
    if width == 4:
        header.append("intention RMS distance (mm)")
    return Table(
        f"Force RMS (eq. 15), subject {c['subject']}",
        header,
        rows,
        "Welch t-test; the paired test uses that every controller ran the same seeds.",
    )


def table_claims(results: dict[str, Any]) -> Table:
    """The paper's claims, each checked on the measured figures."""
    rows = [
        ["yes" if c["holds"] else "**no**", c["text"], c["evidence"]] for c in results["claims"]
    ]
    return Table("Claims", ["holds", "claim", "evidence"], rows)


def all_tables(results: dict[str, Any]) -> list[Table]:
    """Every table of the report, in order."""
    return [
        table_claims(results),
        table_i(results),
        table_e_rms(results),
        table_ii(results),
        table_transfer_cases(results),
        table_iii(results),
        table_controllers(results),
    ]
