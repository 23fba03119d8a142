"""Figures of the reproduction report (in the manner of the paper's Fig. 5-9).

Each function takes results (and saved traces) and returns a matplotlib Figure; nothing
here computes a metric.
"""

from __future__ import annotations

from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from phri_intent.metrics import H_LONG_KEY, HORIZON_KEYS  # noqa: E402

DT = 0.008


def fig5_iterations(results: dict[str, Any]) -> Figure:
    """e_RMS per iteration, one panel per horizon, with constant velocity for reference."""
    its = results["iterations"]
    fig, axes = plt.subplots(1, 4, figsize=(13, 3.2), sharey=False)
    x = np.arange(len(its))
    for ax, h in zip(axes, HORIZON_KEYS, strict=True):
        m = [it["e_rms_mm"][h] for it in its]
        s = [it["e_rms_std_mm"][h] for it in its]
        ax.bar(x, m, yerr=s, color="tab:blue", alpha=0.8, capsize=3, label="LSTM+FC")
        const_vel = [it["baselines"]["constant-velocity"]["e_rms_mm"][h] for it in its]
        ax.plot(x, const_vel, "k--o", ms=3, label="const. vel.")
        ax.set_xticks(x, [it["model"] for it in its])
        ax.set_title(f"H{h} ({int(h) * DT:.2f} s)")
        ax.set_ylabel("e_RMS (mm)")
    axes[0].legend(fontsize=7)
    fig.suptitle("Fig. 5: e_RMS per model iteration and horizon")
    fig.tight_layout()
    return fig


