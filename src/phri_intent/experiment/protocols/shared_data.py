"""What the real-data benches share: where the recordings are, and per-person means."""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np


def real_data_dir(arg: str | Path | None, default_shared: Path) -> Path:
    """The folder of real trials.

    Args:
        arg: The folder, if given (wins).
        default_shared: The shared data folder used when ``$PHRI_SHARED_DATA`` is unset.

    Returns:
        ``arg`` if given, else ``$PHRI_SHARED_DATA/real``, else ``default_shared/real``.
    """
    if arg:
        return Path(arg)
    return Path(os.environ.get("PHRI_SHARED_DATA", default_shared)) / "real"


def person_means(
    records: Sequence[Mapping[str, Any]],
    rows: Sequence[str],
    persons: Iterable[str] | None = None,
) -> dict[str, dict[str, float]]:
    """Each person's mean of every row's ``e_rms_h50_mm`` over their records.

    Args:
        records: Dicts with ``person`` and ``e_rms_h50_mm`` (row -> mm).
        rows: The rows to average.
        persons: The persons, in output order (default: every person in ``records``, sorted).

    Returns:
        person -> row -> mean (mm).
    """
    order = sorted({r["person"] for r in records}) if persons is None else list(persons)
    out: dict[str, dict[str, float]] = {}
    for person in order:
        mine = [r["e_rms_h50_mm"] for r in records if r["person"] == person]
        out[person] = {row: float(np.mean([m[row] for m in mine])) for row in rows}
    return out
