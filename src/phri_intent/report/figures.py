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

HORIZONS = ("5", "10", "20", "50")
DT = 0.008


def fig5_iterations(results: dict[str, Any]) -> Figure:
    """e_RMS per iteration, one panel per horizon, with constant velocity for reference."""
    its = results["iterations"]
    fig, axes = plt.subplots(1, 4, figsize=(13, 3.2), sharey=False)
    x = np.arange(len(its))
    for ax, h in zip(axes, HORIZONS, strict=True):
        m = [it["e_rms_mm"][h] for it in its]
        s = [it["e_rms_std_mm"][h] for it in its]
        ax.bar(x, m, yerr=s, color="tab:blue", alpha=0.8, capsize=3, label="LSTM+FC")
        cv = [it["baselines"]["constant-velocity"]["e_rms_mm"][h] for it in its]
        ax.plot(x, cv, "k--o", ms=3, label="const. vel.")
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
    before = [s["before"]["e_rms_mm"]["50"] for s in c2.values()] + [c3["before"]["e_rms_mm"]["50"]]
    after = [s["after"]["e_rms_mm"]["50"] for s in c2.values()] + [c3["after"]["e_rms_mm"]["50"]]
    cv = [s["baselines"]["constant-velocity"]["e_rms_mm"]["50"] for s in c2.values()]
    cv.append(c3["baselines"]["constant-velocity"]["e_rms_mm"]["50"])
    x = np.arange(len(labels))
    fig, ax = plt.subplots(figsize=(7, 3.4))
    ax.bar(x - 0.2, before, 0.4, label="M_K (before TL)")
    ax.bar(x + 0.2, after, 0.4, label="M_TL (after TL)")
    ax.plot(x, cv, "k_", ms=18, mew=2, label="const. vel.")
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
