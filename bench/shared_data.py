"""What the real-data benches share (over :mod:`phri_intent.experiment.protocols.shared_data`)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from phri_intent.experiment.protocols import shared_data

#: The shared data folder beside the repository (``../shared/data``).
SHARED_BESIDE_REPO = Path(__file__).resolve().parents[2] / "shared" / "data"


def real_data_dir(arg: str | Path | None = None) -> Path:
    """The folder of real trials.

    ``arg`` if given, else ``$PHRI_SHARED_DATA/real``, else ``real`` in the ``shared/data``
    folder beside the repository (``../shared/data``).
    """
    return shared_data.real_data_dir(arg, SHARED_BESIDE_REPO)


def person_means(
    records: Sequence[Mapping[str, Any]],
    rows: Sequence[str],
    persons: Iterable[str] | None = None,
) -> dict[str, dict[str, float]]:
    """Each person's mean of every row's ``e_rms_h50_mm`` over their records, printed."""
    out = shared_data.person_means(records, rows, persons)
    for person, means in out.items():
        print(f"{person}: " + ", ".join(f"{k} {v:.2f}" for k, v in means.items()))
    return out
