"""What every command group shares.

The user-error type, argument checks, shared flags, and loading the data and the predictor
of ``--data`` / ``--model`` / ``--baseline``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any


class CLIError(Exception):
    """A user error: printed without a traceback, exit status 2."""


def add_threads(sp: argparse.ArgumentParser, default: int | None = None) -> None:
    """Add ``--threads`` (torch threads) to a subcommand."""
    sp.add_argument("--threads", type=int, default=default, help="torch threads")


def add_data_args(sp: argparse.ArgumentParser) -> None:
    """Add ``--data`` and ``--allow-implausible`` to a subcommand."""
    sp.add_argument(
        "--data",
        nargs="+",
        required=True,
        help="datasets, CSV trial folders or ROS bags (format detected)",
    )
    sp.add_argument(
        "--allow-implausible",
        action="store_true",
        help="accept suspicious data (values beyond the plausibility limits, e.g. "
        "positions in mm, a truncated topic) with a warning; impossible values "
        "(1000 x a limit) are refused anyway",
    )


def set_threads(n: int | None) -> None:
    """Set torch's thread count (None: leave it); CLIError below 1."""
    import torch

    if n is not None:
        if n < 1:
            raise CLIError(f"--threads must be >= 1, got {n}")
        torch.set_num_threads(n)


def check_out_file(flag: str, path: str | Path, suffix: str | None = None) -> Path:
    """An output file path that can be written: not a folder, right suffix (else CLIError).

    Checked before any long work, so a bad ``--out`` fails at once.
    """
    out = Path(path)
    if out.is_dir():
        raise CLIError(f"{flag} {out} is an existing folder; expected a file path")
    if suffix is not None and out.suffix != suffix:
        raise CLIError(f"{flag} must end in {suffix}, got {out}")
    if out.parent.exists() and not out.parent.is_dir():
        raise CLIError(f"{flag} {out}: its parent {out.parent} is not a folder")
    return out


def load(
    paths: Sequence[str], *, min_length: int | None = None, allow_implausible: bool = False
) -> list[Any]:
    """The usable episodes of ``paths`` (skipped ones reported on stderr); CLIError if none."""
    from phri_intent.data.io import load_with_report

    report = load_with_report(
        list(paths),
        min_length=min_length,
        on_short="skip",
        allow_implausible=allow_implausible,
    )
    for s in report.skipped:
        print(f"skipped {s}", file=sys.stderr)
    if not report.episodes:
        raise CLIError(f"no usable episodes in {', '.join(paths)}")
    return list(report.episodes)


def progress_bar(desc: str) -> tuple[Callable[[int, int], None], Callable[[], None]]:
    """A tqdm bar on stderr as ``(update(done, total), close())``."""
    from tqdm import tqdm

    bar = tqdm(total=0, desc=desc, unit="step", file=sys.stderr, leave=False)

    def update(done: int, total: int) -> None:
        if bar.total != total:
            bar.reset(total=total)
        bar.n = done
        bar.refresh()

    return update, bar.close


def predictor_of(a: argparse.Namespace) -> Any:
    """The predictor of ``--model`` or ``--baseline``, with the ``--memory`` added if given."""
    if a.model:
        from phri_intent.predict.load import load_predictor

        predictor = load_predictor(a.model)
    else:
        from phri_intent.data.layout import FeatureLayout
        from phri_intent.predict.baselines import make_baseline

        predictor = make_baseline(a.baseline, FeatureLayout())
    if getattr(a, "memory", None):
        from phri_intent.predict.memory import TaskMemory, check_fitted_on, with_memory

        memory = TaskMemory.load(a.memory)
        check_fitted_on(memory, predictor, str(a.memory))
        predictor = with_memory(predictor, memory)
    return predictor


def data_for(predictor: Any, a: argparse.Namespace) -> list[Any]:
    """The episodes of ``--data``, checked against the predictor's sample period."""
    from phri_intent.data.plausibility import check_period

    lay = predictor.layout
    episodes = load(
        a.data, min_length=lay.window + lay.horizon, allow_implausible=a.allow_implausible
    )
    span = lay.window * lay.dt
    what = f"{a.model or predictor.name} (window k={lay.window} samples = {span:g} s)"
    check_period(episodes, lay.dt, what=what)
    return episodes


def add_view(sp: argparse.ArgumentParser) -> None:
    """Add ``--view [FILE.rrd | URL]`` (the live view, rerun-sdk) to a subcommand."""
    sp.add_argument(
        "--view",
        nargs="?",
        const="viewer",
        default=None,
        metavar="FILE.rrd|URL",
        help="show the tip, forecast, nominal path, forces and alpha in rerun's viewer "
        "(spawned, or the one already running); --view FILE.rrd records to a new file "
        "instead; --view rerun+http://HOST:PORT/proxy streams to a viewer elsewhere "
        "(needs pip install 'phri-intent[view]'; docs/view.md)",
    )


def view_of(a: argparse.Namespace, name: str) -> Any:
    """The :class:`~phri_intent.runtime.view.ForecastView` of ``--view``, or None without it.

    Opened before any long work, so a bad target or a missing rerun-sdk fails at once
    (CLIError, naming ``--view``).
    """
    if getattr(a, "view", None) is None:
        return None
    from phri_intent.runtime.view import ViewTargetError, ViewUnavailableError, open_view

    try:
        return open_view(a.view, name=name)
    except (ViewTargetError, ViewUnavailableError) as e:
        raise CLIError(str(e)) from None
