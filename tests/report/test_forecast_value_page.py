"""The forecast-value page, figure and claims, from a synthetic record."""

from __future__ import annotations

from typing import Any

from phri_intent.experiment.paper.forecast_value_claims import forecast_value_claims
from phri_intent.experiment.paper.forecast_value_stats import gap_closed, summarize
from phri_intent.report.forecast_value import fig_forecast_value, render_page


def _cell(ctrl: str, alpha: float, fc: str, guard: bool, f: list[float], div: int = 0) -> dict:
    return {
        "controller": ctrl,
        "alpha": alpha,
        "forecast": fc,
        "subject": "cautious",
        "guard": guard,
        "f_rms_n": f,
        "intent_rms_mm": [v * 1.4 for v in f],
        "divergent": div,
        "fallbacks": {"steps": 100, "fallback_steps": 10, "trips": 1} if guard else {},
    }


def _record() -> dict[str, Any]:
    cells = []
    for guard in (False, True):
        cells += [
            _cell("mpc", 0.99, "constant-velocity", guard, [1.9, 1.8, 2.0]),
            _cell("mpc", 0.99, "oracle", guard, [1.0, 1.1, 1.05]),
            _cell("mpc", 0.99, "intention", guard, [1.2, 1.3, 1.25]),
            _cell("mpc", 0.99, "path-lstm", guard, [1.5, 1.4, 1.45]),
            _cell(
                "mpc",
                0.99,
                "impedance",
                guard,
                [2.4, 2.5, 2.3] if guard else [21.0, 22.0, 20.0],
                0 if guard else 3,
            ),
        ]
    rec = {
        "config": {
            "subjects": ["cautious"],
            "trajectories": ["linear"],
            "trials_per_trajectory": 3,
            "seed": 90,
            "guard": {},
            "divergence_m": 0.1,
            "divergence_ratio": 3.0,
        },
        "cells": cells,
        "models": {"intention": "stages/x/intention.pt"},
        "provenance": {"commit": "abc", "date": "today", "command": "python bench/x.py"},
    }
    rec["summary"] = summarize(cells)
    return rec


def test_page_marks_divergence_and_cites_the_record() -> None:
    page = render_page(_record())
    assert "commit `abc`" in page
    assert "**21.00 / 29.40 (3/3 diverge)**" in page
    assert "Divergent trials: 3 without the guard, 0 with it" in page
    assert fig_forecast_value(_record(), "cautious").axes


def test_gap_and_claims() -> None:
    rec = _record()
    g = gap_closed(rec["cells"], "mpc", 0.99, "intention", ["cautious"], guard=True)
    assert g is not None and abs(g - (1.9 - 1.25) / (1.9 - 1.05)) < 1e-9
    claims = {c["id"]: c for c in forecast_value_claims(rec)}
    assert claims["forecast_guard_no_divergence"]["holds"]
    # The only cell missing is CGT 0.8 / MPC 0.95: the intention claim cannot hold.
    assert not claims["intention_forecast_closes_gap"]["holds"]
    assert "mpc 0.99: closes 76 %" in claims["intention_forecast_closes_gap"]["evidence"]


def test_the_page_tells_the_gap_the_guard_costs_and_who_diverges_with_cv() -> None:
    rec = _record()
    for c in rec["cells"]:
        if c["forecast"] == "path-lstm" and c["guard"]:
            c["f_rms_n"] = [1.6, 1.5, 1.55]  # the guard costs it 7 %
        if c["forecast"] == "constant-velocity" and not c["guard"]:
            c["divergent"] = 1  # a person no forecast keeps within the divergence distance
    for c in rec["cells"]:
        c["subject"] = "aside-1-0"
    rec["config"]["subjects"] = ["aside-1-0"]
    rec["summary"] = summarize(rec["cells"])
    closed = {r["forecast"]: r["closed"] for r in rec["summary"]["gap_closed"]}
    assert abs(closed["intention"] - (1.9 - 1.25) / (1.9 - 1.05)) < 1e-9
    assert "oracle" not in closed and "constant-velocity" not in closed
    assert rec["summary"]["divergent_with_cv"] == {"aside-1-0": 1}
    page = render_page(_record(), more=[rec])
    assert "intention: MPC 0.99 76 %" in page
    assert "MPC 0.99 path-lstm aside-1-0 +6.9 %" in page
    assert "even with constant velocity" in page and "aside-1-0 (1 trials)" in page
    assert "drawn at random from the box" in page


def test_the_gap_is_measured_from_constant_velocity_as_it_is() -> None:
    """Guarded, a constant-velocity forecast that runs away is handed the intention
    estimate: the gap is measured from its unguarded cell."""
    rec = _record()
    for c in rec["cells"]:
        if c["forecast"] == "constant-velocity" and c["guard"]:
            c["f_rms_n"] = [1.4, 1.4, 1.4]
    g = gap_closed(rec["cells"], "mpc", 0.99, "intention", ["cautious"], guard=True)
    assert g is not None and abs(g - (1.9 - 1.25) / (1.9 - 1.05)) < 1e-9
