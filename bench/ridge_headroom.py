"""How much of each real person's motion a linear model of their own history predicts.

A reference point for the sim-to-real bench (docs/results-sim-to-real.md): ridge regression
of the 50 future positions, as a correction to constant velocity, on the last ``--history``
samples (every 5th) of velocity, force, position relative to the current one and the
nominal reference, fitted leave-one-trial-out inside each person, like the learned rows
of that bench. It is not a predictor the library ships; it says how far a model that
only sees one person's few trials gets on their held-out trial.

    python bench/ridge_headroom.py --json bench/results/ridge_headroom.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from phri_intent.data.episode import Episode
from phri_intent.data.io import load_episodes
from phri_intent.experiment.sim_to_real import person_folds
from shared_data import real_data_dir

#: Future steps (0.4 s at 8 ms) and the window the library's models see.
N = 50
WINDOW = 125


def features(ep: Episode, history: int, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """``(X, Y)``: history features and the future's correction to constant velocity (m)."""
    dt = float(np.median(np.diff(ep.t)))
    idx = np.arange(WINDOW, len(ep) - N, stride)
    past = idx[:, None] + np.arange(-history + 1, 1, 5)[None, :]
    x0 = ep.x[idx]
    rows = len(idx)
    x = np.concatenate(
        [
            ep.xd[past].reshape(rows, -1),
            ep.u_h[past].reshape(rows, -1) / 50.0,
            ((ep.x[past] - x0[:, None]) * 10.0).reshape(rows, -1),
            (ep.x_ref_r[idx] - x0) * 10.0,
            ((ep.x_ref_r[past] - ep.x_ref_r[idx][:, None]) * 10.0).reshape(rows, -1),
            np.ones((rows, 1)),
        ],
        axis=1,
    )
    steps = np.arange(1, N + 1)
    future = ep.x[idx[:, None] + steps[None, :]]
    cv = x0[:, None] + ep.xd[idx][:, None, :] * (steps * dt)[None, :, None]
    return x, (future - cv).reshape(rows, -1)


def e_rms_h50_mm(residual: np.ndarray) -> float:
    """Eq. 14 at H = 50 from (windows, N * dof) position errors (m)."""
    r = residual.reshape(len(residual), N, -1)
    return float(np.mean(np.sqrt(np.mean(np.sum(r**2, axis=-1), axis=1))) * 1000.0)


def run(real: list[Episode], history: int, ridge: float) -> list[dict[str, Any]]:
    """One record per held-out trial: constant velocity and ridge e_RMS at H50 (mm)."""
    out = []
    for train, test in person_folds(real):
        pairs = [features(ep, history, stride=4) for ep in train]
        x = np.vstack([p[0] for p in pairs])
        y = np.vstack([p[1] for p in pairs])
        w = np.linalg.solve(x.T @ x + ridge * len(x) * np.eye(x.shape[1]), x.T @ y)
        xt, yt = features(test, history, stride=1)
        out.append(
            {
                "person": test.meta.subject,
                "test": test.meta.episode_id,
                "constant_velocity_mm": e_rms_h50_mm(yt),
                "ridge_mm": e_rms_h50_mm(yt - xt @ w),
            }
        )
    return out


def main(argv: list[str] | None = None) -> int:
    """Fit and score every history length; print per person; optionally write JSON."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default=None, help="folder of real trials (default: shared data)")
    p.add_argument(
        "--history",
        type=int,
        nargs="+",
        default=[1, 25, 60, 125],
        help="history lengths (samples) to try",
    )
    p.add_argument("--ridge", type=float, default=1e-3, help="ridge weight per sample")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    data = real_data_dir(args.data)
    if not data.is_dir():
        raise SystemExit(f"real recordings not found at {data}: pass --data")
    real = load_episodes(data)
    record: dict[str, Any] = {"bench": "ridge_headroom", "command": " ".join(sys.argv), "runs": []}
    for h in args.history:
        trials = run(real, h, args.ridge)
        summary = {}
        for person in sorted({t["person"] for t in trials}):
            mine = [t for t in trials if t["person"] == person]
            cv = float(np.mean([t["constant_velocity_mm"] for t in mine]))
            rd = float(np.mean([t["ridge_mm"] for t in mine]))
            summary[person] = {"constant_velocity_mm": cv, "ridge_mm": rd, "gain": 1 - rd / cv}
            print(
                f"history {h:3d}: {person}: constant velocity {cv:.2f} mm, ridge {rd:.2f} mm "
                f"({1 - rd / cv:+.1%}); per trial "
                + " / ".join(f"{t['ridge_mm']:.2f}" for t in mine)
            )
        record["runs"].append({"history": h, "trials": trials, "summary": summary})
    if args.json:
        Path(args.json).write_text(json.dumps(record, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
