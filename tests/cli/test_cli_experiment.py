"""The experiment commands' argument checks: iterate and sim-base."""

from __future__ import annotations

from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from cli_run import run  # noqa: E402


def test_iterate_rejects_bad_counts(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "iterate", "--out", str(tmp_path / "i"), "--max-iterations", "0")
    assert code == 2 and "max-iterations" in err
    code, _, err = run(capsys, "iterate", "--out", str(tmp_path / "i"), "--tol", "0")
    assert code == 2 and "tol" in err


def test_sim_base_refuses_to_overwrite_and_bad_epochs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    existing = tmp_path / "base.pt"
    existing.write_bytes(b"keep me")
    code, _, err = run(capsys, "sim-base", "--out", str(existing))
    assert code == 2 and "--force" in err
    assert existing.read_bytes() == b"keep me"
    code, _, err = run(capsys, "sim-base", "--out", str(tmp_path / "new.pt"), "--epochs", "0")
    assert code == 2 and "--epochs" in err and "PretrainConfig" not in err
    assert not (tmp_path / "new.pt").exists()
    code, _, err = run(
        capsys, "sim-base", "--out", str(tmp_path / "new.pt"), "--wide-fraction", "2"
    )
    assert code == 2 and "--wide-fraction" in err and "[0, 1]" in err
    assert not (tmp_path / "new.pt").exists()
