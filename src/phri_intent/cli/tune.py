"""``tune``: hyperparameter search with Optuna, one worker per call."""

from __future__ import annotations

import argparse
from typing import Any

from phri_intent.cli.common import (
    MAX_SECONDS,
    MAX_TRIALS,
    SEED,
    CLIError,
    add_threads,
    float_in,
    int_in,
    load,
    set_threads,
)


def cmd_tune(a: argparse.Namespace) -> None:
    """Optuna search (one worker), or write the best trial as a config with --best."""
    from phri_intent.data.layout import FeatureLayout
    from phri_intent.tuning.best import write_best_config
    from phri_intent.tuning.space import TuneConfig
    from phri_intent.tuning.storage import DEFAULT_STORAGE, TuneError, check_spec
    from phri_intent.tuning.study import tune

    if a.storage is None:  # resolved here so that building the parser stays torch-free
        a.storage = DEFAULT_STORAGE
    try:
        if a.best:
            if not a.out:
                raise CLIError("--best needs --out CONFIG.toml")
            path = write_best_config(a.storage, a.study, a.out, overwrite=a.force)
            print(f"wrote the best trial of study {a.study!r} to {path}")
            return
        if not a.data or a.trials is None:
            raise CLIError("a search needs --data PATH [PATH ...] and --trials N")
        check_spec(a.storage)  # before the data are loaded
        set_threads(a.threads)
        layout = FeatureLayout()  # the layout `tune` searches with (the library default)
        episodes = load(a.data, min_length=layout.window + layout.horizon)
        study = tune(
            episodes,
            n_trials=a.trials,
            storage=a.storage,
            study_name=a.study,
            timeout=a.timeout,
            base_preset=a.preset,
            seed=a.seed,
            config=TuneConfig(val_fraction=a.val_fraction, split_seed=a.split_seed),
        )
    except TuneError as e:
        msg = str(e)
        if msg.startswith(("storage", "journal storage", "cannot reach storage")):
            msg = f"--storage: {msg}"
        raise CLIError(msg) from None
    import optuna

    states: dict[str, int] = {}
    for t in study.trials:
        states[t.state.name] = states.get(t.state.name, 0) + 1
    print(f"study {a.study!r} in {a.storage}: " + ", ".join(f"{v} {k}" for k, v in states.items()))
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if done:
        best = min(done, key=lambda t: t.value if t.value is not None else float("inf"))
        print(f"best: trial {best.number}, validation e_RMS {best.value:.3f} mm, {best.params}")


def add_tune_parser(sub: Any) -> None:
    """Register ``tune``."""
    tu = sub.add_parser("tune", help="hyperparameter search with Optuna (one worker per call)")
    tu.add_argument(
        "--data", nargs="+", default=None, help="training data (a search; not with --best)"
    )
    tu.add_argument(
        "--trials",
        type=int_in(1, MAX_TRIALS),
        default=None,
        help=f"finished trials the study needs, 1 to {MAX_TRIALS:,} (a search)",
    )
    tu.add_argument(
        "--storage",
        default=None,
        help="journal file path or a database URL (postgresql://...); default: "
        "tuning.storage.DEFAULT_STORAGE, a journal file in the current folder",
    )
    tu.add_argument("--study", default="phri-intent", help="study name in the storage")
    tu.add_argument(
        "--timeout",
        type=float_in(0.0, MAX_SECONDS, "s", lo_open=True),
        default=None,
        help="stop starting trials after this many seconds (default: no limit)",
    )
    tu.add_argument("--preset", default="quick", help="base preset of the search")
    tu.add_argument("--seed", type=SEED, default=0, help="seed of the sampler")
    tu.add_argument(
        "--val-fraction",
        type=float_in(0.0, 1.0, lo_open=True, hi_open=True),
        default=0.25,
        help="share of the episodes each trial validates on, in (0, 1)",
    )
    tu.add_argument(
        "--split-seed", type=SEED, default=0, help="seed of the train / validation split"
    )
    tu.add_argument(
        "--best",
        action="store_true",
        help="write the best trial of --study as a config to --out (reads the storage only)",
    )
    tu.add_argument("--out", default=None, help="config file (.toml) for --best")
    tu.add_argument("--force", action="store_true", help="overwrite an existing --out")
    add_threads(tu)
    tu.set_defaults(func=cmd_tune)
