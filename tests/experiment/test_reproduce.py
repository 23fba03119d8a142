"""The paper's procedure end to end on the tiny preset: stages, resume, refusal, schema."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from phri_intent.experiment.config import ExperimentConfig, experiment_preset  # noqa: E402
from phri_intent.experiment.reproduce import (  # noqa: E402
    ReproduceError,
    _kept_epoch_note,
    prepare_out_dir,
    run_reproduce,
)
from phri_intent.report.render import write_report  # noqa: E402


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("reproduce")
    results = run_reproduce(out, experiment_preset("tiny"))
    write_report(results, out)
    return out, results


@pytest.mark.slow
def test_results_json_schema(tiny_run: tuple[Path, dict]) -> None:
    out, results = tiny_run
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["iterations"][0]["model"] == "M0"
    for it in on_disk["iterations"]:
        assert set(it["e_rms_mm"]) == {"5", "10", "20", "50"}
        assert all(v >= 0 for v in it["e_max_mm"].values())
        # e_MAX is the largest per-window error, so it cannot be below the mean.
        assert all(it["e_max_mm"][h] >= it["e_rms_mm"][h] for h in it["e_rms_mm"])
    for case in ("case_I", "case_II", "case_III"):
        assert {"before", "after"} <= set(on_disk["transfer"][case])
    tiny_epochs = experiment_preset("tiny").transfer_epochs
    assert 0 <= on_disk["transfer"]["case_I"]["best_epoch"] <= tiny_epochs
    assert on_disk["transfer"]["case_I"]["epochs"] == tiny_epochs
    f = on_disk["controllers"]["f_rms_n"]
    assert len(f["mg"]) == len(f["imp"]) == len(f["cgt_tl"]) == 2 * 2
    assert all(v > 0 for v in f["mg"])
    assert 0 <= on_disk["controllers"]["p_values"]["mg_vs_imp"] <= 1
    assert on_disk["timing_s"]["iteration_collect"] > 0
    ids = {c["id"] for c in on_disk["claims"]}
    assert {"iterations_reduce_error", "transfer_case_I", "cgt_needs_less_force"} <= ids
    assert (out / "report.html").exists() and (out / "report.md").exists()


@pytest.mark.slow
def test_rerun_resumes_without_recomputing(tiny_run: tuple[Path, dict]) -> None:
    out, results = tiny_run
    stage = out / "stages" / "iterations" / "result.json"
    before = stage.stat().st_mtime_ns
    again = run_reproduce(out, experiment_preset("tiny"))
    assert stage.stat().st_mtime_ns == before  # cached stage reused
    assert again["iterations"] == results["iterations"]


def test_refuses_an_earlier_report_of_another_config(tmp_path: Path) -> None:
    cfg = experiment_preset("tiny")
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
        prepare_out_dir(tmp_path, experiment_preset("tiny"), force=False)


@pytest.mark.parametrize(
    "field,value",
    [("max_iterations", 0), ("tol_mm", 0.0), ("tol_mm", -1.0), ("episodes_per_trajectory", 0)],
)
def test_bad_config_values(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        replace(ExperimentConfig(min_iterations=1), **{field: value})


def test_unknown_preset() -> None:
    with pytest.raises(ValueError, match="allowed"):
        experiment_preset("huge")


def test_kept_epoch_note_says_when_transfer_kept_the_base_weights() -> None:
    stuck = {"best_epoch": 0, "epochs": 8}
    assert "kept M_K's weights (epoch 0)" in _kept_epoch_note(stuck)
    assert "epoch 3 of 8" in _kept_epoch_note({"best_epoch": 3, "epochs": 8})
    several = {"subjects": {"a": stuck, "b": {"best_epoch": 2, "epochs": 8}}}
    assert "1 of 2 fine-tuned models kept" in _kept_epoch_note(several)
    fine = {"best_epoch": 2, "epochs": 8}
    assert _kept_epoch_note({"subjects": {"a": fine, "b": fine}}) == ""
    assert _kept_epoch_note({}) == ""  # a stage cached before the epoch was recorded
