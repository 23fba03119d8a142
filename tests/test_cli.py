"""The command line end to end on small inputs: simulate -> train -> evaluate/predict ->
finetune -> export, and its error paths."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from phri_intent.cli import main  # noqa: E402


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def sim_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "sim"
    assert (
        main(
            [
                "simulate",
                "--trajectory",
                "sine",
                "--episodes",
                "3",
                "--seed",
                "1",
                "--out",
                str(out),
                "--threads",
                "1",
            ]
        )
        == 0
    )
    return out


def test_simulate_writes_a_dataset(sim_data: Path) -> None:
    meta = json.loads((sim_data / "metadata.json").read_text())
    assert len(meta["episodes"]) == 3
    assert (sim_data / "episodes.parquet").stat().st_size > 0


def test_simulate_obstacle_size_widens_the_detours(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from phri_intent.data.storage import load_dataset

    args = ["simulate", "--trajectory", "linear", "--episodes", "2", "--threads", "1"]
    dev = {}
    for size in ("small", "wide", "0.3,0.3"):
        out = tmp_path / size
        code, _, _ = run(capsys, *args, "--obstacle-size", size, "--out", str(out))
        assert code == 0
        dev[size] = max(
            float(np.abs(e.x_ref_h - e.x_ref_r)[:, :2].max()) for e in load_dataset(out)
        )
    assert dev["small"] < 0.15 < dev["0.3,0.3"]
    assert dev["small"] < dev["wide"]
    code, _, err = run(capsys, *args, "--obstacle-size", "0.5,0.1", "--out", str(tmp_path / "x"))
    assert code != 0 and "--obstacle-size must be small, wide or LOW,HIGH" in err
    assert not (tmp_path / "x").exists()


def test_simulate_round_trip_goes_there_and_back(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from phri_intent.data.storage import load_dataset

    out = tmp_path / "trip"
    args = ["simulate", "--trajectory", "curved", "--episodes", "1", "--threads", "1"]
    assert run(capsys, *args, "--round-trip", "--out", str(out))[0] == 0
    (e,) = load_dataset(out)
    x = e.x_ref_r[:, 0]
    # the reference goes out at least 0.45 m and comes back to where it started
    assert x.max() - x[0] > 0.44 and abs(x[-1] - x[0]) < 1e-6
    assert abs(e.x[-1, 0] - x[0]) < 0.05  # and so does the person
    assert json.loads((out / "metadata.json").read_text())["extra"]["simulate"]["round_trip"]


def test_simulate_random_robots_records_each_episodes_robot(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from phri_intent.data.storage import load_dataset
    from phri_intent.experiment.sim_to_real import random_robots
    from phri_intent.sim import SimConfig, simulate_many

    out = tmp_path / "dr"
    args = ["simulate", "--trajectory", "linear", "--episodes", "4", "--seed", "1"]
    code, _, _ = run(capsys, *args, "--random-robots", "--out", str(out), "--threads", "1")
    assert code == 0
    meta = json.loads((out / "metadata.json").read_text())
    robots = random_robots(4, seed=1)  # CGT and MG robots, one logging its force early
    assert {r.controller for r in robots} == {"cgt", "mg"}
    assert any(r.force_lead_s > 0 for r in robots)
    assert meta["extra"]["robots"] == [vars(r) for r in robots]
    episodes = load_dataset(out)
    assert len({e.meta.episode_id for e in episodes}) == 4
    # each episode is its own robot's simulation, as its logs would show it
    for i, (robot, ep) in enumerate(zip(robots, episodes, strict=True)):
        kw = robot.sim_kwargs()
        cfg = SimConfig(trajectory="linear", subject="base", episodes=1, seed=1000 + i, **kw)
        expected = robot.log(simulate_many([cfg])[0])
        assert len(ep) == len(expected)
        np.testing.assert_allclose(ep.u_h, expected.u_h)
    code, _, err = run(
        capsys, *args, "--random-robots", "--controller", "mg", "--out", str(tmp_path / "y")
    )
    assert code == 2 and "--random-robots" in err and not (tmp_path / "y").exists()


def test_unknown_names_fail_before_writing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for flag, value in (
        ("--trajectory", "spiral"),
        ("--subject", "nobody"),
        ("--controller", "pid"),
        ("--object", "piano"),
    ):
        args = [
            "simulate",
            "--trajectory",
            "linear",
            "--episodes",
            "1",
            "--out",
            str(tmp_path / "x"),
            flag,
            value,
        ]
        code, _, err = run(capsys, *args)
        assert code == 2
        assert value in err and "allowed" in err
        assert not (tmp_path / "x").exists()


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


def test_corrupt_checkpoint_is_a_clear_error(
    sim_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    code, _, err = run(capsys, "evaluate", "--model", str(bad), "--data", str(sim_data))
    assert code == 2
    assert "bad.pt" in err


def test_missing_data_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "evaluate", "--baseline", "hold", "--data", str(tmp_path))
    assert code == 2
    assert str(tmp_path) in err


def test_iterate_rejects_bad_counts(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "iterate", "--out", str(tmp_path / "i"), "--max-iterations", "0")
    assert code == 2 and "max-iterations" in err
    code, _, err = run(capsys, "iterate", "--out", str(tmp_path / "i"), "--tol", "0")
    assert code == 2 and "tol" in err


def test_subjects_listing(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "subjects")
    assert code == 0 and "base" in out and len(out.splitlines()) >= 6


def test_memory_fit_then_evaluate_with_it(
    sim_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mem = tmp_path / "cv.npz"
    code, out, err = run(
        capsys,
        "memory",
        "--baseline",
        "constant-velocity",
        "--data",
        str(sim_data),
        "--out",
        str(mem),
        "--k",
        "1",
        "--radius",
        "100",
    )
    assert code == 0, err
    assert "wrote" in out and mem.is_file()
    base = ["evaluate", "--baseline", "constant-velocity", "--data", str(sim_data), "--json"]
    code, out, _ = run(capsys, *base)
    plain = json.loads(out)
    code, out, _ = run(capsys, *base, "--memory", str(mem))
    assert code == 0
    with_mem = json.loads(out)
    assert with_mem["predictor"] == "constant-velocity+memory"
    # k = 1 on the very windows it stored (every 2nd): their error is recalled exactly, so
    # the error falls far below constant velocity's.
    for h in ("5", "50"):
        assert with_mem["horizons"][h]["e_rms_mm"] < 0.5 * plain["horizons"][h]["e_rms_mm"]
    # A memory holds one predictor's errors: it is refused on another.
    code, _, err = run(
        capsys, "evaluate", "--baseline", "hold", "--data", str(sim_data), "--memory", str(mem)
    )
    assert code == 2 and "cv.npz" in err and "constant-velocity" in err
    code, _, err = run(
        capsys,
        "memory",
        "--baseline",
        "hold",
        "--data",
        str(sim_data),
        "--out",
        str(tmp_path / "m.txt"),
    )
    assert code == 2 and ".npz" in err


def test_memory_radius_auto_is_cross_fitted(
    sim_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = run(
        capsys,
        "memory",
        "--baseline",
        "constant-velocity",
        "--data",
        str(sim_data),
        "--out",
        str(tmp_path / "auto.npz"),
    )
    assert code == 0, err
    assert "by cross-fitting" in out
    code, _, err = run(
        capsys,
        "memory",
        "--baseline",
        "hold",
        "--data",
        str(sim_data),
        "--out",
        str(tmp_path / "x.npz"),
        "--radius",
        "wide",
    )
    assert code == 2 and "--radius" in err


def test_sim_base_refuses_to_overwrite_and_bad_epochs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    existing = tmp_path / "base.pt"
    existing.write_bytes(b"keep me")
    code, _, err = run(capsys, "sim-base", "--out", str(existing))
    assert code == 2 and "--force" in err
    assert existing.read_bytes() == b"keep me"
    code, _, err = run(capsys, "sim-base", "--out", str(tmp_path / "new.pt"), "--epochs", "0")
    assert code == 2 and "pretrain_epochs" in err
    assert not (tmp_path / "new.pt").exists()
    code, _, err = run(
        capsys, "sim-base", "--out", str(tmp_path / "new.pt"), "--wide-fraction", "2"
    )
    assert code == 2 and "wide_fraction must be in [0, 1]" in err
    assert not (tmp_path / "new.pt").exists()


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
    from phri_intent.predict.checkpoint import load_predictor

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
