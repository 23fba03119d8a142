"""The paper's procedure end to end on the tiny preset: stages, resume, schema."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from phri_intent.experiment.paper.config import experiment_preset, with_overrides  # noqa: E402
from phri_intent.experiment.paper.reproduce import run_reproduce  # noqa: E402
from phri_intent.report.render import write_report  # noqa: E402

#: The test-only preset: the whole procedure in well under a minute.
TINY = Path(__file__).with_name("tiny.toml")


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("reproduce")
    # Two processes: Case I runs in a worker beside the other stages.
    results = run_reproduce(out, with_overrides(experiment_preset(TINY), processes=2))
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
    tiny_epochs = experiment_preset(TINY).transfer_epochs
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
    fv = on_disk["forecast_value"]  # issue 26: every cell pairs the controller stage's trials
    assert all(len(c["f_rms_n"]) == 2 * 2 for c in fv["cells"])
    assert (out / fv["models"]["path-lstm"]).is_file()
    assert "forecast_guard_no_divergence" in ids
    assert "online_alpha_near_best_fixed_on_intention" in ids
    assert "mpc_intention_alpha" in results["controllers"]["f_rms_n"]


@pytest.mark.slow
def test_profile_per_stage_and_part(tiny_run: tuple[Path, dict]) -> None:
    out, results = tiny_run
    prof = json.loads((out / "results.json").read_text())["profile"]
    assert list(prof["stages"]) == [
        "iterations",
        "case_I",
        "case_II",
        "case_III",
        "controllers",
        "forecast_value",
    ]
    it = prof["stages"]["iterations"]
    assert {"simulate", "train", "evaluate"} <= set(it["parts"])
    assert sum(p["wall_s"] for p in it["parts"].values()) == pytest.approx(it["wall_s"], rel=1e-6)
    assert {"controllers"} <= set(prof["stages"]["controllers"]["parts"])
    # Case I ran in the second process, beside the others: the run's wall time counts it once.
    assert prof["wall_s"] < sum(s["wall_s"] for s in prof["stages"].values())
    assert prof["wall_s"] == results["wall_s"]
    assert all(s["cpu_s"] > 0 and s["cores"] > 0 for s in prof["stages"].values())
    assert "Time profile per stage and part" in (out / "report.md").read_text()


@pytest.mark.slow
def test_rerun_resumes_without_recomputing(tiny_run: tuple[Path, dict]) -> None:
    out, results = tiny_run
    stage = out / "stages" / "iterations" / "result.json"
    before = stage.stat().st_mtime_ns
    again = run_reproduce(out, experiment_preset(TINY))
    assert stage.stat().st_mtime_ns == before  # cached stage reused
    assert again["iterations"] == results["iterations"]
