"""The MPC rows of the controller comparison (issue 14): MPC and MPC with an online alpha.

They run beside MG, IMP and CGT+M_TL (``transfer_cases.compare_controllers``) with the same
fine-tuned predictor, subject, trajectories and seeds (so the trials pair up
with the CGT's), and add per trial the RMS distance from the simulated person's hidden
intention, per controller the largest step in the robot's force, and the MPC's counters.

Design choices of the MPC used here (cost weights are a design choice, paper III-A says so
of the CGT's): the paper's game weights and alpha = 0.8, horizon N = 50 (the forecast),
``terminal="dare"`` (see :data:`COMPARISON_MPC`), no constraints. The adaptive variant
adds the ``confidence`` policy of :class:`phri_intent.control.ArbitrationConfig` with its
defaults (alpha from 0.95 down to 0.6 as the smoothed error of the forecast's 20th point
grows from 3 to 30 mm, at most 2/s, at most 1 N of force step per period from a change of
alpha). Chosen on a constant-velocity forecast (not the fine-tuned model) among terminal
``stage``/``dare``, alpha 0.8/0.9 and the force/confidence policies.

The adaptive row is read beside ``mpc_tl_alpha_max``: the same MPC at the policy's upper
bound, fixed. A policy can only earn its place by beating that row too, not only the
nominal alpha; ``alpha`` in the record says how far alpha actually moved.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats

from phri_intent.control import ArbitrationConfig, CGTConfig, MPCConfig
from phri_intent.control.arbitration import INTENTION_ARBITRATION
from phri_intent.data.episode import Episode
from phri_intent.experiment.paper.config import ExperimentConfig
from phri_intent.experiment.paper.iterate import StageCallback, _noop
from phri_intent.metrics import f_rms
from phri_intent.predict.base import Predictor
from phri_intent.predict.intention import IntentionBaseline
from phri_intent.sim import SimConfig, simulate_many

#: The MPC of the comparison.
COMPARISON_MPC = MPCConfig(game=CGTConfig.paper(2), horizon=50, terminal="dare")
#: Its online alpha.
COMPARISON_ARBITRATION = ArbitrationConfig(policy="confidence")


def intent_rms_mm(ep: Episode) -> float:
    """RMS over time of the distance between the tip and the person's hidden intention (mm)."""
    if not np.all(np.isfinite(ep.x_ref_h)):
        raise ValueError(f"episode {ep.meta.episode_id!r} has no intention (x_ref_h is NaN)")
    return float(np.sqrt(np.mean(np.sum((ep.x - ep.x_ref_h) ** 2, axis=1))) * 1000.0)


def max_force_step_n(episodes: Sequence[Episode]) -> float:
    """Largest change of the robot's effort between two periods, over episodes (N, 2-norm)."""
    steps = [
        float(np.max(np.linalg.norm(np.diff(ep.u_r, axis=0), axis=1), initial=0.0))
        for ep in episodes
    ]
    return max(steps, default=0.0)


def run_mpc(
    predictor: Predictor,
    config: ExperimentConfig,
    *,
    subject: str,
    seed: int,
    arbitration: ArbitrationConfig | None,
    mpc: MPCConfig = COMPARISON_MPC,
) -> tuple[list[Episode], dict[str, Any]]:
    """Simulate the comparison's trials with the MPC (seeds as ``collect`` gives the CGT's).

    Returns:
        As :func:`simulate_mpc` over the experiment's trajectories and trial count.
    """
    return simulate_mpc(
        predictor,
        subject=subject,
        trajectories=config.trajectories,
        trials=config.controller_trials_per_trajectory,
        seed=seed,
        arbitration=arbitration,
        mpc=mpc,
    )


