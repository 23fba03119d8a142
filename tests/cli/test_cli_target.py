"""``--target intention``: trains on simulated people, refused on real logs naming the file."""

from __future__ import annotations

from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from cli_run import run  # noqa: E402


def test_intention_target_trains_on_simulated_data_and_is_recorded(
    sim_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from phri_intent.predict.load import load_lstm

    model = tmp_path / "intent.pt"
    quick = ("--epochs", "1", "--stride", "40", "--threads", "1")
    code, out, _ = run(
        capsys,
        "train",
        "--data",
        str(sim_data),
        "--out",
        str(model),
        "--target",
        "intention",
        *quick,
    )
    assert code == 0 and "target intention" in out
    m = load_lstm(model)
    assert (m.config.target, m.config.base) == ("intention", "intention")
    assert 100.0 < m.config.intention_stiffness < 5000.0  # K_h fitted on the simulated people
    path = tmp_path / "path.pt"
    code, out, _ = run(capsys, "train", "--data", str(sim_data), "--out", str(path), *quick)
    assert code == 0 and load_lstm(path).config.target == "path"  # the default is unchanged
    code, _, err = run(
        capsys, "train", "--data", str(sim_data), "--out", str(tmp_path / "s.pt"),
        "--target", "intention", "--mode", "streaming", *quick,
    )  # fmt: skip
    assert code != 0 and "--target intention trains the window model only" in err
    toml = tmp_path / "intent.toml"
    toml.write_text('[model]\ntarget = "intention"\n')
    code, _, err = run(
        capsys, "train", "--data", str(sim_data), "--out", str(tmp_path / "r.pt"),
        "--config", str(toml), "--mode", "ridge",
    )  # fmt: skip
    assert code != 0 and "(target = 'intention') trains the window model only" in err


def test_intention_target_on_real_logs_is_an_error_naming_the_file(
    real_data_dir: Path, sim_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    trial = sorted((real_data_dir / "davide").iterdir())[0]
    out = tmp_path / "m.pt"
    code, _, err = run(
        capsys, "train", "--data", str(trial), "--out", str(out), "--target", "intention",
        "--epochs", "1", "--threads", "1",
    )  # fmt: skip
    assert code != 0 and not out.exists()
    assert "--target intention" in err and "does not hold the person's intention" in err
    assert trial.name in err  # the file (or folder) it came from
    model = tmp_path / "intent.pt"
    code, _, _ = run(
        capsys, "train", "--data", str(sim_data), "--out", str(model), "--target", "intention",
        "--epochs", "1", "--stride", "40", "--threads", "1",
    )  # fmt: skip
    assert code == 0
    tl = tmp_path / "tl.pt"
    code, _, err = run(
        capsys, "finetune", "--model", str(model), "--data", str(trial), "--out", str(tl),
        "--epochs", "1",
    )  # fmt: skip
    assert code != 0 and not tl.exists()
    assert "forecasts the intention" in err and trial.name in err and "--target path" in err
