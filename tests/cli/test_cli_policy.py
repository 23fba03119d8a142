"""The CLI's wiring: the parser, ``python -m phri_intent.cli`` and the one HORIZONS.

Its choices live in the library (tests/training/test_finetune_recipe.py and
tests/experiment/test_config.py test them).
"""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from phri_intent.cli import build_parser

COMMANDS = (
    "simulate",
    "train",
    "evaluate",
    "predict",
    "memory",
    "sim-base",
    "finetune",
    "iterate",
    "reproduce",
    "inspect",
    "subjects",
    "tune",
    "export",
    "serve",
    "ros",
    "ros2",
)


def test_evaluate_scores_the_metrics_horizons() -> None:
    import phri_intent.cli.evaluate as cli_evaluate
    import phri_intent.metrics as metrics

    assert cli_evaluate.HORIZONS is metrics.HORIZONS


def test_parser_lists_every_command_in_order() -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert tuple(sub.choices) == COMMANDS
    for name, sp in sub.choices.items():
        assert callable(sp.get_default("func")), name


@pytest.mark.parametrize("args", [["--help"], ["memory", "--help"]])
def test_python_m_runs_the_command(args: list[str]) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "phri_intent.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert "usage: phri-intent" in r.stdout
    if args == ["--help"]:
        assert all(c in r.stdout for c in COMMANDS)
    else:
        assert "--radius" in r.stdout


def test_help_does_not_load_torch() -> None:
    # `phri-intent --help` and the parser stay light: torch loads only in a handler.
    code = (
        "import sys; from phri_intent.cli import build_parser; build_parser(); "
        "print('torch' in sys.modules)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "False"
