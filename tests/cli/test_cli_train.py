"""The training commands end to end on small inputs: simulate -> train -> evaluate/predict ->
finetune -> export, and ridge with its calibration."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from cli_run import run  # noqa: E402


def test_train_evaluate_predict_finetune_export(
    sim_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    model = tmp_path / "m.pt"
    code, out, _ = run(
        capsys,
        "train",
        "--data",
        str(sim_data),
        "--out",
        str(model),
        "--epochs",
        "1",
        "--stride",
        "40",
        "--threads",
        "1",
    )
    assert code == 0 and model.exists() and "best epoch" in out

    code, out, _ = run(
        capsys,
        "evaluate",
        "--model",
        str(model),
        "--data",
        str(sim_data),
        "--json",
        "--stride",
        "20",
    )
    assert code == 0
    d = json.loads(out)
    assert set(d) == {"predictor", "n_trials", "n_windows", "horizons"}
    assert d["n_trials"] == 3
    assert set(d["horizons"]) == {"5", "10", "20", "50"}
    for h in d["horizons"].values():
        assert set(h) >= {"e_rms_mm", "e_rms_std_mm", "e_max_mm"}
        assert h["e_max_mm"] >= h["e_rms_mm"] >= 0

    code, out, _ = run(
        capsys,
        "evaluate",
        "--baseline",
        "constant-velocity",
        "--data",
        str(sim_data),
        "--json",
        "--stride",
        "20",
    )
    cv = json.loads(out)
    assert code == 0 and cv["n_windows"] == d["n_windows"]

    fc = tmp_path / "f.npz"
    code, _, _ = run(
        capsys,
        "predict",
        "--model",
        str(model),
        "--data",
        str(sim_data),
        "--out",
        str(fc),
        "--stride",
        "50",
    )
    with np.load(fc) as z:
        assert z["ep0_pred"].shape[1:] == (50, 2)
        assert np.all(np.isfinite(z["ep0_pred"]))

    tl = tmp_path / "tl.pt"
    finetune = ("finetune", "--model", str(model), "--data", str(sim_data))
    quick = ("--epochs", "1", "--stride", "40")
    code, out, _ = run(capsys, *finetune, "--out", str(tl), *quick)
    assert code == 0 and tl.exists()
    # 3 episodes: validation blocks are cut out of every one, so all of them train.
    assert "2 block(s) of 25% cut from each of 3 trials" in out
    code, out, _ = run(
        capsys, *finetune, "--out", str(tmp_path / "tl2.pt"), *quick, "--validation", "episodes"
    )
    assert code == 0 and "1 of 3 episodes held out" in out

    pytest.importorskip("onnxruntime")
    onnx = tmp_path / "m.onnx"
    code, _, _ = run(capsys, "export", "--model", str(model), "--out", str(onnx))
    assert code == 0 and onnx.stat().st_size > 1000


def test_ridge_and_calibrated_training_and_the_impedance_baseline(
    sim_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ridge = tmp_path / "r.pt"
    code, out, err = run(
        capsys, "train", "--data", str(sim_data), "--out", str(ridge), "--mode", "ridge"
    )
    assert code == 0 and ridge.exists() and "linear residual" in out
    assert "base rollout / model / calibrated" in err  # the validation comparison is shown
    evaluate = ("evaluate", "--data", str(sim_data), "--json", "--stride", "20")
    code, out, _ = run(capsys, *evaluate, "--model", str(ridge))
    ridge_scores = json.loads(out)
    code2, out2, _ = run(capsys, *evaluate, "--baseline", "impedance")
    imp = json.loads(out2)
    assert code == code2 == 0 and imp["predictor"] == "impedance"
    assert ridge_scores["n_windows"] == imp["n_windows"]
    # Without calibration the checkpoint holds no per-step weights.
    from phri_intent.predict.load import load_predictor

    raw = tmp_path / "raw.pt"
    code, _, _ = run(
        capsys,
        "train",
        "--data",
        str(sim_data),
        "--out",
        str(raw),
        "--mode",
        "ridge",
        "--no-calibrate",
    )
    assert code == 0
    assert load_predictor(raw).config.residual_gain == ()  # type: ignore[attr-defined]
    assert len(load_predictor(ridge).config.residual_gain) == 50  # type: ignore[attr-defined]