def simulate_mpc(
    predictor: Predictor,
    *,
    subject: str,
    trajectories: Sequence[str],
    trials: int,
    seed: int,
    arbitration: ArbitrationConfig | None,
    mpc: MPCConfig = COMPARISON_MPC,
) -> tuple[list[Episode], dict[str, Any]]:
    """``trials`` MPC episodes per trajectory, seeded as ``collect`` seeds the CGT's.

    Returns:
        The episodes (trajectory by trajectory) and the controller's counters summed over
        the vectorised loops (maxima kept), with ``alpha`` (:func:`alpha_summary`) when an
        online alpha ran.
    """
    configs = [
        SimConfig(
            trajectory=traj,
            subject=subject,
            controller="mpc",
            episodes=trials,
            seed=seed * 1000 + j * 10,  # collect's train seeds: the same trials as the CGT's
            controller_config=mpc,
            arbitration=arbitration,
        )
        for j, traj in enumerate(trajectories)
    ]
    log: list[dict[str, Any]] = []
    eps = simulate_many(configs, predictor, controller_log=log)
    totals: dict[str, Any] = {}
    alphas = [np.asarray(e["alpha"]).ravel() for e in log if e.get("alpha") is not None]
    if alphas:
        totals["alpha"] = alpha_summary(np.concatenate(alphas), arbitration)
    for entry in log:
        for k, v in entry["stats"].items():  # summed over loops, maxima kept
            totals[k] = (
                max(totals.get(k, 0), v)
                if k.startswith("max") or k.endswith("_s")
                else (totals.get(k, 0) + v)
            )
    return eps, totals


def alpha_summary(alpha: np.ndarray, arbitration: ArbitrationConfig | None) -> dict[str, float]:
    """How alpha moved over every simulated step: mean, percentiles, share at each bound."""
    a = np.asarray(alpha, dtype=np.float64)
    out = {
        "mean": float(a.mean()),
        "min": float(a.min()),
        "p5": float(np.percentile(a, 5)),
        "p95": float(np.percentile(a, 95)),
        "max": float(a.max()),
    }
    if arbitration is not None:
        out["share_at_max"] = float(np.mean(np.abs(a - arbitration.alpha_max) < 1e-9))
        out["share_at_min"] = float(np.mean(np.abs(a - arbitration.alpha_min) < 1e-9))
    return out


def _violations(episodes: Sequence[Episode], mpc: MPCConfig) -> int:
    """Steps whose robot force, speed or position breaks the MPC's configured limits."""
    count = 0
    for ep in episodes:
        bad = np.zeros(len(ep.t), dtype=bool)
        if mpc.force_limit is not None:
            bad |= np.any(np.abs(ep.u_r) > np.asarray(mpc.force_limit) + 1e-9, axis=1)
        if mpc.speed_limit is not None:
            bad |= np.any(np.abs(ep.xd) > np.asarray(mpc.speed_limit) + 1e-4, axis=1)
        if mpc.workspace_lo is not None and mpc.workspace_hi is not None:
            lo, hi = np.asarray(mpc.workspace_lo), np.asarray(mpc.workspace_hi)
            bad |= np.any((ep.x < lo - 1e-4) | (ep.x > hi + 1e-4), axis=1)
        count += int(bad.sum())
    return count


