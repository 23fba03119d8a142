"""`phri-intent reproduce`: the paper's whole procedure on the simulated operators.

Stages (each cached under ``OUT/stages/<stage>/`` with the run's config fingerprint, so an
interrupted run resumes and two runs' stages never mix):

1. ``iterations``: Algorithm 1, models M_0..M_K (Table I, Fig. 5, Fig. 6).
2. ``case_I``: transfer to the evaluation trajectory (Table II).
3. ``case_II``: transfer to five new subjects (Fig. 8a).
4. ``case_III``: transfer to the co-carried panel (Fig. 7, Fig. 8b).
5. ``controllers``: MG vs IMP vs CGT + M_TL, force RMS and t-tests (Fig. 9).

The result is one JSON-able dict (``results.json``); the report is drawn from it alone.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from phri_intent.data.episode import Episode
from phri_intent.data.windows import make_windows
from phri_intent.experiment.config import EVAL_TRAJECTORY, HORIZONS, ExperimentConfig
from phri_intent.experiment.iterate import StageCallback, _noop, run_iterations
from phri_intent.experiment.mpc_comparison import compare_mpc
from phri_intent.experiment.transfer_cases import (
    TransferRecord,
    absolute_model,
    compare_controllers,
    record_transfer_data,
    transfer,
)
from phri_intent.predict.base import Predictor
from phri_intent.predict.checkpoint import load_predictor, save_checkpoint
from phri_intent.predict.model import LSTMPredictor

STAGES: tuple[str, ...] = ("iterations", "case_I", "case_II", "case_III", "controllers")
RESULT_FILES: tuple[str, ...] = ("results.json", "report.md", "report.html")

#: The paper's own figures, printed beside ours.
PAPER_TABLE_I_EMAX = {
    "M0": {"5": 11.1, "10": 12.0, "20": 14.3, "50": 24.4},
    "M1": {"5": 4.7, "10": 5.0, "20": 5.9, "50": 13.7},
    "M2": {"5": 4.1, "10": 4.2, "20": 4.9, "50": 13.5},
    "M3": {"5": 3.0, "10": 3.2, "20": 3.9, "50": 10.6},
}
PAPER_TABLE_II = {
    "before": {
        "e_rms_mm": {"5": 1.13, "10": 1.15, "20": 1.15, "50": 2.71},
        "e_max_mm": {"5": 9.60, "10": 9.65, "20": 9.96, "50": 19.4},
    },
    "after": {
        "e_rms_mm": {"5": 0.89, "10": 0.95, "20": 1.03, "50": 1.68},
        "e_max_mm": {"5": 3.15, "10": 3.36, "20": 3.62, "50": 12.6},
    },
}
PAPER_TABLE_III_MIN = {
    "iteration_collect": 60.0,
    "iteration_train": 45.0,
    "transfer_collect": 5.0,
    "transfer_train": 4.0,
}


class ReproduceError(RuntimeError):
    """The output folder cannot be used for this run."""


def prepare_out_dir(out: Path, config: ExperimentConfig, *, force: bool) -> None:
    """Make ``out`` ready: refuse an earlier run's report unless ``force``.

    A folder holding stages of the *same* configuration is resumed; one of another
    configuration (or a report of unknown origin) is refused, or wiped with ``force``.
    """
    run_file = out / "run.json"
    if out.exists() and any(out.iterdir()):
        same = False
        if run_file.exists():
            try:
                same = json.loads(run_file.read_text())["fingerprint"] == config.fingerprint()
            except (OSError, ValueError, KeyError):
                same = False
        if not same and not force:
            raise ReproduceError(
                f"{out} already holds an earlier run (another configuration or an unknown "
                "report); pass --force to replace it, or choose another --out"
            )
        if not same and force:
            shutil.rmtree(out)
        elif same and force:
            for f in RESULT_FILES:
                (out / f).unlink(missing_ok=True)
            shutil.rmtree(out / "stages", ignore_errors=True)
    out.mkdir(parents=True, exist_ok=True)
    _write_json(run_file, {"fingerprint": config.fingerprint(), "config": config.to_dict()})


def _write_json(path: Path, obj: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=False))
    tmp.replace(path)


def _stage_dir(out: Path, stage: str) -> Path:
    return out / "stages" / stage


def _stage_done(out: Path, stage: str, config: ExperimentConfig) -> dict[str, Any] | None:
    f = _stage_dir(out, stage) / "result.json"
    if not f.exists():
        return None
    d = json.loads(f.read_text())
    return d if d.get("fingerprint") == config.fingerprint() else None


def _finish_stage(
    out: Path, stage: str, config: ExperimentConfig, result: dict[str, Any]
) -> dict[str, Any]:
    """Write a stage's result (with its fingerprint and wall time) and return it."""
    d = _stage_dir(out, stage)
    d.mkdir(parents=True, exist_ok=True)
    wall = time.perf_counter() - _STAGE_T0.pop(stage, time.perf_counter())
    done = {"fingerprint": config.fingerprint(), "stage_wall_s": wall, **result}
    _write_json(d / "result.json", done)
    return done


