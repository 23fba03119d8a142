"""What each forecast is worth to the person: the closed-loop forecast-value grid (issue 26).

CGT and MPC at fixed alphas with every forecast (no forecast, constant velocity, the
impedance rollout, the authors' held target x + K F, learned checkpoints, the intention
oracle), guard off and on, on the same trials (phri_intent.experiment.paper.forecast_value).

    python bench/forecast_value.py --path-lstm RUN/stages/case_II/TL_cautious.pt \
        --json bench/results/forecast_value.json
    python bench/forecast_value.py --subjects base,cautious,firm,gentle,hasty,laggard \
        --trials 2 --json bench/results/forecast_value_subjects.json
    python bench/forecast_value.py --subjects none --aside 6 --aside-seed 1 --trials 2 \
        --intention intention.pt --json bench/results/forecast_value_aside.json
    python bench/forecast_value.py --render bench/results/forecast_value.json \
        --render bench/results/forecast_value_subjects.json \
        --render bench/results/forecast_value_aside.json \
        --page docs/forecast-value.md      # the docs page from the committed record alone
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from phri_intent.experiment.paper.forecast_value import (
    ALPHAS,
    BASELINE_FORECASTS,
    ForecastValueConfig,
    make_forecast,
    run_forecast_value,
)
from phri_intent.experiment.paper.forecast_value_stats import summarize
from phri_intent.operator.population import draw_people
from phri_intent.predict.base import Predictor
from phri_intent.records import write_record
from phri_intent.report.forecast_value import render_page


def main(argv: list[str] | None = None) -> int:
    """Run the grid, print one line per cell, write the JSON record."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--subjects",
        default="cautious",
        help="comma-separated (default cautious; none: --aside only)",
    )
    p.add_argument(
        "--aside",
        type=int,
        default=0,
        help="add this many people drawn from the built-in subjects' box (default 0)",
    )
    p.add_argument("--aside-seed", type=int, default=1, help="seed of the drawn people (default 1)")
    p.add_argument("--trials", type=int, default=6, help="per trajectory and subject (default 6)")
    p.add_argument("--seed", type=int, default=90, help="reproduce's controller seed (default 90)")
    p.add_argument("--alphas", default=",".join(f"{a:g}" for a in ALPHAS))
    p.add_argument("--controllers", default="cgt,mpc")
    p.add_argument("--forecasts", default=",".join(BASELINE_FORECASTS), help="baselines to run")
    p.add_argument("--path-lstm", default=None, help="checkpoint of the fine-tuned path model")
    p.add_argument("--intention", default=None, help="checkpoint of the intention model")
    p.add_argument("--json", default=None, help="record to write")
    p.add_argument(
        "--render",
        action="append",
        default=None,
        help="render --page from this record (repeat: further records add their subject "
        "means); run nothing",
    )
    p.add_argument("--page", default=None, help="markdown page to write (docs/forecast-value.md)")
    a = p.parse_args(argv)
    if a.render:
        if not a.page:
            p.error("--render needs --page")
        records = [json.loads(Path(r).read_text()) for r in a.render]
        for r in records:  # derived from the record's own cells, so older records gain it
            r["summary"] = summarize(r["cells"])
        first, *more = records
        Path(a.page).write_text(render_page(first, more=more))
        print(f"wrote {a.page}")
        return 0
    torch.set_num_threads(1)
    learned: dict[str, Predictor] = {}
    models: dict[str, str] = {}
    for name, path in (("path-lstm", a.path_lstm), ("intention", a.intention)):
        if path:
            pred = make_forecast(path)
            assert pred is not None
            learned[name] = pred
            models[name] = path
    subjects = [] if a.subjects == "none" else a.subjects.split(",")
    if a.aside:
        subjects += [person.name for person in draw_people(a.aside, a.aside_seed)]
    if not subjects:
        p.error("no subjects: give --subjects or --aside")
    cfg = ForecastValueConfig(
        subjects=tuple(subjects),
        trials=a.trials,
        seed=a.seed,
        alphas=tuple(float(v) for v in a.alphas.split(",")),
        controllers=tuple(a.controllers.split(",")),
    )
    t0 = time.perf_counter()

    def show(c: dict) -> None:
        print(
            f"[{time.perf_counter() - t0:6.0f} s] {c['controller']} {c['alpha']:g} "
            f"{c['forecast']:<18} {c['subject']:<9} guard {'on ' if c['guard'] else 'off'} "
            f"f_RMS {np.mean(c['f_rms_n']):6.2f} N  intent {np.mean(c['intent_rms_mm']):6.2f} mm"
            f"  divergent {c['divergent']}",
            flush=True,
        )

    rec = run_forecast_value(cfg, learned, forecasts=tuple(a.forecasts.split(",")), on_cell=show)
    rec["models"] = models
    rec["summary"] = summarize(rec["cells"])
    rec["wall_s"] = time.perf_counter() - t0
    s = rec["summary"]
    print(
        f"divergent trials: {s['divergent_without_guard']} without the guard, "
        f"{s['divergent_with_guard']} with it; worst guard cost where none diverged: "
        f"{s['max_guard_cost_where_none_diverged']}"
    )
    if a.json:
        written = write_record(a.json, rec, ["python", "bench/forecast_value.py", *sys.argv[1:]])
        print(f"wrote {a.json}")
        if a.page:
            Path(a.page).write_text(render_page(written))
            print(f"wrote {a.page}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
