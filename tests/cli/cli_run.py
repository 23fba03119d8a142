"""Run the ``phri-intent`` command in-process: the CLI tests' one helper."""

from __future__ import annotations

import pytest

from phri_intent.cli import main


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """``(exit code, stdout, stderr)`` of ``phri-intent ARGS``."""
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err
