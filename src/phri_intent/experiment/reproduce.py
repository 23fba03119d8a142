"""`phri-intent reproduce`: the paper's whole procedure on the simulated operators.

Stages (each cached under ``OUT/stages/<stage>/`` with the run's config fingerprint, so an
interrupted run resumes and two runs' stages never mix):

1. ``iterations``: Algorithm 1, models M_0..M_K (Table I, Fig. 5, Fig. 6).
2. ``case_I``: transfer to the evaluation trajectory (Table II).
3. ``case_II``: transfer to five new subjects (Fig. 8a).
4. ``case_III``: transfer to the co-carried panel (Fig. 7, Fig. 8b).
5. ``controllers``: MG vs IMP vs CGT + M_TL, force RMS and t-tests (Fig. 9).
6. ``forecast_value``: what each forecast is worth to the person (issue 26).

The result is one JSON-able dict (``results.json``); the report is drawn from it alone.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import torch

from phri_intent.experiment.config import EVAL_TRAJECTORY, ExperimentConfig
from phri_intent.experiment.forecast_value_stage import run_forecast_value_stage
from phri_intent.experiment.iterate import StageCallback, _noop, run_iterations
from phri_intent.experiment.mpc_comparison import compare_mpc
from phri_intent.experiment.results import assemble_results, score_summary, transfer_dict
from phri_intent.experiment.stages import (
    begin_stage,
    finish_stage,
    prepare_out_dir,
    stage_dir,
    stage_done,
    write_json,
)
from phri_intent.experiment.traces import horizon_trace, save_trace
from phri_intent.experiment.transfer_cases import (
    absolute_model,
    compare_controllers,
    record_transfer_data,
    transfer,
)
from phri_intent.predict.checkpoint import save_checkpoint
from phri_intent.predict.load import load_lstm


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
    torch.set_num_threads(config.threads)
    prepare_out_dir(out, config, force=force)
    t_start = time.perf_counter()
    stage_results: dict[str, dict[str, Any]] = {}

    # 1. Iterations.
    done = stage_done(out, "iterations", config)
    if done is None:
        d = begin_stage(out, "iterations")
        records = run_iterations(config, on_stage=on_stage)
        iters = []
        for rec in records:
            save_checkpoint(d / f"{rec.model}.pt", rec.predictor)
            save_trace(d / f"trace_{rec.model}.npz", horizon_trace(rec.predictor, rec.test[0]))
            iters.append(
                {
                    "model": rec.model,
                    **score_summary(rec.scores),
                    "baselines": {k: score_summary(v) for k, v in rec.baselines.items()},
                    "train_wall_s": rec.train_wall_s,
                    "collect_robot_s": rec.collect_robot_s,
                    "history": rec.history,
                }
            )
        done = {"iterations": iters, "final_model": records[-1].model}
        done = finish_stage(out, "iterations", config, done)
    stage_results["iterations"] = done
    m_k = load_lstm(stage_dir(out, "iterations") / f"{done['final_model']}.pt")

    # 2-4. Transfer cases.
    cases: dict[str, list[tuple[str, str, tuple[str, ...], str | None]]] = {
        "case_I": [(EVAL_TRAJECTORY, config.base_subject, (EVAL_TRAJECTORY,), None)],
        "case_II": [(s, s, config.trajectories, None) for s in config.transfer_subjects],
        "case_III": [("panel", config.base_subject, config.trajectories, "panel")],
    }
    for ci, (case, runs) in enumerate(cases.items()):
        done = stage_done(out, case, config)
        if done is None:
            d = begin_stage(out, case)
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
                    save_trace(d / "trace_before.npz", horizon_trace(m_k, tl.test[0]))
                    save_trace(d / "trace_after.npz", horizon_trace(tl.predictor, tl.test[0]))
                recs.append(transfer_dict(tl))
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
                done["absolute_runs"] = [transfer_dict(tl)]
            done = finish_stage(out, case, config, done)
        stage_results[case] = done

    # 5. Controllers: the first Case II subject with their own fine-tuned model.
    done = stage_done(out, "controllers", config)
    if done is None:
        begin_stage(out, "controllers")
        subject = config.transfer_subjects[0]
        m_tl = load_lstm(stage_dir(out, "case_II") / f"TL_{subject}.pt")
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
        done = finish_stage(out, "controllers", config, done)
    stage_results["controllers"] = done

    # 6. Forecast value (issue 26): the controller stage's trials with each forecast.
    done = stage_done(out, "forecast_value", config)
    if done is None:
        begin_stage(out, "forecast_value")
        tl_path = stage_dir(out, "case_II") / f"TL_{config.transfer_subjects[0]}.pt"
        fv = run_forecast_value_stage(
            out, config, {"path-lstm": tl_path}, seed=config.seed * 100 + 90, on_stage=on_stage
        )
        done = finish_stage(out, "forecast_value", config, fv)
    stage_results["forecast_value"] = done

    results = assemble_results(stage_results, config)
    # Wall time of the whole computation, also when earlier runs did some of the stages.
    results["wall_s"] = float(sum(r.get("stage_wall_s", 0.0) for r in stage_results.values()))
    results["wall_s_this_call"] = time.perf_counter() - t_start
    write_json(out / "results.json", results)
    return results
