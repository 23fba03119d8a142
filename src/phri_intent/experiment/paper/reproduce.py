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
Every stage records its time profile (wall and CPU time per part: simulation with the
model in the loop, training, evaluation, controller runs) and ``results.json`` gathers them
under ``profile``. With ``config.processes = 2`` Case I (which also trains the paper-form
M_K) and then the forecast value run in a second process beside Cases II and III and the
controllers; the stages' seeds do not depend on it, so neither do their results.
"""

from __future__ import annotations

import multiprocessing
import time
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import Any

import torch

from phri_intent.experiment.paper.config import EVAL_TRAJECTORY, ExperimentConfig
from phri_intent.experiment.paper.forecast_value_stage import run_forecast_value_stage
from phri_intent.experiment.paper.iterate import run_iterations
from phri_intent.experiment.paper.mpc_comparison import compare_mpc
from phri_intent.experiment.paper.progress import Hooks, PartTimer, StageCallback, _noop, hooks_from
from phri_intent.experiment.paper.results import (
    assemble_results,
    profile_summary,
    score_summary,
    transfer_dict,
)
from phri_intent.experiment.paper.stages import (
    begin_stage,
    finish_stage,
    prepare_out_dir,
    stage_dir,
    stage_done,
    write_json,
)
from phri_intent.experiment.paper.traces import horizon_trace, save_trace
from phri_intent.experiment.paper.transfer_cases import (
    absolute_model,
    compare_controllers,
    record_transfer_data,
    transfer,
)
from phri_intent.predict.checkpoint import save_checkpoint
from phri_intent.predict.load import load_lstm
from phri_intent.predict.window import LSTMPredictor

#: A transfer run: (label, subject, trajectories, object).
Run = tuple[str, str, tuple[str, ...], str | None]


def transfer_runs(config: ExperimentConfig) -> dict[str, list[Run]]:
    """The runs of each transfer case (Case I, II, III), in stage order."""
    return {
        "case_I": [(EVAL_TRAJECTORY, config.base_subject, (EVAL_TRAJECTORY,), None)],
        "case_II": [(s, s, config.trajectories, None) for s in config.transfer_subjects],
        "case_III": [("panel", config.base_subject, config.trajectories, "panel")],
    }


def run_reproduce(
    out: Path,
    config: ExperimentConfig,
    *,
    force: bool = False,
    on_stage: StageCallback = _noop,
    hooks: Hooks | None = None,
) -> dict[str, Any]:
    """Run (or resume) every stage into ``out`` and return ``results.json``'s dict.

    The report itself is written by :mod:`phri_intent.report` from this dict.

    Args:
        out: The run's folder.
        config: The experiment.
        force: Replace an earlier run in ``out``.
        on_stage: Progress lines (used when ``hooks`` is not given).
        hooks: Progress lines, bars and the time per part (its timer is replaced per stage).
    """
    h = hooks_from(on_stage, hooks)
    torch.set_num_threads(config.threads)
    prepare_out_dir(out, config, force=force)
    t_start = time.perf_counter()
    stage_results: dict[str, dict[str, Any]] = {}

    # 1. Iterations.
    done = stage_done(out, "iterations", config)
    if done is None:
        d = begin_stage(out, "iterations")
        h.timer = PartTimer()
        records = run_iterations(config, hooks=h)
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
        done = finish_stage(out, "iterations", config, done, parts=h.timer.to_dict())
    stage_results["iterations"] = done
    m_k_path = stage_dir(out, "iterations") / f"{done['final_model']}.pt"
    m_k = load_lstm(m_k_path)

    # 2-6. With a second process, Case I (which needs only M_K) runs there from the start,
    # and the forecast value (which needs Case II's model) follows it; this process runs
    # Cases II and III and the controllers meanwhile.
    cases = transfer_runs(config)
    pool: ProcessPoolExecutor | None = None
    aside: dict[str, Future[dict[str, Any]]] = {}
    if config.processes > 1:
        pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"))

    def start_aside(stage: str) -> bool:
        """Queue ``stage`` in the second process (if there is one and it is not cached)."""
        if pool is None or stage_done(out, stage, config) is not None:
            return False
        h.on_stage(stage, "runs in a second process")
        aside[stage] = pool.submit(_stage_in_process, out, config, m_k_path, stage)
        torch.set_num_threads(1)  # the two processes share the cores
        return True

    try:
        for stage in SECOND_PROCESS_STAGES:
            start_aside(stage)
        for case in cases:
            if case in aside:
                continue
            done = stage_done(out, case, config)
            if done is None:
                done = transfer_stage(out, config, m_k, case, h)
            stage_results[case] = done

        # 6. Forecast value (issue 26): the controller stage's trials with each forecast.
        if not start_aside("forecast_value"):
            done = stage_done(out, "forecast_value", config)
            if done is None:
                done = forecast_value_stage(out, config, h)
            stage_results["forecast_value"] = done

        # 5. Controllers: the first Case II subject with their own fine-tuned model.
        done = stage_done(out, "controllers", config)
        if done is None:
            done = controllers_stage(out, config, h)
        stage_results["controllers"] = done

        for stage, pending in aside.items():
            h.on_stage(stage, "waiting for the second process")
            bar = h.bar(f"{stage} (second process)", 1, "stage")
            try:
                stage_results[stage] = pending.result()
                bar.update(1)
            finally:
                bar.close()
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
        torch.set_num_threads(config.threads)
    # Stage order (Case I may have finished last); a stage added later keeps its place after.
    order = ["iterations", *cases, "controllers"]
    order += [s for s in stage_results if s not in order]
    stage_results = {s: stage_results[s] for s in order}

    results = assemble_results(stage_results, config)
    results["profile"] = profile_summary(stage_results)
    # Wall time of the whole computation, also when earlier runs did some of the stages
    # (the union of the stages' spans: stages run in parallel count once).
    results["wall_s"] = results["profile"]["wall_s"]
    results["wall_s_this_call"] = time.perf_counter() - t_start
    write_json(out / "results.json", results)
    return results


#: The stages the second process runs, queued as soon as M_K exists; the forecast value
#: follows them once Case II's model is written. Case I is the heaviest transfer stage (it
#: also trains the paper-form M_K): with the forecast value after it, about as much CPU
#: time as Cases II, III and the controllers in this process (issue 23's profile).
SECOND_PROCESS_STAGES: tuple[str, ...] = ("case_I",)


def _stage_in_process(out: Path, config: ExperimentConfig, m_k_path: Path, stage: str) -> dict:
    """A stage in the worker process (one torch thread; no progress shown)."""
    torch.set_num_threads(1)
    if stage == "forecast_value":
        return forecast_value_stage(out, config, Hooks())
    return transfer_stage(out, config, load_lstm(m_k_path), stage, Hooks())


def forecast_value_stage(out: Path, config: ExperimentConfig, hooks: Hooks) -> dict[str, Any]:
    """The forecast-value cells with Case II's first fine-tuned model; cached."""
    h = hooks
    begin_stage(out, "forecast_value")
    h.timer = PartTimer()
    tl_path = stage_dir(out, "case_II") / f"TL_{config.transfer_subjects[0]}.pt"
    with h.timer.time("controllers"):
        fv = run_forecast_value_stage(
            out,
            config,
            {"path-lstm": tl_path},
            seed=config.seed * 100 + 90,
            on_stage=h.on_stage,
        )
    return finish_stage(out, "forecast_value", config, fv, parts=h.timer.to_dict())


