"""Summaries of the forecast-value grid (:mod:`phri_intent.experiment.paper.forecast_value`).

Pure functions of its cells: paired t-tests against constant velocity and the rollout, the
share of the constant-velocity-to-oracle gap a forecast closes, and the guard's cost.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats

CV, ROLLOUT, ORACLE = "constant-velocity", "impedance", "oracle"


def _key(c: dict[str, Any]) -> tuple[str, float, str, bool]:
    return (c["controller"], float(c["alpha"]), c["subject"], bool(c["guard"]))


def find_cell(
    cells: Sequence[dict[str, Any]],
    controller: str,
    alpha: float,
    forecast: str,
    subject: str,
    guard: bool = False,
) -> dict[str, Any] | None:
    """The cell of that controller, alpha, forecast, subject and guard setting, or None."""
    for c in cells:
        if _key(c) == (controller, float(alpha), subject, guard) and c["forecast"] == forecast:
            return c
    return None


def paired_p(a: Sequence[float], b: Sequence[float]) -> float | None:
    """Two-sided paired t-test p-value; None where it is undefined (identical trials)."""
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    if len(d) < 2 or not np.any(d != 0):
        return None
    p = float(stats.ttest_rel(a, b).pvalue)
    return p if np.isfinite(p) else None


def paired_tests(cells: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per cell, paired t-tests of f_RMS against constant velocity and the rollout.

    Returns:
        One dict per cell with its keys (``controller``, ``alpha``, ``forecast``,
        ``subject``, ``guard``), ``mean_f_rms_n``, and per reference ``vs_<ref>``:
        ``{"diff_n": mean difference (this - ref), "p": p-value or None}`` (against the
        reference's cell of the same controller, alpha, subject and guard setting).
    """
    out = []
    for c in cells:
        row: dict[str, Any] = {
            k: c[k] for k in ("controller", "alpha", "forecast", "subject", "guard")
        }
        row["mean_f_rms_n"] = float(np.mean(c["f_rms_n"]))
        for ref in (CV, ROLLOUT):
            r = find_cell(cells, c["controller"], c["alpha"], ref, c["subject"], c["guard"])
            if r is None or ref == c["forecast"]:
                continue
            row[f"vs_{ref}"] = {
                "diff_n": float(np.mean(c["f_rms_n"]) - np.mean(r["f_rms_n"])),
                "p": paired_p(c["f_rms_n"], r["f_rms_n"]),
            }
        out.append(row)
    return out


def mean_f(
    cells: Sequence[dict[str, Any]],
    controller: str,
    alpha: float,
    forecast: str,
    subjects: Sequence[str],
    guard: bool = False,
) -> float | None:
    """Mean f_RMS (N) over the subjects' mean per subject; None if a cell is missing."""
    vals = []
    for s in subjects:
        c = find_cell(cells, controller, alpha, forecast, s, guard)
        if c is None:
            return None
        vals.append(float(np.mean(c["f_rms_n"])))
    return float(np.mean(vals))


def gap_closed(
    cells: Sequence[dict[str, Any]],
    controller: str,
    alpha: float,
    forecast: str,
    subjects: Sequence[str],
    guard: bool = False,
) -> float | None:
    """Share of the constant-velocity -> oracle gap in mean f_RMS a forecast closes.

    1: as good as the oracle; 0: as constant velocity; None where a cell is missing or the
    oracle is no better than constant velocity. Constant velocity is its unguarded cell
    where the record has one: guarded, a constant-velocity forecast that runs away is
    replaced by the guard's fallback (the intention estimate), so it is no longer constant
    velocity.
    """
    f = mean_f(cells, controller, alpha, forecast, subjects, guard)
    f_cv = mean_f(cells, controller, alpha, CV, subjects, False)
    if f_cv is None:
        f_cv = mean_f(cells, controller, alpha, CV, subjects, guard)
    f_or = mean_f(cells, controller, alpha, ORACLE, subjects, guard)
    if f is None or f_cv is None or f_or is None or f_cv - f_or <= 0:
        return None
    return (f_cv - f) / (f_cv - f_or)