def compare_mpc(
    predictor_tl: Predictor,
    config: ExperimentConfig,
    *,
    subject: str,
    seed: int,
    runs: dict[str, list[Episode]],
    on_stage: StageCallback = _noop,
) -> dict[str, Any]:
    """The MPC rows of ``controllers`` in ``results.json``.

    Args:
        predictor_tl: The fine-tuned model the CGT ran with.
        config: Experiment configuration.
        subject: The comparison's subject.
        seed: The comparison's seed (the same as the CGT's).
        runs: The episodes of the other controllers (``mg``, ``imp``, ``cgt_tl``).
        on_stage: Progress callback.

    Returns:
        ``f_rms_n`` and ``intent_rms_mm`` (per-trial lists for ``mpc_tl``, ``mpc_tl_alpha``,
        and ``cgt_tl`` for the intention), ``p_values`` / ``p_values_paired`` (Welch and
        paired t-tests against ``cgt_tl``), ``max_force_step_n`` per controller,
        ``max_alpha_force_step_n`` and its bound, ``constraint_violations`` and the MPC's
        ``mpc_stats``.
    """
    all_runs = dict(runs)
    mpc_stats: dict[str, Any] = {}
    at_max = COMPARISON_MPC.with_alpha(COMPARISON_ARBITRATION.alpha_max)
    # The online alpha re-tuned on the intention forecast (issue 26): the intention's
    # physical baseline in the loop, alpha from 0.8 up to 0.99 where it agrees with the force.
    intention = IntentionBaseline(predictor_tl.layout)
    rows: tuple[tuple[str, Predictor, ArbitrationConfig | None, MPCConfig], ...] = (
        ("mpc_tl", predictor_tl, None, COMPARISON_MPC),
        ("mpc_tl_alpha", predictor_tl, COMPARISON_ARBITRATION, COMPARISON_MPC),
        ("mpc_tl_alpha_max", predictor_tl, None, at_max),
        ("mpc_intention_alpha", intention, INTENTION_ARBITRATION, COMPARISON_MPC),
    )
    for key, pred, arb, mpc in rows:
        on_stage(
            "controllers", f"{key}: {config.controller_trials_per_trajectory} trials/trajectory"
        )
        eps, st = run_mpc(pred, config, subject=subject, seed=seed, arbitration=arb, mpc=mpc)
        all_runs[key] = eps
        mpc_stats[key] = st
    keys = [k for k, _, _, _ in rows]
    f = {k: [float(f_rms(ep.u_h, ep.t)) for ep in all_runs[k]] for k in keys}
    intent = {k: [intent_rms_mm(ep) for ep in all_runs[k]] for k in ("cgt_tl", *keys)}
    f_cgt = [float(f_rms(ep.u_h, ep.t)) for ep in all_runs["cgt_tl"]]
    p: dict[str, float] = {}
    pp: dict[str, float] = {}
    p_int: dict[str, float] = {}  # Welch t-tests of the intention distance
    for k in keys:
        p[f"{k}_vs_cgt_tl"] = float(stats.ttest_ind(f[k], f_cgt, equal_var=False).pvalue)
        pp[f"{k}_vs_cgt_tl"] = float(stats.ttest_rel(f[k], f_cgt).pvalue)
        p_int[f"{k}_vs_cgt_tl"] = float(
            stats.ttest_ind(intent[k], intent["cgt_tl"], equal_var=False).pvalue
        )
    # Does the online alpha beat its own upper bound, fixed? (paired: the same trials)
    fa, fm = f["mpc_tl_alpha"], f["mpc_tl_alpha_max"]
    pp["mpc_tl_alpha_vs_mpc_tl_alpha_max"] = float(stats.ttest_rel(fa, fm).pvalue)
    p["mpc_tl_alpha_vs_mpc_tl_alpha_max"] = float(stats.ttest_ind(fa, fm, equal_var=False).pvalue)
    on_stage(
        "controllers",
        "f_RMS mean: " + ", ".join(f"{k} {np.mean(v):.2f} N" for k, v in f.items()),
    )
    return {
        "f_rms_n": f,
        "intent_rms_mm": intent,
        "p_values": p,
        "p_values_paired": pp,
        "p_values_intent": p_int,
        "max_force_step_n": {k: max_force_step_n(v) for k, v in all_runs.items()},
        "max_alpha_force_step_n": float(mpc_stats["mpc_tl_alpha"].get("max_alpha_force_step_n", 0)),
        "alpha_force_step_bound_n": COMPARISON_ARBITRATION.max_force_step_n,
        "constraint_violations": {k: _violations(all_runs[k], COMPARISON_MPC) for k in keys},
        "alpha": mpc_stats["mpc_tl_alpha"].get("alpha", {}),
        "alpha_intention": mpc_stats["mpc_intention_alpha"].get("alpha", {}),
        "mpc_stats": mpc_stats,
        "mpc_config": {
            "horizon": COMPARISON_MPC.horizon,
            "terminal": COMPARISON_MPC.terminal,
            "alpha": COMPARISON_MPC.alpha,
            "arbitration": COMPARISON_ARBITRATION.policy,
            "alpha_max": COMPARISON_ARBITRATION.alpha_max,
        },
    }
