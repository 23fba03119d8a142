"""What every command group shares.

The user-error type, argument checks, shared flags, and loading the data and the predictor
of ``--data`` / ``--model`` / ``--baseline``.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any


class CLIError(Exception):
    """A user error: printed without a traceback, exit status 2."""


#: Upper bounds of what a flag may ask for, checked when the command line is parsed (the
#: message states the limit): far above any real use, low enough that a typo cannot start
#: hours of work or fill the memory.
MAX_EPISODES = 10_000
MAX_EPOCHS = 10_000
MAX_STRIDE = 1_000  # samples: 8 s at 125 Hz, far beyond a window and its horizon
MAX_TRIALS = 10_000
MAX_ITERATIONS = 100
MAX_NEIGHBOURS = 10_000
MAX_BLOCKS = 100
MAX_THREADS = 256
MAX_SEED = 2**32 - 1
MAX_SECONDS = 7 * 24 * 3600.0


class HelpFormatter(argparse.HelpFormatter):
    """``--help`` with every flag's default: ``(default: X)`` after its text.

    A flag whose default is None or a switch (``store_true``) states its default in its
    own text instead (e.g. "default: the preset's").
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (
            "%(default)" in text
            or not action.option_strings
            or default is None
            or default is argparse.SUPPRESS
            or isinstance(default, bool)
        ):
            return text
        return f"{text} (default: %(default)s)" if text else "(default: %(default)s)"


def _bounds(lo: float, hi: float, unit: str) -> str:
    u = f" {unit}" if unit else ""
    return f"from {lo:,} to {hi:,}{u}"


