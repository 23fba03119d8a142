"""The claim checks' wording follows the recorded figures."""

from __future__ import annotations

from phri_intent.experiment.paper.claims import kept_epoch_note


def testkept_epoch_note_says_when_transfer_kept_the_base_weights() -> None:
    stuck = {"best_epoch": 0, "epochs": 8}
    assert "kept M_K's weights (epoch 0)" in kept_epoch_note(stuck)
    assert "epoch 3 of 8" in kept_epoch_note({"best_epoch": 3, "epochs": 8})
    several = {"subjects": {"a": stuck, "b": {"best_epoch": 2, "epochs": 8}}}
    assert "1 of 2 fine-tuned models kept" in kept_epoch_note(several)
    fine = {"best_epoch": 2, "epochs": 8}
    assert kept_epoch_note({"subjects": {"a": fine, "b": fine}}) == ""
    assert kept_epoch_note({}) == ""  # a stage cached before the epoch was recorded
