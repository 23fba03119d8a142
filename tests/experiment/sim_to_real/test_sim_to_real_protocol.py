"""The benches' protocols as library functions, on a tiny configuration."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from s2r_synth import TINY_PRESET, synthetic_trial

from phri_intent.experiment.protocols.sim_to_real import (
    ROWS,
    TWIN_PAIR_ROWS,
    FoldConfig,
    PretrainConfig,
    ScheduleConfig,
    SimDataConfig,
    SimToRealConfig,
    TwinConfig,
    load_base,
    pretrain,
    run_sim_to_real,
    run_twin_pairs,
    simulate_base,
)
from phri_intent.report.sim_to_real import render_markdown
from phri_intent.sim.robots import SimRobot


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> SimToRealConfig:
    preset = tmp_path_factory.mktemp("preset") / "tiny.toml"
    preset.write_text(TINY_PRESET)
    return SimToRealConfig(
        sim=SimDataConfig(
            trajectories=("linear",), subjects=("base", "gentle"), robots=(SimRobot("p"),)
        ),
        pretrain=PretrainConfig(epochs=1, stride=48, val_fraction=0.4),
        schedule=ScheduleConfig(epochs=1, scratch_epochs=1),
        folds=FoldConfig(stride=8, val_blocks=1, eval_stride=8),
        twins=TwinConfig(count=1, epochs=1, force_ratio=50.0),  # synthetic forces: no arm's
        preset=str(preset),
    )


def test_run_sim_to_real_runs_every_fold_and_renders(tiny: SimToRealConfig, tmp_path: Path) -> None:
    torch.set_num_threads(1)
    real = [synthetic_trial(f"p/{i}", "p", n=720, seed=i) for i in range(2)]
    real.append(synthetic_trial("q/0", "q", n=720))  # a single trial: no fold
    seen: list[str] = []
    record = run_sim_to_real(
        real, tiny, save_base=tmp_path / "base.pt", on_fold=lambda f: seen.append(f.test)
    )
    assert seen == ["p/0", "p/1"] and [f["test"] for f in record["folds"]] == seen
    assert record["config"] == tiny.to_dict()
    assert record["sim"]["episodes"] == 2 and record["pretrain"]["best_epoch"] in (0, 1)
    assert set(record["summary"]) == {"p", "pooled"}
    assert list(record["summary"]["pooled"]["rows"]) == list(ROWS)
    pooled = record["summary"]["pooled"]["rows"]["sim+ft-fc"]["50"]["e_rms_mm"]
    per_fold = [f["e_rms_mm"]["sim+ft-fc"]["50"] for f in record["folds"]]
    assert pooled == pytest.approx(np.mean(per_fold))
    json.dumps(record)  # plain JSON types
    # the saved base model is the one the folds started from: reloaded, it scores the same
    again = run_sim_to_real(real, tiny, base=load_base(tmp_path / "base.pt"))
    assert again["folds"][0]["e_rms_mm"]["sim-only"] == record["folds"][0]["e_rms_mm"]["sim-only"]
    record |= {"command": "sim_to_real.py", "created_utc": "now", "threads": 1}
    record["total_wall_s"] = 1.0
    page = render_markdown(record, "kept notes")
    assert "| sim + fine-tune FC |" in page and "(a)" not in page
    assert page.rstrip().endswith("kept notes")


def test_run_twin_pairs_trains_on_each_trial_and_scores_on_the_others(
    tiny: SimToRealConfig,
) -> None:
    torch.set_num_threads(1)
    base = pretrain(simulate_base(tiny), tiny).predictor
    real = [synthetic_trial(f"p/{i}", "p", n=720, seed=i) for i in range(3)]
    out = run_twin_pairs(base, real, tiny)
    assert TWIN_PAIR_ROWS == (
        "sim+ft-fc", "sim+ft-all", "sim+twin", "real-only", "sim-only", "constant-velocity",
    )  # fmt: skip
    assert [(p["train"], p["test"]) for p in out["pairs"]] == [
        ("p/0", "p/1"), ("p/0", "p/2"), ("p/1", "p/0"),
        ("p/1", "p/2"), ("p/2", "p/0"), ("p/2", "p/1"),
    ]  # fmt: skip
    assert all(
        p["twins"] == 1 and list(p["e_rms_h50_mm"]) == list(TWIN_PAIR_ROWS) for p in out["pairs"]
    )
    cv = [p["e_rms_h50_mm"]["constant-velocity"] for p in out["pairs"]]
    assert out["summary"]["p"]["constant-velocity"] == pytest.approx(np.mean(cv))
    with pytest.raises(ValueError, match="person 'q' has 0 trial"):
        run_twin_pairs(base, real, tiny, persons=["q"])