_STAGE_T0: dict[str, float] = {}


def _begin_stage(out: Path, stage: str) -> Path:
    _STAGE_T0[stage] = time.perf_counter()
    d = _stage_dir(out, stage)
    if d.exists():
        shutil.rmtree(d)  # a half-finished stage is redone from scratch
    d.mkdir(parents=True)
    return d


def horizon_trace(
    predictor: Predictor, episode: Episode, *, every: int = 10
) -> dict[str, np.ndarray]:
    """Predicted horizons drawn along an executed path (Fig. 6-7).

    Returns:
        ``x`` (T, dof) executed path, ``x_ref_r`` (T, dof), ``x_ref_h`` (T, dof),
        ``steps`` (n,), ``pred`` (n, N, dof).
    """
    w = make_windows([episode], predictor.layout, stride=every)
    pred = predictor.predict(w.features, w.ref_future)
    return {
        "x": episode.x,
        "x_ref_r": episode.x_ref_r,
        "x_ref_h": episode.x_ref_h,
        "steps": w.step,
        "pred": pred,
    }


def _save_trace(path: Path, trace: dict[str, np.ndarray]) -> None:
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez_compressed(tmp, **trace)  # type: ignore[arg-type]
    tmp.replace(path)


def _load_lstm(path: Path) -> LSTMPredictor:
    p = load_predictor(path)
    if not isinstance(p, LSTMPredictor):
        raise ReproduceError(f"{path}: expected a window LSTM+FC checkpoint, got {p.name!r}")
    return p


def _pick(d: dict[str, Any], key: str) -> dict[str, float]:
    return {h: float(v[key]) for h, v in d["horizons"].items()}


def _summary(scores: dict[str, Any]) -> dict[str, Any]:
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


def _transfer_dict(rec: TransferRecord) -> dict[str, Any]:
    return {
        "label": rec.label,
        "before": _summary(rec.before),
        "after": _summary(rec.after),
        "baselines": {k: _summary(v) for k, v in rec.baselines.items()},
        "collect_robot_s": rec.collect_robot_s,
        "train_wall_s": rec.train_wall_s,
        "best_epoch": rec.best_epoch,
        "epochs": rec.epochs,
    }