def int_in(lo: int, hi: int, unit: str = "") -> Callable[[str], int]:
    """An argparse ``type``: an integer in ``[lo, hi]`` (the message states the range)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected an integer {_bounds(lo, hi, unit)}, got {text!r}"
            ) from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"must be {_bounds(lo, hi, unit)}, got {v:,}")
        return v

    parse.__name__ = "integer"
    return parse


def float_in(
    lo: float, hi: float, unit: str = "", *, lo_open: bool = False, hi_open: bool = False
) -> Callable[[str], float]:
    """An argparse ``type``: a finite number in the range (``lo_open``: ``lo`` excluded)."""
    left, right = "(" if lo_open else "[", ")" if hi_open else "]"
    u = f" {unit}" if unit else ""
    what = f"a finite number in {left}{lo:g}, {hi:g}{right}{u}"

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        ok = (
            math.isfinite(v)
            and (v > lo if lo_open else v >= lo)
            and (v < hi if hi_open else v <= hi)
        )
        if not ok:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return v

    parse.__name__ = "number"
    return parse


SEED = int_in(0, MAX_SEED)


#: Internal config names -> (the flag that sets them, its argparse dest). A refusal that
#: slips through to a config's own check names the flag instead, where the user gave it
#: (a value from a file keeps its key: the file is named).
FIELD_FLAGS: dict[str, tuple[str, str]] = {
    "train.epochs": ("--epochs", "epochs"),
    "train.stride": ("--stride", "stride"),
    "train.seed": ("--seed", "seed"),
    "train.lr": ("--lr", "lr"),
    "PretrainConfig.epochs": ("--epochs", "epochs"),
    "SimConfig.episodes": ("--episodes", "episodes"),
    "SimConfig.seed": ("--seed", "seed"),
    "SimConfig.obstacle_size": ("--obstacle-size", "obstacle_size"),
    "SimToRealConfig.seed": ("--seed", "seed"),
    "SimDataConfig.wide_fraction": ("--wide-fraction", "wide_fraction"),
    "ArbitrationConfig.policy": ("--alpha-policy", "alpha_policy"),
    "tune.val_fraction": ("--val-fraction", "val_fraction"),
    "tune.split_seed": ("--split-seed", "split_seed"),
    "n_trials": ("--trials", "trials"),
    "min_iterations": ("--min-iterations", "min_iterations"),
    "max_iterations": ("--max-iterations", "max_iterations"),
    "tol_mm": ("--tol", "tol"),
    "memory k": ("--k", "k"),
    "memory tau": ("--tau", "tau"),
}


def flag_message(message: str, args: argparse.Namespace | None = None) -> str:
    """``message`` with the internal names of the flags given in ``args`` replaced by flags.

    Without ``args`` only a leading internal name is replaced.
    """
    import re

    for field in sorted(FIELD_FLAGS, key=len, reverse=True):
        flag, dest = FIELD_FLAGS[field]
        if args is None:
            if message.startswith((field + " ", field + ":")):
                message = flag + message[len(field) :]
            continue
        if getattr(args, dest, None) is None:
            continue
        message = re.sub(rf"(?<![\w.-]){re.escape(field)}(?!\w)", flag, message)
    return message


def add_threads(sp: argparse.ArgumentParser, default: int | None = None) -> None:
    """Add ``--threads`` (torch threads) to a subcommand."""
    sp.add_argument(
        "--threads",
        type=int_in(1, MAX_THREADS),
        default=default,
        help="torch threads"
        + (" (default: torch's own choice, usually the core count)" if default is None else ""),
    )


def add_epochs(sp: argparse.ArgumentParser, what: str, default_note: str) -> None:
    """Add ``--epochs`` (1 to :data:`MAX_EPOCHS`; None: the command's default).

    Args:
        sp: The subcommand.
        what: Whose epochs the help names (``training``, ``fine-tuning``, ...).
        default_note: The default, as the help says it (in brackets).
    """
    sp.add_argument(
        "--epochs",
        type=int_in(1, MAX_EPOCHS),
        default=None,
        help=f"{what} epochs, 1 to {MAX_EPOCHS:,} ({default_note})",
    )


def add_stride(
    sp: argparse.ArgumentParser, windows: str, default: int | None, note: str | None = None
) -> None:
    """Add ``--stride`` (samples between windows, 1 to :data:`MAX_STRIDE`).

    Args:
        sp: The subcommand.
        windows: Which windows the help names (``training windows``, ...).
        default: The default (None: the command's own, e.g. the preset's).
        note: Said in brackets after the range, if given.
    """
    sp.add_argument(
        "--stride",
        type=int_in(1, MAX_STRIDE, "samples"),
        default=default,
        help=f"step between {windows}, 1 to {MAX_STRIDE:,} samples"
        + (f" ({note})" if note else ""),
    )


def add_no_calibrate(sp: argparse.ArgumentParser, towards: str, validation: str) -> None:
    """Add ``--no-calibrate`` (``calibrate`` False: keep the raw residual).

    Args:
        sp: The subcommand.
        towards: What the residual is shrunk towards, as the help names it.
        validation: The validation data that decide it, and any note, as the help says.
    """
    sp.add_argument(
        "--no-calibrate",
        dest="calibrate",
        action="store_false",
        help=f"keep the raw residual (default: shrink it per step towards the {towards} "
        f"where the validation {validation}",
    )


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
    """An output file path that may be written (else CLIError naming ``flag`` and the path).

    Only a missing path or a regular file passes: a folder, a link, a device, a FIFO or a
    path under a file is refused (:func:`~phri_intent.data.storage.check_output_file`).
    Checked before any long work, so a bad ``--out`` fails at once; stale temporaries of
    killed writers in its folder are removed.
    """
    from phri_intent.data.storage.paths import OutputPathError, check_output_file

    try:
        return check_output_file(path, what=flag, suffix=suffix)
    except OutputPathError as exc:
        raise CLIError(str(exc)) from None


def check_out_folder(flag: str, path: str | Path) -> Path:
    """An output folder path that may be created or written into (else CLIError).

    A file, a link, a device or a path under a file is refused
    (:func:`~phri_intent.data.storage.check_output_folder`).
    """
    from phri_intent.data.storage.paths import OutputPathError, check_output_folder

    try:
        return check_output_folder(path, what=flag)
    except OutputPathError as exc:
        raise CLIError(str(exc)) from None


def load(
    paths: Sequence[str], *, min_length: int | None = None, allow_implausible: bool = False
) -> list[Any]:
    """The usable episodes of ``paths`` (skipped ones reported on stderr); CLIError if none."""
    from phri_intent.data.io import load_with_report

    try:
        report = load_with_report(
            list(paths),
            min_length=min_length,
            on_short="skip",
            allow_implausible=allow_implausible,
        )
    except (ValueError, FileNotFoundError) as exc:
        raise CLIError(f"--data: {exc}") from None
    for s in report.skipped:
        print(f"skipped {s.episode_id} ({s.path}): {s.reason}", file=sys.stderr)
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


def load_model(flag: str, path: str, *, lstm_for: str | None = None) -> Any:
    """The predictor of the checkpoint ``path`` given as ``flag`` (CLIError naming both).

    Args:
        flag: The flag that gave it (``--model``, ``--from``).
        path: The checkpoint file.
        lstm_for: When a window LSTM+FC is needed, what needs it (e.g. ``finetune``).
    """
    from phri_intent.predict.checkpoint import CheckpointError
    from phri_intent.predict.load import load_lstm, load_predictor

    try:
        return load_predictor(path) if lstm_for is None else load_lstm(path, purpose=lstm_for)
    except CheckpointError as exc:
        raise CLIError(f"{flag}: {exc}") from None


def preset_configs(flag: str, name_or_path: str) -> tuple[Any, Any]:
    """The (model, train) configs of the training preset ``--preset`` / ``--config``."""
    from phri_intent.training.config import load_preset

    try:
        return load_preset(name_or_path)
    except ValueError as exc:
        raise CLIError(f"{flag}: {exc}") from None


def predictor_of(a: argparse.Namespace) -> Any:
    """The predictor of ``--model`` or ``--baseline``, with the ``--memory`` added if given."""
    if a.model:
        predictor = load_model("--model", a.model)
    else:
        from phri_intent.data.layout import FeatureLayout
        from phri_intent.predict.baselines import make_baseline

        predictor = make_baseline(a.baseline, FeatureLayout())
    if getattr(a, "memory", None):
        from phri_intent.predict.memory import check_fitted_on, with_memory

        memory = load_memory(a.memory)
        check_fitted_on(memory, predictor, str(a.memory))
        predictor = with_memory(predictor, memory)
    return predictor


def load_memory(path: str) -> Any:
    """The task memory of ``--memory`` (CLIError naming it when it cannot be read)."""
    import zipfile
    import zlib

    from phri_intent.predict.memory import TaskMemory

    if not Path(path).is_file():
        raise CLIError(f"--memory {path}: no such file")
    try:
        return TaskMemory.load(path)
    except (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
        raise CLIError(
            f"--memory {path}: not a task memory written by `phri-intent memory` "
            f"({type(exc).__name__}: {exc}); the file is truncated, corrupt or of another kind"
        ) from None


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
