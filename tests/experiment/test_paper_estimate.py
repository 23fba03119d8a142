"""The paper-preset estimate: measured unit costs times the preset's counts."""

from __future__ import annotations

import pytest

pytest.importorskip("torch")

from phri_intent.experiment.protocols.paper_estimate import estimate_paper  # noqa: E402


@pytest.mark.slow
def test_estimate_adds_up_and_says_it_is_one() -> None:
    rec = estimate_paper(batches=1, steps=1)
    stages = rec["stages_h"]
    assert set(stages) == {"iterations", "case_I", "case_II", "case_III", "controllers"}
    assert all(v > 0 for v in stages.values())
    assert rec["total_h"] == pytest.approx(sum(stages.values()))
    # Four iterations of the 3 x 250 model at stride 1 outweigh five FC fine-tunings.
    assert stages["iterations"] > stages["case_II"]
    assert rec["counts"]["epochs"] == 25 and rec["counts"]["train_windows_per_iteration"] > 0
    assert "extrapolated" in rec["note"]