def run_reproduce(
    out: Path,
    config: ExperimentConfig,
    *,
    force: bool = False,
    on_stage: StageCallback = _noop,
) -> dict[str, Any]:
    """Run (or resume) every stage into ``out`` and return ``results.json``'s dict.

    The report itself is written by :mod:`phri_intent.report` from this dict.
    """
    import torch

    torch.set_num_threads(config.threads)
    prepare_out_dir(out, config, force=force)
    t_start = time.perf_counter()
    stage_results: dict[str, dict[str, Any]] = {}

    # 1. Iterations.
    done = _stage_done(out, "iterations", config)
    if done is None:
        d = _begin_stage(out, "iterations")
        records = run_iterations(config, on_stage=on_stage)
        iters = []
        for rec in records:
            save_checkpoint(d / f"{rec.model}.pt", rec.predictor)
            _save_trace(d / f"trace_{rec.model}.npz", horizon_trace(rec.predictor, rec.test[0]))
            iters.append(
                {
                    "model": rec.model,
                    **_summary(rec.scores),
                    "baselines": {k: _summary(v) for k, v in rec.baselines.items()},
                    "train_wall_s": rec.train_wall_s,
                    "collect_robot_s": rec.collect_robot_s,
                    "history": rec.history,
                }
            )
        done = {"iterations": iters, "final_model": records[-1].model}
        done = _finish_stage(out, "iterations", config, done)
    stage_results["iterations"] = done
    m_k = _load_lstm(_stage_dir(out, "iterations") / f"{done['final_model']}.pt")

    # 2-4. Transfer cases.
    cases: dict[str, list[tuple[str, str, tuple[str, ...], str | None]]] = {
        "case_I": [(EVAL_TRAJECTORY, config.base_subject, (EVAL_TRAJECTORY,), None)],
        "case_II": [(s, s, config.trajectories, None) for s in config.transfer_subjects],
        "case_III": [("panel", config.base_subject, config.trajectories, "panel")],
    }
    for ci, (case, runs) in enumerate(cases.items()):
        done = _stage_done(out, case, config)
        if done is None:
            d = _begin_stage(out, case)
            recs = []
            on_stage(case, f"recording D_TL with M_K in the loop ({len(runs)} run(s))")
            subjects = [subject for _, subject, _, _ in runs]
            _, _, trajs, obj = runs[0]
            data = record_transfer_data(
                m_k,
                config,
                subjects=subjects,
                trajectories=trajs,
                obj=obj,
                seed=config.seed * 100 + 50 + ci * 10,
            )
            for ri, (label, subject, _, _) in enumerate(runs):
                tl = transfer(m_k, data[subject], config, case=case, label=label, on_stage=on_stage)
                save_checkpoint(d / f"TL_{label}.pt", tl.predictor)
                if ri == 0:
                    _save_trace(d / "trace_before.npz", horizon_trace(m_k, tl.test[0]))
                    _save_trace(d / "trace_after.npz", horizon_trace(tl.predictor, tl.test[0]))
                recs.append(_transfer_dict(tl))
            done = {"runs": recs}
            if case == "case_I":
                # The paper's own form too: a model whose absolute output a new path shape
                # does surprise (the default residual model is not surprised by it).
                m_abs = absolute_model(m_k, config, seed=config.seed * 100 + 45, on_stage=on_stage)
                label, subject = runs[0][0], runs[0][1]
                tl = transfer(
                    m_abs,
                    data[subject],
                    config,
                    case=case,
                    label=f"{label}-absolute",
                    on_stage=on_stage,
                )
                done["absolute_runs"] = [_transfer_dict(tl)]
            done = _finish_stage(out, case, config, done)
        stage_results[case] = done

    # 5. Controllers: the first Case II subject with their own fine-tuned model.
    done = _stage_done(out, "controllers", config)
    if done is None:
        _begin_stage(out, "controllers")
        subject = config.transfer_subjects[0]
        m_tl = _load_lstm(_stage_dir(out, "case_II") / f"TL_{subject}.pt")
        cmp = compare_controllers(
            m_tl, config, subject=subject, seed=config.seed * 100 + 90, on_stage=on_stage
        )
        # Issue 14: the MPC over the whole forecast, and with an online alpha.
        mpc = compare_mpc(
            m_tl,
            config,
            subject=subject,
            seed=config.seed * 100 + 90,
            runs=cmp.episodes,
            on_stage=on_stage,
        )
        done = {
            "subject": subject,
            "f_rms_n": {**cmp.f_rms_n, **mpc["f_rms_n"]},
            "p_values": {**cmp.p_values, **mpc["p_values"]},
            "p_values_paired": {**cmp.p_values_paired, **mpc["p_values_paired"]},
            **{k: v for k, v in mpc.items() if k not in ("f_rms_n", "p_values", "p_values_paired")},
        }
        done = _finish_stage(out, "controllers", config, done)
    stage_results["controllers"] = done

    results = assemble_results(stage_results, config)
    # Wall time of the whole computation, also when earlier runs did some of the stages.
    results["wall_s"] = float(sum(r.get("stage_wall_s", 0.0) for r in stage_results.values()))
    results["wall_s_this_call"] = time.perf_counter() - t_start
    _write_json(out / "results.json", results)
    return results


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
    if stages["case_I"].get("absolute_runs"):
        results["transfer"]["case_I_absolute"] = _case({"runs": stages["case_I"]["absolute_runs"]})
    results["claims"] = check_claims(results)
    return results


def _fmt(d: dict[str, float]) -> str:
    return ", ".join(f"H{h} {v:.2f}" for h, v in d.items())


def _kept_epoch_note(case: dict[str, Any]) -> str:
    """Which fine-tuning epoch M_TL kept, where the record has it (epoch 0 is M_K)."""
    runs = list(case["subjects"].values()) if "subjects" in case else [case]
    if any(r.get("best_epoch", -1) < 0 for r in runs):
        return ""  # a stage cached before the epoch was recorded
    stuck = sum(r["best_epoch"] == 0 for r in runs)
    if len(runs) == 1:
        r = runs[0]
        if r["best_epoch"] == 0:
            return (
                f"; no fine-tuning epoch (of {r['epochs']}) beat M_K on D_TL's validation "
                "episodes, so M_TL kept M_K's weights (epoch 0)"
            )
        return f"; M_TL is fine-tuning epoch {r['best_epoch']} of {r['epochs']}"
    return (
        f"; {stuck} of {len(runs)} fine-tuned models kept M_K's weights (no epoch beat it on "
        "validation)"
        if stuck
        else ""
    )


