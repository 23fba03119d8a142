"""Write the report from ``results.json`` and the saved traces.

``report.md`` has its figures as PNG files beside it; ``report.html`` embeds them, so it
opens offline in a browser.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from phri_intent.report import figures
from phri_intent.report.tables import Table, all_tables


def load_trace(path: Path) -> dict[str, np.ndarray] | None:
    """A saved horizon trace, or None where the run saved none.

    The ``.npz`` of :func:`phri_intent.experiment.paper.traces.save_trace`: ``x``,
    ``x_ref_r``, ``x_ref_h`` (T, dof), ``steps`` (n,), ``pred`` (n, N, dof).
    """
    if not path.exists():
        return None
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def build_figures(results: dict[str, Any], out: Path) -> list[tuple[str, str, Figure]]:
    """All report figures as (file stem, caption, figure)."""
    figs: list[tuple[str, str, Figure]] = [
        (
            "fig5_iterations",
            "e_RMS per model iteration and horizon.",
            figures.fig5_iterations(results),
        ),
    ]
    stages = out / "stages"
    traces = {}
    for it in results["iterations"]:
        tr = load_trace(stages / "iterations" / f"trace_{it['model']}.npz")
        if tr is not None:
            traces[it["model"]] = tr
    if traces:
        figs.append(
            (
                "fig6_horizons",
                "Predicted 0.4 s horizons (black) over the executed path (red).",
                figures.fig_horizons(traces, "Fig. 6: predictions at each model iteration"),
            )
        )
    before = load_trace(stages / "case_III" / "trace_before.npz")
    after = load_trace(stages / "case_III" / "trace_after.npz")
    if before is not None and after is not None:
        figs.append(
            (
                "fig7_panel",
                "Case III (panel): horizons before and after transfer.",
                figures.fig_horizons(
                    {"M_K": before, "M_TL": after}, "Fig. 7: co-carried panel, before / after TL"
                ),
            )
        )
    figs.append(("fig8_transfer", "Transfer Cases II and III.", figures.fig8_transfer(results)))
    figs.append(("fig9_forces", "Force RMS per controller.", figures.fig9_forces(results)))
    ctrl = results["controllers"]
    if "mpc_tl" in ctrl["f_rms_n"] and "intent_rms_mm" in ctrl:
        figs.append(
            (
                "fig_controllers",
                "MG, IMP, CGT+TL and the MPC over the whole forecast (fixed and online alpha): "
                "force RMS and distance from the hidden intention, t-tests against CGT+TL.",
                figures.fig_controllers(results),
            )
        )
    if results.get("forecast_value", {}).get("summary"):
        from phri_intent.report.forecast_value import fig_forecast_value

        fv = results["forecast_value"]
        group = next(iter(fv["summary"]["tables"]))
        figs.append(
            (
                "fig_forecast_value",
                "What each forecast is worth to the person: mean f_RMS per forecast and fixed "
                "alpha, guard on (solid) and off (faint); the gap down to the intention oracle "
                "(dashed) is the headroom a forecast of the intention could take.",
                fig_forecast_value(fv, group),
            )
        )
    return figs


def _md_table(t: Table) -> str:
    lines = [f"### {t.title}", "", "| " + " | ".join(t.header) + " |", "|" + "---|" * len(t.header)]
    lines += ["| " + " | ".join(r) + " |" for r in t.rows]
    if t.note:
        lines += ["", t.note]
    return "\n".join(lines) + "\n"


def _html_table(t: Table) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in t.header)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(c.replace('**', ''))}</td>" for c in r) + "</tr>"
        for r in t.rows
    )
    note = f"<p class='note'>{html.escape(t.note)}</p>" if t.note else ""
    return f"<h3>{html.escape(t.title)}</h3><table><tr>{head}</tr>{body}</table>{note}"


#: Presets whose figures are too small to stand for the paper's (the report says so).
NOT_THE_PAPERS: tuple[str, ...] = ("smoke",)

#: The profile's parts in the order the report lists them.
_PARTS = ("simulate", "train", "evaluate", "controllers", "other")


def _intro(results: dict[str, Any]) -> str:
    cfg = results["config"]
    n_hold = sum(c["holds"] for c in results["claims"])
    text = (
        f"Preset `{cfg['name']}` (predictor `{cfg['preset']}`), seed {cfg['seed']}, "
        f"{cfg['episodes_per_trajectory']} repetitions per training trajectory per iteration, "
        "simulated operators. "
        f"{n_hold} of {len(results['claims'])} claims hold on these figures. "
        f"Run time {results.get('wall_s', float('nan')) / 60:.1f} min."
    )
    if cfg["name"] in NOT_THE_PAPERS:
        text += (
            f" **These figures are not the paper's**: the `{cfg['name']}` preset runs every "
            "stage on one repetition per trajectory and one training epoch, to show the "
            "pipeline working end to end; for the reproduction use `--preset quick` or "
            "`--preset paper`."
        )
    return text


def profile_table(results: dict[str, Any]) -> Table | None:
    """Where the run's time went: wall time per stage and part, and the cores it used.

    None for results from before the profile existed.
    """
    prof = results.get("profile")
    if not prof or not prof.get("stages"):
        return None

    def cell(v: dict[str, float] | None) -> str:
        return "" if not v else f"{v['wall_s']:.0f} s ({v.get('cores', 0.0):.1f})"

    rows = []
    for stage, st in prof["stages"].items():
        parts = st.get("parts", {})
        rows.append([stage, cell(st), *(cell(parts.get(p)) for p in _PARTS)])
    totals = prof.get("parts", {})
    rows.append(["all stages", cell(prof), *(cell(totals.get(p)) for p in _PARTS)])
    note = (
        "Wall time, and in brackets the cores used (process CPU time / wall time; a stage "
        "run in a second process beside others counts its own process). `simulate`: the "
        "closed loop with the model in it; `controllers`: the MG / IMP / CGT / MPC trials; "
        "`other`: checkpoints, traces. 'all stages' is the run's wall time (stages run in "
        "parallel count once) and the CPU time of every process; the report's own time "
        "is in results.json (`profile.report`)."
    )
    return Table(
        "Time profile per stage and part",
        ["stage", "total", *_PARTS],
        rows,
        note,
    )


def write_report(results: dict[str, Any], out: Path) -> tuple[Path, Path]:
    """Write ``report.md`` + PNGs and ``report.html`` into ``out``.

    Returns:
        The paths of report.md and report.html.
    """
    tables = all_tables(results)
    prof = profile_table(results)
    if prof is not None:
        tables = [*tables, prof]
    figs = build_figures(results, out)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    md = [
        "# phri-intent: reproduction of the paper on simulated operators",
        "",
        _intro(results),
        "",
    ]
    html_parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>phri-intent report</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em}"
        "table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #bbb;"
        "padding:3px 7px;font-size:13px}th{background:#eee}.note{color:#555;font-size:13px}"
        "img{max-width:100%}</style></head><body>",
        "<h1>phri-intent: reproduction of the paper on simulated operators</h1>",
        f"<p>{html.escape(_intro(results))}</p>",
    ]
    for t in tables:
        md.append(_md_table(t))
        html_parts.append(_html_table(t))
    md.append("## Figures\n")
    html_parts.append("<h2>Figures</h2>")
    for stem, caption, fig in figs:
        png = fig_dir / f"{stem}.png"
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=90)
        plt.close(fig)
        png.write_bytes(buf.getvalue())
        md.append(f"![{caption}](figures/{stem}.png)\n\n*{caption}*\n")
        b64 = base64.b64encode(buf.getvalue()).decode()
        html_parts.append(
            f"<figure><img src='data:image/png;base64,{b64}' alt='{html.escape(caption)}'>"
            f"<figcaption>{html.escape(caption)}</figcaption></figure>"
        )
    html_parts.append("</body></html>")
    md_path, html_path = out / "report.md", out / "report.html"
    for path, text in ((md_path, "\n".join(md)), (html_path, "\n".join(html_parts))):
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(text)
        tmp.replace(path)
    return md_path, html_path