def transfer_stage(
    out: Path, config: ExperimentConfig, m_k: LSTMPredictor, case: str, hooks: Hooks
) -> dict[str, Any]:
    """Run one transfer case (``case_I``, ``case_II``, ``case_III``) and cache its result."""
    h = hooks
    runs = transfer_runs(config)[case]
    ci = list(transfer_runs(config)).index(case)
    d = begin_stage(out, case)
    h.timer = PartTimer()
    recs = []
    h.on_stage(case, f"recording D_TL with M_K in the loop ({len(runs)} run(s))")
    subjects = [subject for _, subject, _, _ in runs]
    _, _, trajs, obj = runs[0]
    data = record_transfer_data(
        m_k,
        config,
        subjects=subjects,
        trajectories=trajs,
        obj=obj,
        seed=config.seed * 100 + 50 + ci * 10,
        hooks=h,
    )
    for ri, (label, subject, _, _) in enumerate(runs):
        tl = transfer(m_k, data[subject], config, case=case, label=label, hooks=h)
        save_checkpoint(d / f"TL_{label}.pt", tl.predictor)
        if ri == 0:
            save_trace(d / "trace_before.npz", horizon_trace(m_k, tl.test[0]))
            save_trace(d / "trace_after.npz", horizon_trace(tl.predictor, tl.test[0]))
        recs.append(transfer_dict(tl))
    done: dict[str, Any] = {"runs": recs}
    if case == "case_I":
        # The paper's own form too: a model whose absolute output a new path shape
        # does surprise (the default residual model is not surprised by it).
        m_abs = absolute_model(m_k, config, seed=config.seed * 100 + 45, hooks=h)
        label, subject = runs[0][0], runs[0][1]
        tl = transfer(m_abs, data[subject], config, case=case, label=f"{label}-absolute", hooks=h)
        done["absolute_runs"] = [transfer_dict(tl)]
    return finish_stage(out, case, config, done, parts=h.timer.to_dict())