def check_claims(results: dict[str, Any]) -> list[dict[str, Any]]:
    """Check each of the paper's claims on the measured figures (never tuned away)."""
    its = results["iterations"]
    claims: list[dict[str, Any]] = []

    def add(cid: str, text: str, holds: bool, evidence: str) -> None:
        claims.append({"id": cid, "text": text, "holds": bool(holds), "evidence": evidence})

    e50 = [it["e_rms_mm"]["50"] for it in its]
    if len(e50) >= 2:
        drop = e50[0] - e50[1]
        later = [abs(e50[i + 1] - e50[i]) for i in range(1, len(e50) - 1)]
        levels = all(d < max(drop, 0.0) for d in later) if later else True
        add(
            "iterations_reduce_error",
            "The error falls from M_0 to M_1 and then levels off.",
            drop > 0 and levels,
            "e_RMS H50 per model (mm): "
            + ", ".join(f"{it['model']} {v:.2f}" for it, v in zip(its, e50, strict=True))
            + (f"; later changes {', '.join(f'{d:.2f}' for d in later)}" if later else "")
            + " (criterion: every later change is smaller than the M0 -> M1 drop)",
        )
        emax = [it["e_max_mm"]["50"] for it in its]
        add(
            "iterations_reduce_emax",
            "e_MAX falls with the iterations (M_K below M_0).",
            emax[-1] < emax[0],
            "e_MAX H50 per model (mm): "
            + ", ".join(f"{it['model']} {v:.2f}" for it, v in zip(its, emax, strict=True)),
        )
    grows = all(
        all(
            it["e_rms_mm"][str(a)] < it["e_rms_mm"][str(b)]
            for a, b in zip(HORIZONS[:-1], HORIZONS[1:], strict=True)
        )
        for it in its
    )
    add(
        "error_grows_with_horizon",
        "The error grows with the prediction horizon.",
        grows,
        "; ".join(f"{it['model']}: {_fmt(it['e_rms_mm'])}" for it in its),
    )
    for case, text in (
        ("case_I", "Transfer lowers the error on a trajectory not used in training (Case I)."),
        ("case_II", "Transfer lowers the error for new subjects (Case II, mean over subjects)."),
        ("case_III", "Transfer lowers the error with the co-carried panel (Case III)."),
    ):
        c = results["transfer"][case]
        b, a = c["before"]["e_rms_mm"]["50"], c["after"]["e_rms_mm"]["50"]
        ev = f"e_RMS H50 before {b:.2f} mm, after {a:.2f} mm"
        if "subjects" in c:
            better = sum(
                s["after"]["e_rms_mm"]["50"] < s["before"]["e_rms_mm"]["50"]
                for s in c["subjects"].values()
            )
            ev += f"; lower for {better} of {len(c['subjects'])} subjects"
        ev += _kept_epoch_note(c)
        add(f"transfer_{case}", text, a < b, ev)
        if case == "case_I" and "case_I_absolute" in results["transfer"]:
            ca = results["transfer"]["case_I_absolute"]
            b2, a2 = ca["before"]["e_rms_mm"]["50"], ca["after"]["e_rms_mm"]["50"]
            add(
                "transfer_case_I_absolute",
                "Transfer lowers the error on a trajectory not used in training (Case I, the "
                "paper's absolute-output model).",
                a2 < b2,
                f"e_RMS H50 before {b2:.2f} mm, after {a2:.2f} mm" + _kept_epoch_note(ca),
            )
        if case == "case_I":
            bm, am = c["before"]["e_max_mm"]["50"], c["after"]["e_max_mm"]["50"]
            add(
                "transfer_case_I_emax",
                "Transfer lowers the maximum error on the new trajectory (Case I, e_MAX).",
                am < bm,
                f"e_MAX H50 before {bm:.2f} mm, after {am:.2f} mm" + _kept_epoch_note(c),
            )
    t = results["timing_s"]
    it_total = t["iteration_collect"] + t["iteration_train"]
    tl_total = t["transfer_collect"] + t["transfer_train"]
    ratio = tl_total / it_total if it_total > 0 else float("inf")
    add(
        "transfer_is_cheap",
        "Transfer costs a fraction of an iteration's time (collection + training; the paper: "
        "about 10 min against 105 min).",
        ratio < 0.5,
        f"transfer {tl_total:.0f} s vs iteration {it_total:.0f} s (ratio {ratio:.2f}; "
        f"collection in robot time, training in wall time)",
    )
    ctrl = results["controllers"]
    f = {k: float(np.mean(v)) for k, v in ctrl["f_rms_n"].items()}
    p = ctrl["p_values"]
    add(
        "cgt_needs_less_force",
        "CGT with the fine-tuned model needs less human force than MG and IMP (p < 0.05).",
        f["cgt_tl"] < f["mg"]
        and f["cgt_tl"] < f["imp"]
        and p["cgt_tl_vs_mg"] < 0.05
        and p["cgt_tl_vs_imp"] < 0.05,
        f"mean f_RMS: MG {f['mg']:.2f} N, IMP {f['imp']:.2f} N, CGT+TL {f['cgt_tl']:.2f} N; "
        f"p(CGT vs MG) = {p['cgt_tl_vs_mg']:.3g}, p(CGT vs IMP) = {p['cgt_tl_vs_imp']:.3g}",
    )
    add(
        "mg_imp_no_difference",
        "MG and IMP do not differ in force RMS (p >= 0.05).",
        p["mg_vs_imp"] >= 0.05,
        f"p(MG vs IMP) = {p['mg_vs_imp']:.3g}",
    )
    intent = ctrl.get("intent_rms_mm", {})
    if "mpc_tl" in f and "mpc_tl" in intent and "cgt_tl" in intent:
        # Issue 14: the MPC over the whole forecast against CGT+TL (the 20th point).
        d_i = {k: float(np.mean(v)) for k, v in intent.items()}
        drop = 1.0 - f["mpc_tl"] / f["cgt_tl"]
        pm = p["mpc_tl_vs_cgt_tl"]
        add(
            "mpc_lowers_force",
            "(Issue 14) The cooperative MPC over the whole forecast lowers the force RMS by at "
            "least 15 % against CGT+TL (p < 0.05), and the distance from the person's "
            "intention does not grow.",
            drop >= 0.15 and pm < 0.05 and d_i["mpc_tl"] <= d_i["cgt_tl"],
            f"mean f_RMS: CGT+TL {f['cgt_tl']:.2f} N, MPC+TL {f['mpc_tl']:.2f} N "
            f"({-100 * drop:+.1f} %, p = {pm:.3g}); intention RMS distance: CGT+TL "
            f"{d_i['cgt_tl']:.2f} mm, MPC+TL {d_i['mpc_tl']:.2f} mm",
        )
        if "mpc_tl_alpha" in f and "mpc_tl_alpha" in d_i:
            step = ctrl.get("max_alpha_force_step_n", float("nan"))
            bound = ctrl.get("alpha_force_step_bound_n", float("nan"))
            fa, da = f["mpc_tl_alpha"], d_i["mpc_tl_alpha"]
            add(
                "adaptive_alpha_helps",
                "(Issue 14) The online alpha lowers the force RMS or the distance from the "
                "intention further than the MPC at fixed alpha, and no change of alpha steps "
                "the robot's force above its bound.",
                (fa < f["mpc_tl"] or da < d_i["mpc_tl"]) and bool(step <= bound),
                f"mean f_RMS: MPC+TL {f['mpc_tl']:.2f} N, with online alpha {fa:.2f} N "
                f"(p vs CGT+TL = {p.get('mpc_tl_alpha_vs_cgt_tl', float('nan')):.3g}); "
                f"intention RMS distance {d_i['mpc_tl']:.2f} -> {da:.2f} mm; largest force "
                f"step from alpha {step:.3g} N (bound {bound:.3g} N)",
            )
    last = its[-1]
    cv = last["baselines"]["constant-velocity"]["e_rms_mm"]
    add(
        "beats_constant_velocity",
        "(Beyond the paper) The final model beats constant velocity at H20 and H50 on its "
        "closed-loop test set.",
        last["e_rms_mm"]["20"] < cv["20"] and last["e_rms_mm"]["50"] < cv["50"],
        f"{last['model']}: {_fmt(last['e_rms_mm'])}; constant velocity: {_fmt(cv)}",
    )
    imp = last["baselines"].get("impedance")
    if imp is not None:
        rollout = imp["e_rms_mm"]
        add(
            "beats_impedance_rollout",
            "(Beyond the paper) The final model beats the robot's own impedance model rolled "
            "forward (no learned parameter) at every horizon on its closed-loop test set.",
            all(last["e_rms_mm"][h] < rollout[h] for h in rollout),
            f"{last['model']}: {_fmt(last['e_rms_mm'])}; impedance rollout: {_fmt(rollout)}",
        )
    return claims


def load_trace(path: Path) -> dict[str, np.ndarray]:
    """Read a saved horizon trace (see :func:`horizon_trace`)."""
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


TraceLoader = Callable[[Path], dict[str, np.ndarray]]
