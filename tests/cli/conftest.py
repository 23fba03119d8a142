"""Fixtures of the CLI tests: one small simulated dataset, written by the CLI itself."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def sim_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three sine episodes (seed 1) written by ``phri-intent simulate``."""
    pytest.importorskip("torch")
    from phri_intent.cli import main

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
