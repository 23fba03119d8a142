"""The forecast-value table, figure and docs page, from a record's summary alone (issue 26).

The record is ``bench/forecast_value.py``'s (or ``results.json``'s ``forecast_value``): its
``summary.tables`` hold per group (a subject, or ``mean`` over subjects) and guard setting
one row per controller, alpha and forecast; nothing here computes a metric.
"""

from __future__ import annotations

import math
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

#: Column order and labels of the forecasts.
FORECAST_LABELS: tuple[tuple[str, str], ...] = (
    ("none", "no forecast (nominal)"),
    ("constant-velocity", "constant velocity"),
    ("impedance", "impedance rollout"),
    ("human-target", "held target x + K F"),
    ("path-lstm", "fine-tuned path LSTM"),
    ("intention-baseline", "intention, eq. 12 inverted"),
    ("intention", "intention model"),
    ("oracle", "intention oracle"),
)


def _rows(record: dict[str, Any], group: str, guard: str) -> list[dict[str, Any]]:
    return list(record["summary"]["tables"].get(group, {}).get(guard, []))


def _present(rows: list[dict[str, Any]]) -> list[tuple[str, str]]:
    have = {r["forecast"] for r in rows}
    return [(k, lab) for k, lab in FORECAST_LABELS if k in have]


def _fmt_p(p: float | None) -> str:
    return "" if p is None else (f"p={p:.3f}" if p >= 0.001 else "p<0.001")


def table_markdown(
    record: dict[str, Any], group: str, guard: str = "off", *, pvalues: bool = False
) -> list[str]:
    """A markdown table: rows controller and alpha, columns forecasts, cells ``f / d``.

    ``f`` is the mean f_RMS (N), ``d`` the mean RMS distance from the intention (mm); a cell
    with divergent trials says how many, in bold.
    """
    rows = _rows(record, group, guard)
    cols = _present(rows)
    if not rows:
        return []
    keys = list(dict.fromkeys((r["controller"], r["alpha"]) for r in rows))
    by = {(r["controller"], r["alpha"], r["forecast"]): r for r in rows}
    out = [
        "| controller, alpha | " + " | ".join(lab for _, lab in cols) + " |",
        "| --- |" + " --- |" * len(cols),
    ]
    for c, a in keys:
        cells = []
        for k, _ in cols:
            r = by.get((c, a, k))
            if r is None:
                cells.append("")
                continue
            txt = f"{r['f_rms_n']:.2f} / {r['intent_rms_mm']:.2f}"
            if r["divergent"]:
                txt = f"**{txt} ({r['divergent']}/{r['trials']} diverge)**"
            if pvalues and k not in ("constant-velocity",):
                ps = [
                    f"{lab} {_fmt_p(r.get(name))}"
                    for name, lab in (("p_vs_cv", "vs CV"), ("p_vs_rollout", "vs rollout"))
                    if r.get(name) is not None
                ]
                if ps:
                    txt += "<br><sub>" + ", ".join(ps) + "</sub>"
            cells.append(txt)
        out.append(f"| {c.upper()}, {a:g} | " + " | ".join(cells) + " |")
    return out