def fig_horizons(traces: dict[str, dict[str, np.ndarray]], title: str) -> Figure:
    """Predicted horizons (black) drawn over the executed path (dashed red), per model."""
    n = len(traces)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.6), squeeze=False)
    for ax, (name, tr) in zip(axes[0], traces.items(), strict=True):
        x = tr["x"]
        ax.plot(tr["x_ref_r"][:, 0], tr["x_ref_r"][:, 1], color="0.7", lw=1, label="nominal")
        if np.all(np.isfinite(tr["x_ref_h"])):
            ax.plot(
                tr["x_ref_h"][:, 0],
                tr["x_ref_h"][:, 1],
                color="tab:green",
                lw=1,
                label="intention (hidden)",
            )
        for p in tr["pred"]:
            ax.plot(p[:, 0], p[:, 1], color="k", lw=0.6)
        ax.plot(x[:, 0], x[:, 1], "r--", lw=1, label="executed")
        ax.set_title(name)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal", adjustable="datalim")
    axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def fig8_transfer(results: dict[str, Any]) -> Figure:
    """e_RMS at H50 before and after transfer, for the subjects and the panel."""
    c2 = results["transfer"]["case_II"].get("subjects", {})
    c3 = results["transfer"]["case_III"]
    labels = list(c2) + ["panel"]
    before = [s["before"]["e_rms_mm"][H_LONG_KEY] for s in c2.values()] + [
        c3["before"]["e_rms_mm"][H_LONG_KEY]
    ]
    after = [s["after"]["e_rms_mm"][H_LONG_KEY] for s in c2.values()] + [
        c3["after"]["e_rms_mm"][H_LONG_KEY]
    ]
    const_vel = [s["baselines"]["constant-velocity"]["e_rms_mm"][H_LONG_KEY] for s in c2.values()]
    const_vel.append(c3["baselines"]["constant-velocity"]["e_rms_mm"][H_LONG_KEY])
    x = np.arange(len(labels))
    fig, ax = plt.subplots(figsize=(7, 3.4))
    ax.bar(x - 0.2, before, 0.4, label="M_K (before TL)")
    ax.bar(x + 0.2, after, 0.4, label="M_TL (after TL)")
    ax.plot(x, const_vel, "k_", ms=18, mew=2, label="const. vel.")
    ax.set_xticks(x, labels)
    ax.set_ylabel("e_RMS H50 (mm)")
    ax.set_title("Fig. 8: transfer to new subjects (Case II) and the panel (Case III)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def fig9_forces(results: dict[str, Any]) -> Figure:
    """Force RMS per controller with the t-test p-values."""
    c = results["controllers"]
    keys = [("mg", "MG"), ("imp", "IMP"), ("cgt_tl", "CGT+M_TL")]
    data = [c["f_rms_n"][k] for k, _ in keys]
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    ax.boxplot(data, tick_labels=[lab for _, lab in keys])
    top = max(max(d) for d in data)
    pairs = [("mg", "imp", 0, 1), ("cgt_tl", "imp", 2, 1), ("cgt_tl", "mg", 2, 0)]
    for i, (a, b, ia, ib) in enumerate(pairs):
        p = (
            c["p_values"][f"{a}_vs_{b}"]
            if f"{a}_vs_{b}" in c["p_values"]
            else c["p_values"][f"{b}_vs_{a}"]
        )
        y = top * (1.06 + 0.08 * i)
        ax.plot([ia + 1, ib + 1], [y, y], color="red" if p < 0.05 else "0.5", lw=1.5)
        ax.text((ia + ib) / 2 + 1, y, f"p={p:.2g}", ha="center", va="bottom", fontsize=8)
    ax.set_ylabel("f_RMS (N)")
    ax.set_ylim(top=top * 1.35)
    ax.set_title("Fig. 9: human force RMS per controller (red: p < 0.05)")
    fig.tight_layout()
    return fig


#: Controllers of the issue-14 comparison, in plotting order, with their labels.
CONTROLLER_LABELS = (
    ("mg", "MG"),
    ("imp", "IMP"),
    ("cgt_tl", "CGT+TL"),
    ("mpc_tl", "MPC+TL"),
    ("mpc_tl_alpha", "MPC+TL\n+alpha"),
    ("mpc_tl_alpha_max", "MPC+TL\nalpha_max"),
    ("mpc_intention_alpha", "MPC+intention\n+alpha"),
)


def _p_bracket(ax: Any, i: int, j: int, y: float, p: float) -> None:
    """A bracket from box i to box j (1-based) at height y, red when p < 0.05."""
    ax.plot([i, j], [y, y], color="red" if p < 0.05 else "0.5", lw=1.5)
    ax.text((i + j) / 2, y, f"p={p:.2g}", ha="center", va="bottom", fontsize=8)


def fig_controllers(results: dict[str, Any]) -> Figure:
    """Force RMS (eq. 15) and RMS distance from the hidden intention per controller.

    Boxes over the trials of ``results["controllers"]``; brackets give the Welch t-tests of
    the MPC controllers against CGT+TL (``p_values`` and ``p_values_intent``). Controllers
    missing from the results are left out (MG and IMP have no intention distance).
    """
    c = results["controllers"]
    panels = (
        ("f_rms_n", "p_values", "f_RMS (N)", "human force RMS"),
        ("intent_rms_mm", "p_values_intent", "RMS distance (mm)", "distance from the intention"),
    )
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.9))
    for ax, (key, pkey, ylabel, title) in zip(axes, panels, strict=True):
        vals = c.get(key, {})
        keys = [(k, lab) for k, lab in CONTROLLER_LABELS if k in vals]
        data = [vals[k] for k, _ in keys]
        ax.boxplot(data, tick_labels=[lab for _, lab in keys])
        means = [float(np.mean(d)) for d in data]
        ax.plot(np.arange(1, len(data) + 1), means, "k^", ms=5, label="mean")
        pos = {k: i + 1 for i, (k, _) in enumerate(keys)}
        top = max(max(d) for d in data)
        level = 0
        for m in ("mpc_tl", "mpc_tl_alpha"):
            p = c.get(pkey, {}).get(f"{m}_vs_cgt_tl")
            if p is None or m not in pos or "cgt_tl" not in pos:
                continue
            _p_bracket(ax, pos["cgt_tl"], pos[m], top * (1.05 + 0.09 * level), p)
            level += 1
        ax.set_ylim(top=top * (1.12 + 0.09 * level))
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.legend(fontsize=7, loc="lower left")
    fig.suptitle(
        f"Controllers over the same trials, subject {c.get('subject', '?')} "
        "(t-tests vs CGT+TL; red: p < 0.05)"
    )
    fig.tight_layout()
    return fig
