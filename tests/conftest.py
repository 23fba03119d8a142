"""Shared test fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def real_data_dir() -> Path:
    """The real UR5 recordings (``<shared data>/real``), or skip when they are absent.

    The shared data folder is ``$PHRI_SHARED_DATA`` if set, else ``<repo>/../shared/data``.
    """
    root = Path(os.environ.get("PHRI_SHARED_DATA", REPO.parent / "shared" / "data"))
    real = root / "real"
    if not real.is_dir():
        pytest.skip(
            f"real recordings not found at {real} (set PHRI_SHARED_DATA to the shared data "
            "folder holding real/<subject>/trial_N)"
        )
    return real
