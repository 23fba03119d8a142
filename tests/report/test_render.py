"""Report tables, claims and rendering from a hand-made results dict (no training)."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("torch")

from phri_intent.experiment.paper.claims import check_claims  # noqa: E402
from phri_intent.experiment.paper.config import experiment_preset  # noqa: E402
from phri_intent.experiment.paper.results import assemble_results  # noqa: E402
from phri_intent.report.render import write_report  # noqa: E402

#: The test-only experiment preset (tests/experiment/tiny.toml).
TINY = Path(__file__).parents[1] / "experiment" / "tiny.toml"

H = ("5", "10", "20", "50")


def _scores(scale: float) -> dict[str, Any]:
    e = {h: scale * (1 + i) for i, h in enumerate(H)}
    return {
        "e_rms_mm": e,
        "e_rms_std_mm": {h: 0.1 for h in H},
        "e_max_mm": {h: 3 * v for h, v in e.items()},
        "n_trials": 2,
        "n_windows": 100,
    }


def _stages() -> dict[str, dict[str, Any]]:
    base = {b: _scores(2.0) for b in ("hold", "constant-velocity", "nominal")}
    iters = [
        {
            "model": f"M{k}",
            **_scores(s),
            "baselines": base,
            "train_wall_s": 100.0,
            "collect_robot_s": 600.0,
            "history": [],
        }
        for k, s in enumerate((1.5, 1.0, 0.95, 0.94))
    ]

    def run(label: str) -> dict[str, Any]:
        return {
            "label": label,
            "before": _scores(1.2),
            "after": _scores(0.9),
            "baselines": base,
            "collect_robot_s": 60.0,
            "train_wall_s": 10.0,
        }

    rng = np.random.default_rng(0)
    return {
        "iterations": {"iterations": iters, "final_model": "M3"},
        "case_I": {"runs": [run("eval")]},
        "case_II": {"runs": [run(f"s{i}") for i in range(1, 6)]},
        "case_III": {"runs": [run("panel")]},
        "controllers": {
            "subject": "s1",
            "f_rms_n": {
                "mg": list(6 + rng.normal(0, 0.3, 8)),
                "imp": list(6 + rng.normal(0, 0.3, 8)),
                "cgt_tl": list(4 + rng.normal(0, 0.3, 8)),
            },
            "p_values": {"cgt_tl_vs_mg": 1e-5, "cgt_tl_vs_imp": 1e-5, "mg_vs_imp": 0.6},
            "p_values_paired": {"cgt_tl_vs_mg": 1e-5, "cgt_tl_vs_imp": 1e-5, "mg_vs_imp": 0.5},
        },
    }


def test_claims_follow_the_figures() -> None:
    results = assemble_results(_stages(), experiment_preset(TINY))
    claims = {c["id"]: c for c in results["claims"]}
    assert claims["iterations_reduce_error"]["holds"]
    assert claims["error_grows_with_horizon"]["holds"]
    assert claims["transfer_case_II"]["holds"]
    assert claims["transfer_is_cheap"]["holds"]
    assert claims["cgt_needs_less_force"]["holds"]
    assert claims["mg_imp_no_difference"]["holds"]
    assert claims["beats_constant_velocity"]["holds"]
    # Break two of them: a claim that does not hold must be reported as not holding.
    bad = copy.deepcopy(results)
    bad["iterations"][1]["e_rms_mm"]["50"] = 10.0
    bad["controllers"]["p_values"]["mg_vs_imp"] = 0.001
    bad_claims = {c["id"]: c for c in check_claims(bad)}
    assert not bad_claims["iterations_reduce_error"]["holds"]
    assert not bad_claims["mg_imp_no_difference"]["holds"]
    assert "10.00" in bad_claims["iterations_reduce_error"]["evidence"]


def test_results_schema() -> None:
    r = assemble_results(_stages(), experiment_preset(TINY))
    assert [it["model"] for it in r["iterations"]] == ["M0", "M1", "M2", "M3"]
    assert set(r["iterations"][0]["e_rms_mm"]) == set(H)
    for case in ("case_I", "case_II", "case_III"):
        assert set(r["transfer"][case]["before"]) >= {"e_rms_mm", "e_max_mm"}
    assert set(r["controllers"]["f_rms_n"]) == {"mg", "imp", "cgt_tl"}
    assert set(r["controllers"]["p_values"]) == {"cgt_tl_vs_mg", "cgt_tl_vs_imp", "mg_vs_imp"}
    assert set(r["timing_s"]) == {
        "iteration_collect",
        "iteration_train",
        "transfer_collect",
        "transfer_train",
    }
    assert all(set(c) == {"id", "text", "holds", "evidence"} for c in r["claims"])


def test_report_written_with_embedded_figures(tmp_path: Path) -> None:
    r = assemble_results(_stages(), experiment_preset(TINY))
    r["wall_s"] = 1.0
    md, html = write_report(r, tmp_path)
    text = md.read_text()
    assert "Table I" in text and "Table II" in text and "Table III" in text
    assert "24.4" in text  # the paper's M0 e_MAX at H50 sits beside ours
    page = html.read_text()
    assert page.count("data:image/png;base64,") >= 3
    assert "src='figures/" not in page  # offline: nothing linked
    assert (tmp_path / "figures" / "fig9_forces.png").stat().st_size > 1000