def controllers_stage(out: Path, config: ExperimentConfig, hooks: Hooks) -> dict[str, Any]:
    """MG, IMP, CGT+M_TL and the MPC rows on the first Case II subject; cached."""
    h = hooks
    begin_stage(out, "controllers")
    h.timer = PartTimer()
    subject = config.transfer_subjects[0]
    m_tl = load_lstm(stage_dir(out, "case_II") / f"TL_{subject}.pt")
    cmp = compare_controllers(m_tl, config, subject=subject, seed=config.seed * 100 + 90, hooks=h)
    # Issue 14: the MPC over the whole forecast, and with an online alpha.
    with h.part("controllers", "MPC rows", 3, "row") as tick:
        rows = [0]

        def mpc_stage(stage: str, message: str) -> None:
            h.on_stage(stage, message)
            if "trials/trajectory" in message:  # one line per MPC row, before it runs
                tick(rows[0])
                rows[0] += 1

        mpc = compare_mpc(
            m_tl,
            config,
            subject=subject,
            seed=config.seed * 100 + 90,
            runs=cmp.episodes,
            on_stage=mpc_stage,
        )
        tick(3)
    done = {
        "subject": subject,
        "f_rms_n": {**cmp.f_rms_n, **mpc["f_rms_n"]},
        "p_values": {**cmp.p_values, **mpc["p_values"]},
        "p_values_paired": {**cmp.p_values_paired, **mpc["p_values_paired"]},
        **{k: v for k, v in mpc.items() if k not in ("f_rms_n", "p_values", "p_values_paired")},
    }
    return finish_stage(out, "controllers", config, done, parts=h.timer.to_dict())


def record_report_time(out: Path, results: dict[str, Any], wall_s: float, cpu_s: float) -> None:
    """Add the report's own time to ``results`` and ``results.json`` (``profile.report``).

    The report is drawn from ``results``, so its time is only known after it is written.
    """
    prof = results.setdefault("profile", {})
    prof["report"] = {
        "wall_s": float(wall_s),
        "cpu_s": float(cpu_s),
        "cores": float(cpu_s / wall_s) if wall_s > 0 else 0.0,
    }
    write_json(out / "results.json", results)
