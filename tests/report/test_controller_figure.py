"""The issue-14 controller comparison in the report: figure, table column and claims."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("torch")

from test_render import _stages  # noqa: E402  (the hand-made results of test_render.py)

from phri_intent.experiment.paper.claims import check_claims  # noqa: E402
from phri_intent.experiment.paper.config import experiment_preset  # noqa: E402
from phri_intent.experiment.paper.results import assemble_results  # noqa: E402
from phri_intent.report.render import build_figures, write_report  # noqa: E402

TINY = Path(__file__).parents[1] / "experiment" / "tiny.toml"


def _with_mpc(f_mpc: float, f_alpha: float, d_mpc: float, p_mpc: float) -> dict[str, Any]:
    stages = _stages()
    c = stages["controllers"]
    rng = np.random.default_rng(1)
    c["f_rms_n"]["mpc_tl"] = list(f_mpc + rng.normal(0, 0.1, 8))
    c["f_rms_n"]["mpc_tl_alpha"] = list(f_alpha + rng.normal(0, 0.1, 8))
    c["intent_rms_mm"] = {
        "cgt_tl": list(6 + rng.normal(0, 0.2, 8)),
        "mpc_tl": list(d_mpc + rng.normal(0, 0.2, 8)),
        "mpc_tl_alpha": list(d_mpc - 0.5 + rng.normal(0, 0.2, 8)),
    }
    c["p_values"].update({"mpc_tl_vs_cgt_tl": p_mpc, "mpc_tl_alpha_vs_cgt_tl": 1e-4})
    c["p_values_paired"].update({"mpc_tl_vs_cgt_tl": p_mpc, "mpc_tl_alpha_vs_cgt_tl": 1e-4})
    c["p_values_intent"] = {"mpc_tl_vs_cgt_tl": 0.03, "mpc_tl_alpha_vs_cgt_tl": 1e-3}
    c["max_alpha_force_step_n"] = 0.05
    c["alpha_force_step_bound_n"] = 1.0
    return assemble_results(stages, experiment_preset(TINY))


def test_mpc_claims_follow_the_measured_figures() -> None:
    # cgt_tl is about 4 N: 3.2 N is a 20 % drop, 3.7 N only 7.5 %.
    good = {c["id"]: c for c in _with_mpc(3.2, 3.0, 5.0, 1e-3)["claims"]}
    assert good["mpc_lowers_force"]["holds"]
    assert good["adaptive_alpha_helps"]["holds"]
    small = {c["id"]: c for c in _with_mpc(3.7, 3.0, 5.0, 1e-3)["claims"]}
    assert not small["mpc_lowers_force"]["holds"]
    assert "MPC+TL 3.7" in small["mpc_lowers_force"]["evidence"]
    farther = {c["id"]: c for c in _with_mpc(3.2, 3.0, 6.5, 1e-3)["claims"]}
    assert not farther["mpc_lowers_force"]["holds"]  # the intention distance grew
    weak = {c["id"]: c for c in _with_mpc(3.2, 3.0, 5.0, 0.2)["claims"]}
    assert not weak["mpc_lowers_force"]["holds"]  # not significant
    r = _with_mpc(3.2, 3.0, 5.0, 1e-3)
    r["controllers"]["max_alpha_force_step_n"] = 1.5  # over its bound
    assert not {c["id"]: c for c in check_claims(r)}["adaptive_alpha_helps"]["holds"]


def test_old_results_without_mpc_render_without_the_figure(tmp_path: Path) -> None:
    r = assemble_results(_stages(), experiment_preset(TINY))
    ids = {c["id"] for c in r["claims"]}
    assert "mpc_lowers_force" not in ids and "adaptive_alpha_helps" not in ids
    assert "fig_controllers" not in [s for s, _, _ in build_figures(r, tmp_path)]
    r["wall_s"] = 1.0
    md, _ = write_report(r, tmp_path)
    assert "intention RMS distance" not in md.read_text()


def test_controller_figure_and_table_column_from_results(tmp_path: Path) -> None:
    r = _with_mpc(3.2, 3.0, 5.0, 1e-3)
    r["wall_s"] = 1.0
    md, _ = write_report(r, tmp_path)
    text = md.read_text()
    assert "figures/fig_controllers.png" in text
    assert (tmp_path / "figures" / "fig_controllers.png").stat().st_size > 1000
    assert "| MPC + M_TL, online alpha | 8 |" in text and "intention RMS distance" in text
