"""The ``results.json`` dict of a reproduce run, assembled from its stages' results.

The schema is the reproduce issue's; the report (:mod:`phri_intent.report`) is drawn from
this dict alone.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from phri_intent.experiment.paper.claims import check_claims
from phri_intent.experiment.paper.config import ExperimentConfig
from phri_intent.experiment.paper.paper_figures import (
    PAPER_TABLE_I_EMAX,
    PAPER_TABLE_II,
    PAPER_TABLE_III_MIN,
)
from phri_intent.experiment.paper.stages import union_wall_s
from phri_intent.experiment.paper.transfer_cases import TransferRecord


def _pick(d: dict[str, Any], key: str) -> dict[str, float]:
    return {h: float(v[key]) for h, v in d["horizons"].items()}


def score_summary(scores: dict[str, Any]) -> dict[str, Any]:
    """The report's view of ``evaluate(...).to_json_dict()``: per-horizon means, counts."""
    out: dict[str, Any] = {
        "e_rms_mm": _pick(scores, "e_rms_mm"),
        "e_rms_std_mm": _pick(scores, "e_rms_std_mm"),
        "e_max_mm": _pick(scores, "e_max_mm"),
        "n_trials": scores["n_trials"],
        "n_windows": scores["n_windows"],
    }
    for extra in ("e_max_std_mm", "intent_e_rms_mm"):
        if all(extra in v for v in scores["horizons"].values()):
            out[extra] = _pick(scores, extra)
    return out


def transfer_dict(rec: TransferRecord) -> dict[str, Any]:
    """A stage result's record of one transfer (before / after / baselines, costs)."""
    return {
        "label": rec.label,
        "before": score_summary(rec.before),
        "after": score_summary(rec.after),
        "baselines": {k: score_summary(v) for k, v in rec.baselines.items()},
        "collect_robot_s": rec.collect_robot_s,
        "train_wall_s": rec.train_wall_s,
        "best_epoch": rec.best_epoch,
        "epochs": rec.epochs,
    }


def _case(stage: dict[str, Any]) -> dict[str, Any]:
    runs = stage["runs"]
    if len(runs) == 1:
        r = runs[0]
        return {
            "label": r["label"],
            "before": r["before"],
            "after": r["after"],
            "baselines": r["baselines"],
            "best_epoch": r.get("best_epoch", -1),
            "epochs": r.get("epochs", 0),
        }

    # Several subjects: per-subject entries plus the mean over subjects.
    def mean_of(key: str, metric: str) -> dict[str, float]:
        return {h: float(np.mean([r[key][metric][h] for r in runs])) for h in runs[0][key][metric]}

    return {
        "label": "subjects",
        "before": {
            "e_rms_mm": mean_of("before", "e_rms_mm"),
            "e_max_mm": mean_of("before", "e_max_mm"),
        },
        "after": {
            "e_rms_mm": mean_of("after", "e_rms_mm"),
            "e_max_mm": mean_of("after", "e_max_mm"),
        },
        "subjects": {
            r["label"]: {
                "before": r["before"],
                "after": r["after"],
                "baselines": r["baselines"],
                "best_epoch": r.get("best_epoch", -1),
                "epochs": r.get("epochs", 0),
            }
            for r in runs
        },
    }