def fig_forecast_value(record: dict[str, Any], group: str) -> Figure:
    """Mean f_RMS per forecast against alpha, one panel per controller, guard on (solid).

    The unguarded runs are drawn faint where they differ; a red cross marks an unguarded
    cell with divergent trials. The gap between constant velocity and the oracle is the
    headroom a forecast of the intention could take.
    """
    on, off = _rows(record, group, "on"), _rows(record, group, "off")
    base = on or off
    controllers = list(dict.fromkeys(r["controller"] for r in base))
    fig, axes = plt.subplots(1, len(controllers), figsize=(5.2 * len(controllers), 3.8))
    axes_list = list(axes) if len(controllers) > 1 else [axes]
    for ax, ctrl in zip(axes_list, controllers, strict=True):
        for i, (k, lab) in enumerate(_present(base)):
            color = f"C{i}"
            style = "--" if k == "oracle" else "-"
            for rows, alpha_, lw, label in ((on, 1.0, 1.8, lab), (off, 0.35, 1.0, None)):
                pts = sorted(
                    (r["alpha"], r["f_rms_n"], r["divergent"])
                    for r in rows
                    if r["controller"] == ctrl and r["forecast"] == k
                )
                if not pts:
                    continue
                xs, ys = [p[0] for p in pts], [p[1] for p in pts]
                ax.plot(
                    xs, ys, style, marker="o", ms=3, color=color, lw=lw, alpha=alpha_, label=label
                )
                for x, y, d in pts:
                    if d and rows is off:
                        ax.plot([x], [y], "x", color="red", ms=8)
        ax.set_yscale("log")
        ax.set_xlabel("alpha (fixed)")
        ax.set_ylabel("mean f_RMS (N)")
        ax.set_title(f"{ctrl.upper()} (solid: guard on; faint: off; red x: diverges)")
        ax.grid(True, which="both", alpha=0.3)
    axes_list[0].legend(fontsize=7)
    fig.suptitle(f"What each forecast is worth to the person ({group})")
    fig.tight_layout()
    return fig


def guard_lines(record: dict[str, Any]) -> list[str]:
    """The guard's fallbacks and cost per cell run both ways, as a markdown table."""
    rows = record["summary"]["guard_cost"]
    out = [
        "| controller, alpha | forecast | subject | f_RMS off / on (N) | cost | divergent off / on "
        "| trips | steps on fallback |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        out.append(
            f"| {r['controller'].upper()}, {r['alpha']:g} | {r['forecast']} | {r['subject']} | "
            f"{r['f_off_n']:.2f} / {r['f_on_n']:.2f} | {100 * r['cost']:+.1f} % | "
            f"{r['diverged_off']} / {r['diverged_on']} | {r['trips']} | "
            f"{100 * r['fallback_share']:.1f} % |"
        )
    return out


def closed_lines(record: dict[str, Any]) -> list[str]:
    """The gap each forecast closes and the guard's worst costs, from the record's summary."""
    s = record["summary"]
    out: list[str] = []
    want = {("cgt", 0.8), ("mpc", 0.95), ("mpc", 0.99)}
    by: dict[str, list[str]] = {}
    for r in s.get("gap_closed", []):
        if (r["controller"], float(r["alpha"])) in want and r["closed"] is not None:
            by.setdefault(r["forecast"], []).append(
                f"{r['controller'].upper()} {r['alpha']:g} {100 * r['closed']:.0f} %"
            )
    if by:
        out += [
            "Share of the constant-velocity -> oracle gap in mean f_RMS closed, guard on: "
            + "; ".join(f"{f}: {', '.join(v)}" for f, v in by.items())
            + ".",
            "",
        ]
    calm = [
        r
        for r in s["guard_cost"]
        if r["diverged_off"] == 0 and r["diverged_on"] == 0 and r["cost"] > 0.005
    ]
    calm.sort(key=lambda r: -r["cost"])
    if calm:
        out += [
            "Largest guard costs where nothing diverged: "
            + "; ".join(
                f"{r['controller'].upper()} {r['alpha']:g} {r['forecast']} {r['subject']} "
                f"{100 * r['cost']:+.1f} %"
                for r in calm[:6]
            )
            + ".",
            "",
        ]
    cv_div = {k: v for k, v in s.get("divergent_with_cv", {}).items() if v}
    if cv_div:
        out += [
            "Counted as divergent even with constant velocity (the person's intention runs "
            "more than the divergence distance ahead of any tip, whatever the forecast): "
            + ", ".join(f"{k} ({v} trials)" for k, v in cv_div.items())
            + ".",
            "",
        ]
    return out