def guard_cost(cells: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per cell run both ways: the guard's change of mean f_RMS, and whether either diverged.

    Returns:
        Dicts with the cell's keys (guard dropped), ``f_off_n``, ``f_on_n``, ``cost``
        (f_on / f_off - 1), ``diverged_off``, ``diverged_on`` (counts) and ``fallback_share``
        (the guarded loop's share of episode-steps on the fallback).
    """
    out = []
    for c in cells:
        if c["guard"]:
            continue
        g = find_cell(cells, c["controller"], c["alpha"], c["forecast"], c["subject"], True)
        if g is None:
            continue
        fb = g.get("fallbacks", {})
        f_off, f_on = float(np.mean(c["f_rms_n"])), float(np.mean(g["f_rms_n"]))
        out.append(
            {
                **{k: c[k] for k in ("controller", "alpha", "forecast", "subject")},
                "f_off_n": f_off,
                "f_on_n": f_on,
                "cost": f_on / f_off - 1.0,
                "diverged_off": c["divergent"],
                "diverged_on": g["divergent"],
                "fallback_share": float(fb.get("fallback_steps", 0)) / max(fb.get("steps", 1), 1),
                "trips": int(fb.get("trips", 0)),
            }
        )
    return out


def summarize(cells: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The record's summary, a pure function of its cells.

    It holds the t-tests, the gap each forecast closes (guard on, mean over the subjects),
    the guard's costs and the worst where none diverged, and per subject the most trials
    constant velocity itself counts as divergent in a cell (a person whose intention runs
    more than ``divergence_m`` ahead of any tip, not a loop that runs away).
    """
    costs = guard_cost(cells)
    calm = [c["cost"] for c in costs if c["diverged_off"] == 0 and c["diverged_on"] == 0]
    subjects = sorted({c["subject"] for c in cells})
    closed = []
    for controller, alpha, forecast in sorted(
        {(c["controller"], float(c["alpha"]), c["forecast"]) for c in cells if c["guard"]}
    ):
        if forecast in (CV, ORACLE):
            continue
        g = gap_closed(cells, controller, alpha, forecast, subjects, True)
        closed.append({"controller": controller, "alpha": alpha, "forecast": forecast, "closed": g})
    return {
        "tables": tables(cells),
        "tests": paired_tests(cells),
        "gap_closed": closed,
        "divergent_with_cv": {
            s: max(
                (c["divergent"] for c in cells if c["forecast"] == CV and c["subject"] == s),
                default=0,
            )
            for s in subjects
        },
        "guard_cost": costs,
        "max_guard_cost_where_none_diverged": max(calm) if calm else None,
        "divergent_with_guard": int(sum(c["divergent"] for c in cells if c["guard"])),
        "divergent_without_guard": int(sum(c["divergent"] for c in cells if not c["guard"])),
    }


def table(
    cells: Sequence[dict[str, Any]], subjects: Sequence[str], guard: bool
) -> list[dict[str, Any]]:
    """One row per (controller, alpha, forecast): means over ``subjects`` (per-subject means).

    Returns:
        Rows with ``controller``, ``alpha``, ``forecast``, ``guard``, ``f_rms_n`` and
        ``intent_rms_mm`` (means), ``divergent`` and ``trials`` (sums), ``gap_closed``
        (:func:`gap_closed`), and with one subject the paired p-values ``p_vs_cv`` /
        ``p_vs_rollout`` (None where undefined or absent).
    """
    rows: list[dict[str, Any]] = []
    seen: set[tuple[str, float, str]] = set()
    for c in cells:
        k = (c["controller"], float(c["alpha"]), c["forecast"])
        if c["guard"] != guard or k in seen:
            continue
        found = [find_cell(cells, *k, s, guard) for s in subjects]
        if any(f is None for f in found):
            continue
        seen.add(k)
        got = [f for f in found if f is not None]
        row: dict[str, Any] = {
            "controller": k[0],
            "alpha": k[1],
            "forecast": k[2],
            "guard": guard,
            "f_rms_n": float(np.mean([np.mean(f["f_rms_n"]) for f in got])),
            "intent_rms_mm": float(np.mean([np.mean(f["intent_rms_mm"]) for f in got])),
            "divergent": int(sum(f["divergent"] for f in got)),
            "trials": int(sum(len(f["f_rms_n"]) for f in got)),
            "gap_closed": gap_closed(cells, k[0], k[1], k[2], subjects, guard),
        }
        if len(got) == 1:
            for ref, name in ((CV, "p_vs_cv"), (ROLLOUT, "p_vs_rollout")):
                r = find_cell(cells, k[0], k[1], ref, subjects[0], guard)
                ok = r is not None and ref != k[2]
                row[name] = paired_p(got[0]["f_rms_n"], r["f_rms_n"]) if ok and r else None
        rows.append(row)
    return rows


def tables(cells: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """:func:`table` per subject and over all subjects (``"mean"``), guard off and on."""
    subjects = list(dict.fromkeys(c["subject"] for c in cells))
    groups: dict[str, list[str]] = {s: [s] for s in subjects}
    if len(subjects) > 1:
        groups["mean"] = subjects
    return {
        name: {"off": table(cells, subs, False), "on": table(cells, subs, True)}
        for name, subs in groups.items()
    }
