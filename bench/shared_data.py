"""Where the benches find the real recordings (shared by the benches)."""

from __future__ import annotations

import os
from pathlib import Path


def real_data_dir(arg: str | Path | None = None) -> Path:
    """The folder of real trials.

    ``arg`` if given, else ``$PHRI_SHARED_DATA/real``, else ``real`` in the ``shared/data``
    folder beside the repository (``../shared/data``).
    """
    if arg:
        return Path(arg)
    default = Path(__file__).resolve().parents[2] / "shared" / "data"
    return Path(os.environ.get("PHRI_SHARED_DATA", default)) / "real"