def subjects_section(record: dict[str, Any]) -> list[str]:
    """A further record's mean-over-subjects tables (guard off and on) and its guard line."""
    s, cfg = record["summary"], record["config"]
    prov = record.get("provenance", {})
    lines = [
        f"## Mean over subjects {', '.join(cfg['subjects'])}",
        "",
        f"{cfg['trials_per_trajectory']} trials per trajectory and subject; record: commit "
        f"`{prov.get('commit')}`, command `{prov.get('command')}`. Divergent trials: "
        f"{s['divergent_without_guard']} without the guard, {s['divergent_with_guard']} with "
        "it; largest guard cost where nothing diverged: "
        + (
            "n/a"
            if s["max_guard_cost_where_none_diverged"] is None
            else f"{100 * s['max_guard_cost_where_none_diverged']:+.2f} %"
        )
        + " (per subject: the record's `summary.guard_cost`).",
        "",
    ]
    if any(is_drawn_name(n) for n in cfg["subjects"]):
        lines += [
            "These people are drawn at random from the box the built-in subjects span "
            "(`phri_intent.operator.population.draw_people`, named `aside-<seed>-<index>`): "
            "no threshold and no model was set on them.",
            "",
        ]
    lines += closed_lines(record)
    for guard in ("off", "on"):
        lines += [f"### guard {guard}", "", *table_markdown(record, "mean", guard), ""]
    return lines


def is_drawn_name(name: str) -> bool:
    """Whether a subject name is a drawn person's (``aside-<seed>-<index>``)."""
    parts = name.split("-")
    return len(parts) == 3 and parts[0] == "aside" and all(p.isdigit() for p in parts[1:])


def guard_text(g: dict[str, Any]) -> str:
    """The guard's rules in words, with the thresholds the record ran.

    Older records lack the newer rules: each is told only where its setting is in the record.
    """

    def get(k: str, default: float) -> float:
        return float(g.get(k, default))

    tau = get("error_tau_s", 0.05) * 1000
    runaway = (
        f"when both the forecast's and constant velocity's errors grow past "
        f"{get('runaway_m', 0.008) * 1000:g} mm (the tip's motion is no longer smooth: the "
        "loop runs away, which drags every forecast's error up)"
    )
    if "runaway_ratio" in g:
        runaway += (
            f", the forecast's error is at least {get('runaway_ratio', 0.75):g}x constant "
            "velocity's (a forecast clearly better than its fallback is not replaced by it) "
            f"and the person's power into the robot (u_h . xd, smoothed over "
            f"{get('power_tau_s', 0.3):g} s) is below {get('runaway_power_w', 0.5):g} W (a "
            "person who leads does positive work; in a runaway the robot moves the person)"
        )
    fallback = (
        "the intention's physical estimate (eq. 12 inverted, x + u_h / K_h moved along the "
        "tip's velocity: the robot goes where the person pulls)"
        if g.get("fallback") == "intention"
        else "constant velocity"
    )
    cos = get("agree_cos", 0.5)
    deg = math.degrees(math.acos(max(-1.0, min(1.0, cos))))
    return (
        "The guard (`phri_intent.predict.guard`) sits between the forecast and the "
        f"controller. Each step it scores the forecast's {int(get('check_index', 19)) + 1}th "
        f"point made {int(get('check_index', 19)) + 1} steps ago against where the tip is now "
        f"(smoothed over {tau:g} ms), and the same error of constant velocity. It hands the "
        f"controller {fallback} instead (blended in over {get('ramp_s', 0.1):g} s) "
        f"{runaway}, or when the forecast's error is over {get('error_on_m', 0.01) * 1000:g} "
        f"mm and {get('error_ratio', 3.0):g}x constant velocity's while the person pushes "
        f"with more than {get('force_on_n', 9.0):g} N (smoothed over "
        f"{get('force_tau_s', 0.2):g} s) and pulls elsewhere: a forecast whose point lies "
        f"where they pull (within {deg:.0f} degrees), at least |u_h| / "
        f"{get('agree_stiffness', 4000.0):g} N/m ahead (eq. 12 for a stiff arm), is one "
        "they agree with and is kept, however far the tip lags it"
        + (
            " (for the error test, its point ahead of constant velocity's counts too: the "
            "intention moves on while the tip follows)"
            if "runaway_ratio" in g
            else ""
        )
        + f". The forecast comes back after its error has stayed low for "
        f"{get('hold_s', 1.0):g} s, doubled at each further trip of the episode. Its "
        "thresholds were set on the built-in subjects' trials, then run unchanged on "
        "people kept aside."
    )


