"""Does the online alpha earn its place? Fixed alphas against a policy, on faulty forecasts.

The MPC at fixed alphas and with a policy, on forecasts that are right and on forecasts
that are wrong.

In the simulator the person's hidden intention is the truth for both measures (the force
they must apply, the distance from where they want to be), so with a good forecast a higher
alpha (more weight on the person's objective, eq. 5) can only help, and a policy bounded by
``alpha_max`` can at best match alpha fixed at that bound. What an adaptive alpha is for is
the forecast that goes wrong: a model out of its domain, a miscalibrated sensor. This
protocol adds such a fault on purpose, a constant offset of every forecast point
(:class:`BiasedForecast`), and runs the same trials with alpha fixed at each value and with
the policy. The policy earns its place where it is at least as good as the best fixed alpha
on every fault level at once: no fixed alpha is.

With the intention forecast (issue 26) the best fixed alpha on a good forecast is 0.99,
so the fixed rows include it and the policy to compare is
:data:`phri_intent.control.arbitration.INTENTION_ARBITRATION` (``alpha_max`` 0.99); the
issue's target is the policy within 5 % of the best fixed alpha on every level
(``policy_within_5pct``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from phri_intent.control import ArbitrationConfig, MPCConfig
from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.paper.mpc_comparison import (
    COMPARISON_ARBITRATION,
    COMPARISON_MPC,
    intent_rms_mm,
    simulate_mpc,
)
from phri_intent.metrics import f_rms
from phri_intent.predict.base import Predictor


class BiasedForecast:
    """A predictor whose every forecast point is moved by a constant offset (a fault).

    Args:
        base: The predictor to corrupt.
        offset_m: (dof,) or scalar offset added to every point (m).
    """

    def __init__(self, base: Predictor, offset_m: float | Sequence[float]) -> None:
        self.base = base
        self.layout: FeatureLayout = base.layout
        off = np.broadcast_to(np.asarray(offset_m, dtype=np.float64), (base.layout.dof,))
        if not np.all(np.isfinite(off)):
            raise ValueError(f"offset_m must be finite, got {offset_m!r}")
        self.offset = off.copy()
        self.name = f"{base.name}+bias{np.abs(off).max() * 1000:g}mm"

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        """The base forecast, (B, N, dof) m, moved by the offset."""
        return np.asarray(self.base.predict(features, ref_future)) + self.offset


def _row(
    predictor: Predictor,
    subject: str,
    trajectories: Sequence[str],
    trials: int,
    seed: int,
    mpc: MPCConfig,
    arbitration: ArbitrationConfig | None,
) -> dict[str, Any]:
    eps, totals = simulate_mpc(
        predictor,
        subject=subject,
        trajectories=trajectories,
        trials=trials,
        seed=seed,
        arbitration=arbitration,
        mpc=mpc,
    )
    row: dict[str, Any] = {
        "f_rms_n": [float(f_rms(e.u_h, e.t)) for e in eps],
        "intent_rms_mm": [intent_rms_mm(e) for e in eps],
    }
    if "alpha" in totals:
        row["alpha"] = totals["alpha"]
        row["max_alpha_force_step_n"] = float(totals.get("max_alpha_force_step_n", 0.0))
    return row


def run_alpha_robustness(
    predictor: Predictor,
    *,
    subject: str = "cautious",
    trajectories: Sequence[str] = ("linear", "curved", "sine"),
    trials: int = 2,
    seed: int = 11,
    biases_m: Sequence[float] = (0.0, 0.02),
    alphas: Sequence[float] = (0.6, 0.8, 0.95, 0.99),
    arbitration: ArbitrationConfig = COMPARISON_ARBITRATION,
    mpc: MPCConfig = COMPARISON_MPC,
) -> dict[str, Any]:
    """Every fixed alpha and the policy, on every fault level, over the same trials.

    Args:
        predictor: The forecaster (e.g. the fine-tuned model, or a baseline).
        subject: Simulated subject.
        trajectories: Nominal trajectories, ``trials`` episodes each.
        trials: Episodes per trajectory.
        seed: Seed of the trials (the same for every row: they pair up).
        biases_m: Offsets added to every forecast point, on every axis (m); 0: the forecast
            as it is.
        alphas: The fixed alphas compared.
        arbitration: The policy.
        mpc: The MPC (its alpha is replaced by each fixed one; the policy starts from it).

    Returns:
        ``{"rows": {bias_mm: {"fixed 0.8": row, ..., "policy": row}}, "summary": ...}``,
        a row holding per-trial ``f_rms_n`` and ``intent_rms_mm`` (and the policy's ``alpha``
        summary and largest alpha-induced force step); the summary gives per fault level the
        best fixed alpha's mean force and the policy's, ``policy_never_worse`` (the policy's
        mean force within 2 % of the best fixed alpha's on every level; ``policy_within_5pct``
        the same within 5 %, issue 26's target), ``worst_regret``
        (per row, the largest excess force over the best fixed alpha across the levels) and
        ``smallest_worst_regret`` (the row to choose when the fault level is unknown).
    """
    if not biases_m or not alphas:
        raise ValueError("biases_m and alphas must not be empty")
    rows: dict[str, dict[str, Any]] = {}
    summary: dict[str, Any] = {}
    for b in biases_m:
        pred = predictor if b == 0 else BiasedForecast(predictor, b)
        level: dict[str, Any] = {}
        for a in alphas:
            level[f"fixed {a:g}"] = _row(
                pred, subject, trajectories, trials, seed, mpc.with_alpha(a), None
            )
        level["policy"] = _row(pred, subject, trajectories, trials, seed, mpc, arbitration)
        key = f"{b * 1000:g}"
        rows[key] = level
        means = {k: float(np.mean(v["f_rms_n"])) for k, v in level.items()}
        best = min((k for k in means if k != "policy"), key=means.__getitem__)
        summary[key] = {
            "f_rms_mean_n": means,
            "best_fixed": best,
            "policy_vs_best_fixed": means["policy"] / means[best] - 1.0,
        }
    levels = [v for v in summary.values() if isinstance(v, dict)]
    summary["policy_never_worse"] = all(v["policy_vs_best_fixed"] <= 0.02 for v in levels)
    summary["policy_within_5pct"] = all(v["policy_vs_best_fixed"] <= 0.05 for v in levels)
    # Regret: how much more force than the best fixed alpha of each fault level; the row
    # whose worst regret is smallest is the one to pick not knowing which level comes.
    names = list(levels[0]["f_rms_mean_n"])
    worst = {
        k: max(v["f_rms_mean_n"][k] / v["f_rms_mean_n"][v["best_fixed"]] - 1.0 for v in levels)
        for k in names
    }
    summary["worst_regret"] = worst
    summary["smallest_worst_regret"] = min(worst, key=worst.__getitem__)
    return {
        "subject": subject,
        "trajectories": list(trajectories),
        "trials_per_trajectory": trials,
        "seed": seed,
        "predictor": predictor.name,
        "policy": arbitration.policy,
        "rows": rows,
        "summary": summary,
    }
