"""Does the online alpha earn its place? Fixed alphas against the policy, on faulty forecasts.

The MPC at fixed alphas and with the policy, on good and on deliberately biased forecasts
(phri_intent.experiment.protocols.alpha_robustness).

    python bench/alpha_robustness.py --json bench/results/alpha_robustness.json
    python bench/alpha_robustness.py --model runs/reproduce/stages/case_II/TL_cautious.pt
    # issue 26: the intention forecast and the policy re-tuned on it, the controller trials
    python bench/alpha_robustness.py --forecast intention --policy intention --trials 6 \
        --seed 90 --json bench/results/alpha_robustness_intention.json
"""

from __future__ import annotations

import argparse
import time

import torch

from phri_intent.control.arbitration import INTENTION_ARBITRATION
from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.paper.mpc_comparison import COMPARISON_ARBITRATION
from phri_intent.experiment.protocols.alpha_robustness import run_alpha_robustness
from phri_intent.predict.baselines import make_baseline
from phri_intent.predict.intention import IntentionBaseline
from phri_intent.predict.load import load_predictor
from phri_intent.records import write_record


def main(argv: list[str] | None = None) -> int:
    """Run the protocol, print a summary, write the JSON record."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default=None, help="checkpoint (default: --forecast)")
    p.add_argument(
        "--forecast",
        choices=("constant-velocity", "intention"),
        default="constant-velocity",
        help="the forecast without --model: constant velocity, or the intention's physical "
        "baseline (eq. 12 inverted, predict.intention)",
    )
    p.add_argument(
        "--policy",
        choices=("comparison", "intention"),
        default="comparison",
        help="comparison: the MPC comparison's confidence policy (alpha 0.6-0.95); intention: "
        "the one re-tuned on the intention forecast (alpha 0.8-0.99, issue 26)",
    )
    p.add_argument("--subject", default="cautious")
    p.add_argument("--trials", type=int, default=2, help="per trajectory")
    p.add_argument("--seed", type=int, default=11)
    p.add_argument("--biases-mm", default="0,20", help="forecast offsets (mm), comma-separated")
    p.add_argument("--alphas", default="0.6,0.8,0.95,0.99", help="fixed alphas, comma-separated")
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    layout = FeatureLayout()
    if a.model:
        pred = load_predictor(a.model)
    elif a.forecast == "intention":
        pred = IntentionBaseline(layout)
    else:
        pred = make_baseline("constant-velocity", layout)
    policy = INTENTION_ARBITRATION if a.policy == "intention" else COMPARISON_ARBITRATION
    t0 = time.perf_counter()
    rec = run_alpha_robustness(
        pred,
        subject=a.subject,
        trials=a.trials,
        seed=a.seed,
        biases_m=[float(v) / 1000 for v in a.biases_mm.split(",")],
        alphas=[float(v) for v in a.alphas.split(",")],
        arbitration=policy,
    )
    rec["wall_s"] = time.perf_counter() - t0
    for bias in rec["rows"]:
        s = rec["summary"][bias]
        means = ", ".join(f"{k} {v:.3f}" for k, v in s["f_rms_mean_n"].items())
        print(
            f"bias {bias} mm: f_RMS (N) {means}; best fixed {s['best_fixed']}, policy "
            f"{100 * s['policy_vs_best_fixed']:+.1f} %"
        )
    ok = rec["summary"]["policy_never_worse"]
    ok5 = rec["summary"]["policy_within_5pct"]
    print(f"policy never worse than the best fixed alpha (2 %): {ok}; within 5 %: {ok5}")
    regret = ", ".join(f"{k} {100 * v:+.1f} %" for k, v in rec["summary"]["worst_regret"].items())
    print(
        f"worst regret over the levels: {regret}; smallest: "
        f"{rec['summary']['smallest_worst_regret']}"
    )
    if a.json:
        write_record(a.json, rec)
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