def render_page(
    record: dict[str, Any], headline: str = "cautious", more: list[dict[str, Any]] | None = None
) -> str:
    """docs/forecast-value.md from the bench record alone (and ``more`` records' sections)."""
    s = record["summary"]
    cfg = record["config"]
    groups = list(s["tables"])
    prov = {k: record.get("provenance", {}).get(k) for k in ("commit", "date", "command")}
    lines = [
        "# What a forecast is worth to the person (issue 26)",
        "",
        "<!-- rendered by phri_intent.report.forecast_value from "
        "bench/results/forecast_value.json; do not edit by hand -->",
        "",
        f"Record: commit `{prov['commit']}`, {prov['date']}; command `{prov['command']}`.",
        f"Subjects {', '.join(cfg['subjects'])}; trajectories {', '.join(cfg['trajectories'])}, "
        f"{cfg['trials_per_trajectory']} trials each per subject, seed {cfg['seed']} (the "
        "trials of `reproduce --preset quick`'s controller stage), the same trials for every "
        "forecast. Learned forecasts: "
        + (", ".join(f"{k} `{v}`" for k, v in record.get("models", {}).items()) or "none")
        + ".",
        "",
        "Each cell: mean f_RMS (eq. 15, N) / mean RMS distance of the tip from the person's "
        "hidden intention (mm). A trial diverges where its tip is ever more than "
        f"{cfg['divergence_m']} m from the intention or its f_RMS exceeds "
        f"{cfg['divergence_ratio']:g}x constant velocity's on the same trial.",
        "",
    ]
    lines += [
        "Forecasts: *no forecast* hands the controller the nominal reference (how the paper "
        "records D_0); *constant velocity* and the *impedance rollout* extrapolate the tip; "
        "the *held target* is the authors' `human_traj_estimator`, x + K F with K = 1e-4 m/N, "
        "held over the horizon; the *path LSTM* is `reproduce`'s fine-tuned M_TL; the "
        "*intention, eq. 12 inverted* is x + u_h / K_h moved along the tip's velocity "
        "(`phri_intent.predict.intention`, K_h = 750 N/m), the *intention model* an LSTM "
        "trained on the simulated people's intention (`train --target intention`); the "
        "*intention oracle* is the simulator's hidden x_ref_h ahead (a perfect forecast of "
        "the intention, `phri_intent.sim.loop.IntentionOracle`). One cell alone: "
        "`phri-intent simulate --controller mpc --alpha 0.99 --forecast impedance [--guard]`.",
        "",
        guard_text(cfg.get("guard") or {}),
        "",
    ]
    order = [headline] + [g for g in groups if g != headline]
    for g in order:
        if g not in s["tables"]:
            continue
        for guard, title in (("off", "guard off"), ("on", "guard on")):
            lines += [f"## {g}: {title}", ""]
            lines += table_markdown(record, g, guard, pvalues=(g != "mean"))
            lines.append("")
    lines += [
        "## The guard",
        "",
        f"Divergent trials: {s['divergent_without_guard']} without the guard, "
        f"{s['divergent_with_guard']} with it. Largest change of mean f_RMS where neither run "
        "diverged: "
        + (
            "n/a"
            if s["max_guard_cost_where_none_diverged"] is None
            else f"{100 * s['max_guard_cost_where_none_diverged']:+.2f} %"
        )
        + f". Guard settings: `{cfg['guard']}`.",
        "",
        *closed_lines(record),
        *guard_lines(record),
        "",
    ]
    for extra in more or []:
        lines += subjects_section(extra)
    return "\n".join(lines)
