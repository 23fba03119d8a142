"""The reproduce report's time profile table and the smoke preset's warning."""

from __future__ import annotations

from phri_intent.report.render import _intro, profile_table


def _results(name: str) -> dict:
    part = {"wall_s": 30.0, "cpu_s": 45.0, "cores": 1.5}
    return {
        "config": {"name": name, "preset": "quick", "seed": 0, "episodes_per_trajectory": 1},
        "claims": [{"holds": True}],
        "wall_s": 60.0,
        "profile": {
            "wall_s": 60.0,
            "cpu_s": 90.0,
            "cores": 1.5,
            "stages": {
                "iterations": {
                    "wall_s": 60.0,
                    "cpu_s": 90.0,
                    "cores": 1.5,
                    "parts": {"train": part, "simulate": part},
                }
            },
            "parts": {"train": part, "simulate": part},
        },
    }


def test_profile_table_rows_and_cells() -> None:
    t = profile_table(_results("quick"))
    assert t is not None
    assert t.header[:3] == ["stage", "total", "simulate"]
    assert [r[0] for r in t.rows] == ["iterations", "all stages"]
    assert t.rows[0][1] == "60 s (1.5)" and t.rows[0][2] == "30 s (1.5)"
    assert t.rows[0][t.header.index("controllers")] == ""
    assert profile_table({"config": {}}) is None


def test_smoke_report_says_its_figures_are_not_the_papers() -> None:
    assert "not the paper's" in _intro(_results("smoke"))
    assert "not the paper's" not in _intro(_results("quick"))
