"""Trial cross-validation on real recordings: splits, record, fine-tuning halves and page."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from test_real_cv import LAY, _trials

from phri_intent.experiment.protocols.real_data import (
    OverrideError,
    TrialCVConfig,
    run_trial_cv,
    trial_configs,
    trial_cv_record,
)
from phri_intent.metrics import mean_std
from phri_intent.predict.baselines import BASELINES
from phri_intent.report.notes import NOTES_MARK, preserved_notes
from phri_intent.report.real_data import render_real_data

torch.set_num_threads(1)

SMALL = ["model.hidden=8", "model.fc=[8]"]


def test_overrides_and_bad_items() -> None:
    mc, tc = trial_configs("quick", epochs=2, stride=9, overrides=[*SMALL, "train.lr=1e-3"])
    assert (mc.hidden, tuple(mc.fc), tc.epochs, tc.stride, tc.lr) == (8, (8,), 2, 9, 1e-3)
    with pytest.raises(OverrideError, match="model.KEY=VALUE"):
        trial_configs("quick", overrides=["hidden=8"])
    with pytest.raises(OverrideError, match="not a TOML value"):
        trial_configs("quick", overrides=["train.lr=fast"])
    with pytest.raises(ValueError, match="val"):
        TrialCVConfig(val="previous")


def test_folds_hold_out_one_trial_validate_on_the_next_and_score_every_row(
    tmp_path: Path,
) -> None:
    trials = _trials()
    mc, tc = trial_configs("quick", epochs=1, stride=20, overrides=SMALL)
    cfg = TrialCVConfig(folds=(0, 5), eval_stride=10, tl=True, tl_epochs=1)
    seen: list[str] = []
    res = run_trial_cv(trials, mc, tc, cfg, layout=LAY, on_fold=lambda f, _: seen.append(f["test"]))
    ids = [t.meta.episode_id for t in trials]
    assert seen == [ids[0], ids[5]]
    for fold, i in zip(res.folds, (0, 5), strict=True):
        assert fold["val"] == [ids[(i + 1) % len(ids)]]  # the next trial, wrapping round
        assert ids[i] not in fold["train"] and not set(fold["val"]) & set(fold["train"])
        assert len(fold["train"]) == len(ids) - 2
    assert list(res.per_trial) == ["lstm", *BASELINES]
    assert [t["episode_id"] for t in res.per_trial["lstm"]] == [ids[0], ids[5]]
    halves = [f"{ids[0]}[half:]", f"{ids[5]}[half:]"]
    assert [t["episode_id"] for t in res.tl_trial["lstm-tl"]] == halves
    head = {"bench": "real_data", "command": "test", "created_utc": "now", "data": "here"}
    record = json.loads(json.dumps(trial_cv_record(res, trials, mc, tc, cfg, head=head, threads=1)))
    assert list(record)[:4] == list(head)
    assert record["subjects"] == {"a": 4, "b": 2}
    h50 = [t["e_rms_mm"]["50"] for t in res.per_trial["lstm"]]
    assert record["summary"]["lstm"]["horizons"]["50"]["e_rms_mm"] == mean_std(h50)[0]
    cv50 = [t["e_rms_mm"]["50"] for t in res.per_trial["constant-velocity"]]
    assert record["wins_vs_constant_velocity"]["50"] == int(np.sum(np.less(h50, cv50)))
    assert record["tl"]["epochs"] == 1 and "lstm-tl" in record["tl"]["summary"]
    page = tmp_path / "page.md"
    page.write_text("old page\n" + NOTES_MARK + "\nmy notes\n")
    text = render_real_data(record, preserved_notes(page))
    assert "## e_RMS (mm), held-out trials" in text and "## Transfer learning" in text
    assert f"| {ids[5]} | " in text
    assert text.endswith(NOTES_MARK + "\nmy notes\n")
