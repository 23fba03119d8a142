"""The scoring commands: evaluate's error paths and the task memory."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from cli_run import run  # noqa: E402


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
