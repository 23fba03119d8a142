"""The reproduce output folder: a run of another configuration is refused, not mixed."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from phri_intent.experiment.paper.config import experiment_preset
from phri_intent.experiment.paper.stages import ReproduceError, prepare_out_dir

TINY = Path(__file__).with_name("tiny.toml")


def test_refuses_an_earlier_report_of_another_config(tmp_path: Path) -> None:
    cfg = experiment_preset(TINY)
    prepare_out_dir(tmp_path, cfg, force=False)
    other = replace(cfg, seed=cfg.seed + 1)
    with pytest.raises(ReproduceError, match="--force"):
        prepare_out_dir(tmp_path, other, force=False)
    (tmp_path / "stages").mkdir()
    prepare_out_dir(tmp_path, other, force=True)
    assert not (tmp_path / "stages").exists()
    assert json.loads((tmp_path / "run.json").read_text())["fingerprint"] == other.fingerprint()


def test_refuses_unknown_folder_content(tmp_path: Path) -> None:
    (tmp_path / "report.md").write_text("someone else's report")
    with pytest.raises(ReproduceError):
        prepare_out_dir(tmp_path, experiment_preset(TINY), force=False)
