"""The paper's own figures as the reports print them: transcribed right, derived right."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from phri_intent.experiment.paper.paper_figures import (
    PAPER_TABLE_I_EMAX,
    PAPER_TABLE_II,
    PAPER_TABLE_II_MEAN_STD,
    PAPER_TABLE_III_MIN,
)

#: The paper's text: beside the shared data folder (``$PHRI_SHARED_DATA/../paper.md``).
SHARED_DATA = Path(
    os.environ.get("PHRI_SHARED_DATA", Path(__file__).resolve().parents[3] / "shared" / "data")
)
PAPER = SHARED_DATA.parent / "paper.md"
HS = (5, 10, 20, 50)


def _rows(text: str, caption: str) -> dict[int, list[tuple[float, float]]]:
    """``{H: [(mean, std), ...]}`` of the markdown table under ``caption``."""
    block = text.split(caption, 1)[1].split("TABLE", 1)[0]
    out = {}
    for line in block.splitlines():
        m = re.match(r"\|\s*\$H_\{?(\d+)\}?\$\s*\|(.*)\|\s*$", line.strip())
        if m:
            cells = re.findall(r"([\d.]+)\s*±\s*([\d.]+)", m[2])
            out[int(m[1])] = [(float(a), float(b)) for a, b in cells]
    return out


def test_table_ii_means_are_the_mean_std_tables_means() -> None:
    for when, model in (("before", "M_3"), ("after", "M_TL")):
        for metric in ("e_rms_mm", "e_max_mm"):
            by_h = PAPER_TABLE_II_MEAN_STD[model][metric]
            assert PAPER_TABLE_II[when][metric] == {str(h): by_h[h][0] for h in HS}


def test_the_tables_say_what_the_paper_concludes() -> None:
    # Table I: e_MAX falls with every iteration and grows with the horizon
    models = [PAPER_TABLE_I_EMAX[m] for m in ("M0", "M1", "M2", "M3")]
    for h in HS:
        col = [m[str(h)] for m in models]
        assert col == sorted(col, reverse=True), h
    for m in models:
        assert [m[str(h)] for h in HS] == sorted(m[str(h)] for h in HS)
    # Table II: transfer lowers both errors at every horizon
    before, after = PAPER_TABLE_II["before"], PAPER_TABLE_II["after"]
    for metric in ("e_rms_mm", "e_max_mm"):
        assert all(after[metric][str(h)] < before[metric][str(h)] for h in HS), metric
    # Table III: transfer is an order of magnitude cheaper than an iteration
    t = PAPER_TABLE_III_MIN
    assert t["transfer_collect"] + t["transfer_train"] < 0.1 * (
        t["iteration_collect"] + t["iteration_train"]
    )


def test_the_tables_match_the_paper_text() -> None:
    if not PAPER.is_file():
        pytest.skip(f"the paper's text is not at {PAPER}")
    text = PAPER.read_text(encoding="utf-8")
    table_i = _rows(text, "TABLE I:")
    assert sorted(table_i) == list(HS)
    for h, cells in table_i.items():
        assert [mean for mean, _ in cells] == [
            PAPER_TABLE_I_EMAX[m][str(h)] for m in ("M0", "M1", "M2", "M3")
        ]
    table_ii = _rows(text, "TABLE II:")
    assert sorted(table_ii) == list(HS)
    for h, cells in table_ii.items():
        want = [
            PAPER_TABLE_II_MEAN_STD[model][metric][h]
            for model in ("M_3", "M_TL")
            for metric in ("e_rms_mm", "e_max_mm")
        ]
        assert cells == want, h