def assemble_results(stages: dict[str, dict[str, Any]], config: ExperimentConfig) -> dict[str, Any]:
    """Build the ``results.json`` dict (schema of the reproduce issue) and check the claims."""
    iterations = stages["iterations"]["iterations"]
    transfer_runs = [r for c in ("case_I", "case_II", "case_III") for r in stages[c]["runs"]]
    timing = {
        "iteration_collect": float(np.mean([it["collect_robot_s"] for it in iterations])),
        "iteration_train": float(np.mean([it["train_wall_s"] for it in iterations])),
        "transfer_collect": float(np.mean([r["collect_robot_s"] for r in transfer_runs])),
        "transfer_train": float(np.mean([r["train_wall_s"] for r in transfer_runs])),
    }
    ctrl = stages["controllers"]
    results: dict[str, Any] = {
        "config": config.to_dict(),
        "iterations": iterations,
        "transfer": {c: _case(stages[c]) for c in ("case_I", "case_II", "case_III")},
        "controllers": {
            "subject": ctrl["subject"],
            "f_rms_n": ctrl["f_rms_n"],
            "p_values": ctrl["p_values"],
            "p_values_paired": ctrl["p_values_paired"],
            **{
                k: ctrl[k]
                for k in (
                    "intent_rms_mm",
                    "p_values_intent",
                    "max_force_step_n",
                    "max_alpha_force_step_n",
                    "alpha_force_step_bound_n",
                    "constraint_violations",
                    "mpc_stats",
                    "mpc_config",
                    "alpha",
                )
                if k in ctrl
            },
        },
        "timing_s": timing,
        "paper": {
            "table_I_e_max_mm": PAPER_TABLE_I_EMAX,
            "table_II": PAPER_TABLE_II,
            "table_III_min": PAPER_TABLE_III_MIN,
        },
    }
    if "forecast_value" in stages:
        fv = stages["forecast_value"]
        results["forecast_value"] = {k: fv[k] for k in ("cells", "models", "summary")}
    if stages["case_I"].get("absolute_runs"):
        results["transfer"]["case_I_absolute"] = _case({"runs": stages["case_I"]["absolute_runs"]})
    results["claims"] = check_claims(results)
    return results


def profile_summary(stages: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """``results.json``'s ``profile``: where the run's time went, per stage and per part.

    Returns:
        ``wall_s`` (the union of the stages' spans: stages run in parallel count once),
        ``cpu_s`` (summed over stages and processes), ``stages`` (per stage: ``wall_s``,
        ``cpu_s``, ``cores`` = CPU / wall, and its ``parts``) and ``parts`` (per part, summed
        over stages: ``simulate`` with the model in the loop, ``train``, ``evaluate``,
        ``controllers``; ``other`` is a stage's time outside its parts: checkpoints,
        traces, forecasts drawn for the report). Stages of a run from before the profile
        existed count with their wall time only.
    """
    per_stage: dict[str, Any] = {}
    totals: dict[str, dict[str, float]] = {}
    spans = []
    for name, st in stages.items():
        wall = float(st.get("stage_wall_s", 0.0))
        cpu = float(st.get("stage_cpu_s", 0.0))
        parts = {p: dict(v) for p, v in st.get("parts", {}).items()}
        inside_w = sum(v["wall_s"] for v in parts.values())
        inside_c = sum(v["cpu_s"] for v in parts.values())
        if parts and wall > inside_w:
            other_c = max(cpu - inside_c, 0.0)
            other_w = wall - inside_w
            parts["other"] = {"wall_s": other_w, "cpu_s": other_c, "cores": other_c / other_w}
        per_stage[name] = {
            "wall_s": wall,
            "cpu_s": cpu,
            "cores": cpu / wall if wall > 0 else 0.0,
            "parts": parts,
        }
        for p, v in parts.items():
            t = totals.setdefault(p, {"wall_s": 0.0, "cpu_s": 0.0})
            t["wall_s"] += v["wall_s"]
            t["cpu_s"] += v["cpu_s"]
        spans.append(st.get("stage_span") or [0.0, wall])
    for t in totals.values():
        t["cores"] = t["cpu_s"] / t["wall_s"] if t["wall_s"] > 0 else 0.0
    legacy = any("stage_span" not in st for st in stages.values())
    wall_s = float(sum(v["wall_s"] for v in per_stage.values())) if legacy else union_wall_s(spans)
    cpu_s = float(sum(v["cpu_s"] for v in per_stage.values()))
    return {
        "wall_s": wall_s,
        "cpu_s": cpu_s,
        "cores": cpu_s / wall_s if wall_s > 0 else 0.0,
        "stages": per_stage,
        "parts": totals,
    }
