"""Hyperparameter search for the LSTM+FC predictor with Optuna.

The paper (IV) obtains "the learning rate, decay function and optimizer" with Optuna.

One call of :func:`tune` is one *worker*: it joins (or creates) a study in a shared
storage and runs trials until the study holds ``n_trials`` finished trials, so any number
of workers, on one machine (journal file) or on many (PostgreSQL), share one budget. Each
trial trains a model on the training episodes and is scored on the validation episodes;
the split is by episode, never by window, so no validation window shares samples with a
training window.

Objective (minimised): the validation e_RMS of eq. 14 in mm over the full horizon N, as
:func:`phri_intent.predict.train.train_model` reports it per epoch
(``EpochStats.val_e_rms_mm``), taken at the epoch whose weights the trainer returns (see
:func:`_objective_value`). Every epoch's value is reported to the pruner, which stops
trials that are worse than the median of earlier trials at the same epoch.

Robustness:

- The study stores a signature of what the objective depends on (search space, base
  configuration, data split, layout); a worker whose signature differs is refused with
  the differing keys named, so two searches can never be mixed in one study.
- Each trial records which process runs it (host, boot, pid, process start time) and,
  for storages without a native heartbeat (journal files), refreshes a heartbeat in its
  user attributes. Every worker, before each trial, fails RUNNING trials whose process is
  gone (same host) or whose heartbeat is older than the grace period (any host), so a
  worker killed mid-trial never leaves a trial stuck in RUNNING. RDB storages also use
  Optuna's own heartbeat.
- Trials are claimed under a lock (a file lock next to a journal or SQLite file, an
  advisory lock on PostgreSQL) so that concurrent workers never run more than
  ``n_trials`` trials in total.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import hashlib
import json
import math
import os
import socket
import threading
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol
from urllib.parse import urlsplit, urlunsplit

import numpy as np
import optuna
from optuna.distributions import BaseDistribution
from optuna.samplers import BaseSampler, TPESampler
from optuna.storages import BaseStorage, JournalStorage, RDBStorage
from optuna.storages.journal import JournalFileBackend, JournalFileOpenLock
from optuna.study import Study, StudyDirection
from optuna.trial import FrozenTrial, Trial, TrialState

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout
from phri_intent.data.windows import split_by_episode
from phri_intent.predict.model import ModelConfig
from phri_intent.predict.train import OPTIMIZERS, TrainConfig, TrainResult, load_preset, train_model

#: Storage used when none is given: a journal file in the working directory.
DEFAULT_STORAGE = "phri-tune.journal"

#: Version of the study signature layout; bump when its meaning changes.
SIGNATURE_VERSION = 1

_ATTR_SIGNATURE = "phri_tune_signature"
_ATTR_WORKER = "phri_worker"
_ATTR_HEARTBEAT = "phri_heartbeat"
_RDB_SCHEMES = ("postgresql", "mysql", "sqlite", "mariadb", "oracle", "mssql")


class TuneError(RuntimeError):
    """A search cannot start or its result cannot be read.

    The message says why and what to do (unreachable storage, mismatching study, no
    finished trial, bad input).
    """


# --------------------------------------------------------------------------------------
# Configuration


@dataclass(frozen=True)
class SearchSpace:
    """The hyperparameters searched and their ranges.

    Everything else comes from the base preset.

    Attributes:
        lr: (low, high) initial learning rate, sampled log-uniformly.
        lr_final_factor: (low, high) learning rate at the end of the decay as a fraction
            of the initial one, sampled log-uniformly (1 = no decay).
        decay_epochs: (low, high) epochs over which the learning rate decays to its final
            value (integers; clipped by the preset's epoch count).
        optimizers: Optimizer names to choose from (subset of :data:`OPTIMIZERS`).
        hidden: LSTM hidden sizes to choose from (units per layer).
        layers: (low, high) number of stacked LSTM layers (integers).
    """

    lr: tuple[float, float] = (1e-4, 1e-2)
    lr_final_factor: tuple[float, float] = (0.01, 1.0)
    decay_epochs: tuple[int, int] = (1, 25)
    optimizers: tuple[str, ...] = OPTIMIZERS
    hidden: tuple[int, ...] = (32, 64, 128, 250)
    layers: tuple[int, int] = (1, 3)

    def __post_init__(self) -> None:
        for name in ("lr", "lr_final_factor", "decay_epochs", "layers", "hidden", "optimizers"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        for name in ("lr", "lr_final_factor"):
            lo, hi = _pair(self, name)
            if not 0 < lo <= hi:
                raise ValueError(
                    f"search.{name} must be (low, high) with 0 < low <= high, "
                    f"got {getattr(self, name)!r}"
                )
        if self.lr_final_factor[1] > 1.0:
            raise ValueError(
                f"search.lr_final_factor must stay <= 1 (a decay), got {self.lr_final_factor!r}"
            )
        for name in ("decay_epochs", "layers"):
            lo, hi = _pair(self, name)
            if not (float(lo).is_integer() and float(hi).is_integer() and 1 <= lo <= hi):
                raise ValueError(
                    f"search.{name} must be integers (low, high) with "
                    f"1 <= low <= high, got {getattr(self, name)!r}"
                )
        if not self.optimizers or any(o not in OPTIMIZERS for o in self.optimizers):
            raise ValueError(
                f"search.optimizers must be a non-empty subset of {list(OPTIMIZERS)}, "
                f"got {list(self.optimizers)!r}"
            )
        if not self.hidden or any(not isinstance(h, int) or h < 1 for h in self.hidden):
            raise ValueError(
                f"search.hidden must be a non-empty list of integers >= 1, got {self.hidden!r}"
            )
        if len(set(self.hidden)) != len(self.hidden) or len(set(self.optimizers)) != len(
            self.optimizers
        ):
            raise ValueError("search.hidden and search.optimizers must not repeat a value")

    def to_dict(self) -> dict[str, list[Any]]:
        """Plain-python form (lists), stored in the study signature."""
        return {f.name: list(getattr(self, f.name)) for f in dataclasses.fields(self)}


def _pair(space: SearchSpace, name: str) -> tuple[float, float]:
    value = getattr(space, name)
    if len(value) != 2:
        raise ValueError(f"search.{name} must be a (low, high) pair, got {value!r}")
    return float(value[0]), float(value[1])


@dataclass(frozen=True)
class TuneConfig:
    """How a search runs, apart from the trial budget and the storage.

    Attributes:
        space: Searched hyperparameters.
        val_fraction: Fraction of the episodes held out for validation (by episode).
        split_seed: Seed of the train / validation episode split.
        sampler_startup_trials: Trials sampled at random before TPE models the results
            (Optuna's default, 10).
        pruner_startup_trials: Finished trials before the median pruner starts pruning.
        pruner_warmup_epochs: Epochs a trial always runs before it may be pruned.
        heartbeat_interval: Seconds between a running trial's heartbeats.
        grace_period: Seconds without heartbeat after which a RUNNING trial counts as
            dead and is failed (must exceed ``heartbeat_interval``); a dead process on the
            same host is detected at once, without waiting.
        connect_timeout: Seconds to wait for a database server before giving up.
    """

    space: SearchSpace = field(default_factory=SearchSpace)
    val_fraction: float = 0.25
    split_seed: int = 0
    sampler_startup_trials: int = 10
    pruner_startup_trials: int = 3
    pruner_warmup_epochs: int = 1
    heartbeat_interval: int = 30
    grace_period: int = 120
    connect_timeout: int = 10

    def __post_init__(self) -> None:
        if not isinstance(self.space, SearchSpace):
            raise ValueError(f"tune.space must be a SearchSpace, got {type(self.space)!r}")
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"tune.val_fraction must be in (0, 1), got {self.val_fraction!r}")
        for name in ("sampler_startup_trials", "pruner_startup_trials", "pruner_warmup_epochs"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 0:
                raise ValueError(
                    f"tune.{name} must be an integer >= 0, got {getattr(self, name)!r}"
                )
        for name in ("heartbeat_interval", "grace_period", "connect_timeout"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ValueError(
                    f"tune.{name} must be an integer >= 1 (s), got {getattr(self, name)!r}"
                )
        if self.grace_period <= self.heartbeat_interval:
            raise ValueError(
                f"tune.grace_period ({self.grace_period} s) must exceed "
                f"tune.heartbeat_interval ({self.heartbeat_interval} s)"
            )


# --------------------------------------------------------------------------------------
# Storage


@dataclass(frozen=True, eq=False)
class _StorageHandle:
    """An opened storage with what the coordination needs to know about it."""

    storage: BaseStorage
    kind: str  # "journal" or "rdb"
    where: str  # URL with the password masked, or the journal file path
    lock_path: Path | None  # file to flock while claiming a trial (journal, sqlite)
    rdb: RDBStorage | None  # for PostgreSQL advisory locks


def _describe(storage: str | None) -> str:
    """How a storage is named in messages (URLs without their password)."""
    spec = DEFAULT_STORAGE if storage is None else str(storage)
    return _mask_url(spec) if "://" in spec else spec


def _mask_url(url: str) -> str:
    """The URL with its password replaced by ``***``."""
    parts = urlsplit(url)
    if parts.password is None:
        return url
    netloc = parts.netloc.replace(f":{parts.password}@", ":***@", 1)
    return urlunsplit(parts._replace(netloc=netloc))


def open_storage(
    storage: str | None,
    *,
    heartbeat_interval: int = 30,
    grace_period: int = 120,
    connect_timeout: int = 10,
) -> BaseStorage:
    """Open an Optuna storage from a URL or a journal file path.

    Args:
        storage: A database URL Optuna accepts (``postgresql://user:pw@host:5432/db``,
            ``mysql+pymysql://...``, ``sqlite:///path.db``), or the path of a journal file
            (created if missing; ``journal:`` prefix optional). None: :data:`DEFAULT_STORAGE`.
        heartbeat_interval: Seconds between heartbeats of a running trial (RDB storages).
        grace_period: Seconds without heartbeat before a trial counts as dead (RDB).
        connect_timeout: Seconds to wait for a database server.

    Returns:
        The storage, ready for ``optuna.create_study`` / ``load_study``.

    Raises:
        TuneError: The server cannot be reached, the driver is missing, the URL scheme is
            not a database, or the journal file cannot be created.
    """
    return _open(storage, heartbeat_interval, grace_period, connect_timeout).storage


def _open(
    storage: str | None, heartbeat_interval: int, grace_period: int, connect_timeout: int
) -> _StorageHandle:
    spec = DEFAULT_STORAGE if storage is None else str(storage).strip()
    if not spec:
        raise TuneError("storage: empty string; give a database URL or a journal file path")
    if spec.startswith("journal:"):
        spec = spec[len("journal:") :].removeprefix("//")
    if "://" not in spec:
        return _open_journal(Path(spec))
    scheme = urlsplit(spec).scheme.split("+")[0].lower()
    if scheme not in _RDB_SCHEMES:
        raise TuneError(
            f"storage {_mask_url(spec)!r}: unsupported scheme {scheme!r}; give a database URL "
            f"({', '.join(s + '://' for s in _RDB_SCHEMES)}) or a journal file path"
        )
    return _open_rdb(spec, scheme, heartbeat_interval, grace_period, connect_timeout)


def _open_journal(path: Path) -> _StorageHandle:
    path = path.expanduser()
    if path.is_dir():
        raise TuneError(f"journal storage {str(path)!r} is a directory; expected a file path")
    if not path.parent.is_dir():
        raise TuneError(
            f"journal storage {str(path)!r}: folder {str(path.parent)!r} does not exist"
        )
    try:
        # The open-file lock works on every file system (NFS too); a lock left by a killed
        # writer is broken after 30 s.
        backend = JournalFileBackend(str(path), lock_obj=JournalFileOpenLock(str(path)))
        handle = _StorageHandle(
            storage=JournalStorage(backend),
            kind="journal",
            where=str(path),
            lock_path=path.with_name(path.name + ".claim"),
            rdb=None,
        )
    except OSError as exc:
        raise TuneError(f"journal storage {str(path)!r}: cannot open: {exc}") from exc
    except Exception as exc:  # a file that is not an Optuna journal
        raise TuneError(
            f"journal storage {str(path)!r}: not a readable Optuna journal file: {exc}"
        ) from exc
    return handle


def _open_rdb(
    url: str, scheme: str, heartbeat_interval: int, grace_period: int, connect_timeout: int
) -> _StorageHandle:
    where = _mask_url(url)
    if urlsplit(url).scheme.lower() == "postgresql":
        url = _with_postgres_driver(url)
    engine_kwargs: dict[str, Any] = {}
    if scheme in ("postgresql", "mysql", "mariadb"):
        # Without it, a filtered port makes the driver wait for the OS's TCP timeout.
        engine_kwargs = {"connect_args": {"connect_timeout": connect_timeout}}
    lock_path = None
    if scheme == "sqlite":
        db = urlsplit(url).path.removeprefix("/")
        if db and db != ":memory:":
            if not Path(db).parent.is_dir():
                raise TuneError(
                    f"storage {where!r}: folder {str(Path(db).parent)!r} does not exist"
                )
            lock_path = Path(db).with_name(Path(db).name + ".claim")
    import sqlalchemy.exc as sa_exc

    attempts = 5
    for attempt in range(attempts):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                rdb = RDBStorage(
                    url,
                    engine_kwargs=engine_kwargs,
                    heartbeat_interval=heartbeat_interval,
                    grace_period=grace_period,
                )
            break
        except ImportError as exc:
            hint = (
                "pip install psycopg2-binary (or phri-intent[postgres])"
                if scheme == "postgresql"
                else "install the SQLAlchemy driver for this database"
            )
            raise TuneError(f"storage {where!r}: database driver missing ({exc}); {hint}") from exc
        except sa_exc.ArgumentError as exc:
            raise TuneError(f"storage {where!r}: not a valid database URL: {exc}") from exc
        except sa_exc.OperationalError as exc:
            raise TuneError(
                f"cannot reach storage {where!r} (waited at most {connect_timeout} s): "
                f"{_first_line(exc)}; check host, port, database name, credentials and that "
                "the server accepts connections from this machine"
            ) from exc
        except sa_exc.SQLAlchemyError as exc:
            # Workers that start together on an empty database race to create Optuna's
            # tables; the losers get a duplicate-key error and succeed on a retry.
            if attempt == attempts - 1:
                raise TuneError(
                    f"storage {where!r}: cannot set up Optuna's tables: {_first_line(exc)}"
                ) from exc
            time.sleep(0.2 * (attempt + 1))
    return _StorageHandle(storage=rdb, kind="rdb", where=where, lock_path=lock_path, rdb=rdb)


def _first_line(exc: BaseException) -> str:
    lines = str(getattr(exc, "orig", None) or exc).strip().splitlines()
    return lines[0] if lines else type(exc).__name__


def _with_postgres_driver(url: str) -> str:
    """Name an installed driver in a bare ``postgresql://`` URL.

    SQLAlchemy 2.1 maps a bare ``postgresql://`` to psycopg 3, while the project's
    ``postgres`` extra installs psycopg2; use whichever is installed (psycopg 3 first).
    """
    import importlib.util

    for module, driver in (("psycopg", "psycopg"), ("psycopg2", "psycopg2")):
        if importlib.util.find_spec(module) is not None:
            return f"postgresql+{driver}" + url[len("postgresql") :]
    return url  # the ImportError below names the missing driver


@contextlib.contextmanager
def _claim_lock(handle: _StorageHandle, study_name: str) -> Iterator[None]:
    """Serialise "count the study's trials, then claim one" across workers."""
    if handle.lock_path is not None:
        with open(handle.lock_path, "a+b") as f:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX)  # released by the kernel if we die
            try:
                yield
            finally:
                fcntl.flock(f.fileno(), fcntl.LOCK_UN)
        return
    if handle.rdb is not None and handle.rdb.engine.dialect.name == "postgresql":
        import sqlalchemy

        key = int.from_bytes(
            hashlib.sha256(f"phri-tune:{study_name}".encode()).digest()[:8], "big", signed=True
        )
        # A session-level advisory lock: PostgreSQL drops it if the connection dies.
        with handle.rdb.engine.connect() as conn:
            conn.execute(sqlalchemy.text("SELECT pg_advisory_lock(:k)"), {"k": key})
            try:
                yield
            finally:
                conn.execute(sqlalchemy.text("SELECT pg_advisory_unlock(:k)"), {"k": key})
                conn.commit()
        return
    # Other databases: no lock; concurrent workers may overshoot the budget by up to
    # (workers - 1) trials (see docs/tuning.md).
    yield


# --------------------------------------------------------------------------------------
# Worker identity and dead trials


def _boot_id() -> str:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return ""


def _process_start(pid: int) -> str | None:
    """Start time of a process (clock ticks since boot) or None if unknown / not running."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    # Field 22; the command name (field 2) may hold spaces, so split after its ')'.
    return stat.rsplit(")", 1)[1].split()[19]


def _worker_identity() -> dict[str, Any]:
    pid = os.getpid()
    return {
        "host": socket.gethostname(),
        "boot": _boot_id(),
        "pid": pid,
        "start": _process_start(pid),
    }


def _same_host(worker: dict[str, Any]) -> bool:
    return worker.get("host") == socket.gethostname() and worker.get("boot") == _boot_id()


def _process_alive(worker: dict[str, Any]) -> bool:
    pid = int(worker.get("pid", -1))
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # exists, owned by someone else
    start = worker.get("start")
    # A recycled pid belongs to a process that started at another time.
    return start is None or _process_start(pid) in (start, None)


def fail_dead_trials(study: Study, *, grace_period: int = 120) -> list[int]:
    """Mark RUNNING trials whose worker is gone as FAIL, so the study stays usable.

    A trial is dead when its worker ran on this host (same boot) and that process no
    longer exists, or, for storages without a native heartbeat (journal files), when its
    last heartbeat is older than ``grace_period``. RDB storages also run Optuna's own
    heartbeat check (:func:`optuna.storages.fail_stale_trials`).

    Args:
        study: The study to clean.
        grace_period: Seconds without heartbeat after which a trial counts as dead.

    Returns:
        The numbers of the trials that this call marked FAIL.
    """
    native = isinstance(study._storage, optuna.storages._heartbeat.BaseHeartbeat)  # noqa: SLF001
    if native:
        with contextlib.suppress(Exception), warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            optuna.storages.fail_stale_trials(study)
    now = time.time()
    failed: list[int] = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        worker = t.user_attrs.get(_ATTR_WORKER)
        if isinstance(worker, dict) and _same_host(worker):
            dead = not _process_alive(worker)
        elif native:
            dead = False  # left to the database heartbeat
        else:
            beat = t.user_attrs.get(_ATTR_HEARTBEAT)
            if beat is None and t.datetime_start is not None:
                beat = t.datetime_start.timestamp()
            dead = beat is not None and now - float(beat) > grace_period
        if dead:
            try:
                study.tell(t.number, state=TrialState.FAIL, skip_if_finished=True)
            except Exception:  # another worker failed it first
                continue
            failed.append(t.number)
    return failed


class _Heartbeat:
    """Refreshes a trial's heartbeat user attribute from a daemon thread."""

    def __init__(self, trial: Trial, interval: float):
        self._trial = trial
        self._interval = interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="phri-heartbeat")

    def _run(self) -> None:
        while not self._stop.wait(self._interval):
            with contextlib.suppress(Exception):  # storage hiccup: next beat retries
                self._trial.set_user_attr(_ATTR_HEARTBEAT, time.time())

    def __enter__(self) -> _Heartbeat:
        self._trial.set_user_attr(_ATTR_HEARTBEAT, time.time())
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


# --------------------------------------------------------------------------------------
# Sampler


class _TrialSeededTPE(BaseSampler):
    """TPE whose random stream is seeded by (seed, trial number).

    A single worker is reproducible for a given seed, and workers that start with the same
    seed still draw different start-up configurations (each trial has its own number).
    """

    def __init__(self, seed: int, n_startup_trials: int = 10):
        self._seed = seed
        self._n_startup = n_startup_trials
        self._cache: dict[int, TPESampler] = {}

    def _for(self, trial: FrozenTrial) -> TPESampler:
        s = self._cache.get(trial.number)
        if s is None:
            s = TPESampler(
                seed=(self._seed * 1_000_003 + trial.number) % 2**32,
                n_startup_trials=self._n_startup,
                multivariate=False,
            )
            self._cache = {trial.number: s}  # keep only the current trial's sampler
        return s

    def infer_relative_search_space(
        self, study: Study, trial: FrozenTrial
    ) -> dict[str, BaseDistribution]:
        """See :meth:`optuna.samplers.BaseSampler.infer_relative_search_space`."""
        return self._for(trial).infer_relative_search_space(study, trial)

    def sample_relative(
        self, study: Study, trial: FrozenTrial, search_space: dict[str, BaseDistribution]
    ) -> dict[str, Any]:
        """See :meth:`optuna.samplers.BaseSampler.sample_relative`."""
        return self._for(trial).sample_relative(study, trial, search_space)

    def sample_independent(
        self,
        study: Study,
        trial: FrozenTrial,
        param_name: str,
        param_distribution: BaseDistribution,
    ) -> Any:
        """See :meth:`optuna.samplers.BaseSampler.sample_independent`."""
        return self._for(trial).sample_independent(study, trial, param_name, param_distribution)

    def before_trial(self, study: Study, trial: FrozenTrial) -> None:
        """See :meth:`optuna.samplers.BaseSampler.before_trial`."""
        self._for(trial).before_trial(study, trial)

    def after_trial(
        self,
        study: Study,
        trial: FrozenTrial,
        state: TrialState,
        values: Sequence[float] | None,
    ) -> None:
        """See :meth:`optuna.samplers.BaseSampler.after_trial`."""
        self._for(trial).after_trial(study, trial, state, values)


# --------------------------------------------------------------------------------------
# Search space <-> configs


class Trainer(Protocol):
    """What :func:`tune` calls to train one trial (``train_model`` by default)."""

    def __call__(
        self,
        train_episodes: Sequence[Episode],
        val_episodes: Sequence[Episode],
        *,
        model_config: ModelConfig,
        train_config: TrainConfig,
        layout: FeatureLayout,
        on_epoch: Callable[[Any], None] | None = None,
    ) -> TrainResult:
        """Train and return the best-validation model with its per-epoch history."""
        ...


#: Config fields the search overrides: trial parameter -> (table, field).
_TUNED: dict[str, tuple[str, str]] = {
    "lr": ("train", "lr"),
    "lr_final_factor": ("train", "lr_final_factor"),
    "lr_decay_epochs": ("train", "lr_decay_epochs"),
    "optimizer": ("train", "optimizer"),
    "hidden": ("model", "hidden"),
    "layers": ("model", "layers"),
}


def _effective_space(space: SearchSpace, epochs: int) -> dict[str, list[Any]]:
    """The ranges actually sampled: decay epochs are clipped to the preset's epochs."""
    d = space.to_dict()
    lo, hi = (int(v) for v in space.decay_epochs)
    d["decay_epochs"] = [min(lo, epochs), min(hi, epochs)]
    d["layers"] = [int(v) for v in space.layers]
    return d


def _suggest(trial: Trial, space: dict[str, list[Any]]) -> dict[str, Any]:
    return {
        "lr": trial.suggest_float("lr", space["lr"][0], space["lr"][1], log=True),
        "lr_final_factor": trial.suggest_float(
            "lr_final_factor", space["lr_final_factor"][0], space["lr_final_factor"][1], log=True
        ),
        "lr_decay_epochs": trial.suggest_int(
            "lr_decay_epochs", space["decay_epochs"][0], space["decay_epochs"][1]
        ),
        "optimizer": trial.suggest_categorical("optimizer", list(space["optimizers"])),
        "hidden": trial.suggest_categorical("hidden", [int(h) for h in space["hidden"]]),
        "layers": trial.suggest_int("layers", space["layers"][0], space["layers"][1]),
    }


def configs_from_params(
    params: dict[str, Any], model_config: ModelConfig, train_config: TrainConfig
) -> tuple[ModelConfig, TrainConfig]:
    """Apply a trial's parameters to the base configs.

    Args:
        params: Trial parameters (``lr``, ``lr_final_factor``, ``lr_decay_epochs``,
            ``optimizer``, ``hidden``, ``layers``); missing ones keep the base value.
        model_config: Base architecture.
        train_config: Base optimisation settings.

    Returns:
        The (model, train) configs the trial trains with.

    Raises:
        ValueError: An unknown parameter name or a value the configs reject.
    """
    unknown = sorted(set(params) - set(_TUNED))
    if unknown:
        raise ValueError(f"unknown trial parameter(s) {unknown}; known: {sorted(_TUNED)}")
    changes: dict[str, dict[str, Any]] = {"model": {}, "train": {}}
    for name, value in params.items():
        table, key = _TUNED[name]
        changes[table][key] = value
    return (
        dataclasses.replace(model_config, **changes["model"]),
        dataclasses.replace(train_config, **changes["train"]),
    )


def _data_signature(episodes: Sequence[Episode], idx: np.ndarray) -> list[list[Any]]:
    out = []
    for i in idx:
        ep = episodes[int(i)]
        h = hashlib.sha256()
        for name in ("t", "x", "xd", "u_h", "x_ref_r"):
            h.update(np.ascontiguousarray(getattr(ep, name), dtype=np.float64).tobytes())
        out.append([ep.meta.episode_id, len(ep), h.hexdigest()[:16]])
    return out


def _signature(
    space: dict[str, list[Any]],
    model_config: ModelConfig,
    train_config: TrainConfig,
    layout: FeatureLayout,
    episodes: Sequence[Episode],
    train_idx: np.ndarray,
    val_idx: np.ndarray,
) -> dict[str, Any]:
    sig = {
        "version": SIGNATURE_VERSION,
        "objective": "val_e_rms_mm",
        "val_horizon": train_config.val_horizon or layout.horizon,
        "space": space,
        "base": {"model": model_config.to_dict(), "train": train_config.to_dict()},
        "layout": layout.to_dict(),
        "train_episodes": _data_signature(episodes, train_idx),
        "val_episodes": _data_signature(episodes, val_idx),
    }
    # Round-trip through JSON so it compares equal to what the storage gives back.
    return dict(json.loads(json.dumps(sig)))


def _comparable(sig: dict[str, Any]) -> dict[str, Any]:
    """The signature without the base values the search overrides anyway."""
    out = json.loads(json.dumps(sig))
    for table, key in _TUNED.values():
        out.get("base", {}).get(table, {}).pop(key, None)
    return dict(out)


def _differences(stored: Any, mine: Any, prefix: str = "") -> list[str]:
    if isinstance(stored, dict) and isinstance(mine, dict):
        out: list[str] = []
        for k in sorted(set(stored) | set(mine)):
            out += _differences(stored.get(k), mine.get(k), f"{prefix}.{k}" if prefix else k)
        return out
    if stored != mine:
        return [
            f"{prefix}: study has {json.dumps(stored)[:120]}, this worker {json.dumps(mine)[:120]}"
        ]
    return []


# --------------------------------------------------------------------------------------
# Study


def _join_study(
    handle: _StorageHandle,
    study_name: str,
    signature: dict[str, Any],
    sampler: BaseSampler,
    pruner: optuna.pruners.BasePruner,
) -> Study:
    try:
        study = optuna.create_study(
            storage=handle.storage,
            study_name=study_name,
            direction="minimize",
            sampler=sampler,
            pruner=pruner,
        )
        study.set_user_attr(_ATTR_SIGNATURE, signature)
        return study
    except optuna.exceptions.DuplicatedStudyError:
        study = optuna.load_study(
            study_name=study_name, storage=handle.storage, sampler=sampler, pruner=pruner
        )
    if study._is_multi_objective() or study.direction != StudyDirection.MINIMIZE:  # noqa: SLF001
        raise TuneError(
            f"study {study_name!r} in {handle.where}: is not a single-objective minimisation "
            "study; it was not created by phri-intent tune, pick another study name"
        )
    stored = study.user_attrs.get(_ATTR_SIGNATURE)
    for _ in range(50):  # the creator sets the signature right after creating the study
        if stored is not None:
            break
        time.sleep(0.1)
        stored = study.user_attrs.get(_ATTR_SIGNATURE)
    if stored is None:
        if study.get_trials(deepcopy=False):
            raise TuneError(
                f"study {study_name!r} in {handle.where}: has trials but no phri-intent search "
                "signature; it was not created by phri-intent tune, pick another study name"
            )
        study.set_user_attr(_ATTR_SIGNATURE, signature)
        return study
    diffs = _differences(_comparable(stored), _comparable(signature))
    if diffs:
        raise TuneError(
            f"study {study_name!r} in {handle.where} was created with a different search "
            f"(search space, base preset, layout or data); differences: {'; '.join(diffs[:6])}"
            + (f"; and {len(diffs) - 6} more" if len(diffs) > 6 else "")
            + ". Use a new --study name, or the same data and settings as the study."
        )
    return study


def _counts(study: Study) -> dict[str, int]:
    counts = {s.name: 0 for s in TrialState}
    for t in study.get_trials(deepcopy=False):
        counts[t.state.name] += 1
    return counts


def tune(
    episodes: Sequence[Episode],
    *,
    n_trials: int,
    storage: str | None,
    study_name: str,
    timeout: float | None = None,
    base_preset: str | Path = "quick",
    seed: int = 0,
    config: TuneConfig | None = None,
    layout: FeatureLayout | None = None,
    trainer: Trainer | None = None,
) -> Study:
    """Run one search worker until the study holds ``n_trials`` finished trials.

    Start the same call in several processes or on several machines (same storage, study
    name, data and settings) to share the work. Trials killed with their worker are failed
    by the next worker and do not count; pruned trials count.

    Args:
        episodes: All episodes of the search; they are split by episode into training and
            validation (``config.val_fraction``, ``config.split_seed``). Hold test
            episodes out before calling.
        n_trials: Total finished (complete or pruned) trials the *study* should reach,
            counting those of earlier runs and of other workers.
        storage: Database URL or journal file path (see :func:`open_storage`); None:
            :data:`DEFAULT_STORAGE` in the working directory.
        study_name: Name of the study to create or join.
        timeout: Seconds after which this worker starts no new trial (a running trial is
            finished first); None: no limit.
        base_preset: Preset name or TOML file giving every setting that is not searched.
        seed: Seed of the sampler; trial ``n`` draws from ``(seed, n)``.
        config: Search space, split, pruning and heartbeat settings.
        layout: Feature layout (default: :class:`FeatureLayout` with the episodes' dof).
        trainer: Training function (default :func:`phri_intent.predict.train.train_model`);
            tests pass a fake one.

    Returns:
        The study (``study.best_trial`` is the best complete trial so far).

    Raises:
        TuneError: Storage unreachable, study mismatch, too few or too short episodes.
        ValueError: Bad ``n_trials``, ``timeout`` or preset.
    """
    if isinstance(n_trials, bool) or not isinstance(n_trials, int) or n_trials < 1:
        raise ValueError(f"n_trials must be an integer >= 1, got {n_trials!r}")
    if timeout is not None and not timeout > 0:
        raise ValueError(f"timeout must be positive (s) or None, got {timeout!r}")
    if not isinstance(study_name, str) or not study_name.strip():
        raise ValueError(f"study_name must be a non-empty string, got {study_name!r}")
    cfg = config if config is not None else TuneConfig()
    train_fn: Trainer = trainer if trainer is not None else train_model
    eps = list(episodes)
    if len(eps) < 2:
        raise TuneError(
            f"tuning needs >= 2 episodes (training and validation are split by episode), "
            f"got {len(eps)}"
        )
    layout = layout or FeatureLayout(dof=eps[0].dof)
    base_model, base_train = load_preset(base_preset)
    train_idx, val_idx, _ = split_by_episode(
        len(eps), val_fraction=cfg.val_fraction, seed=cfg.split_seed
    )
    if val_idx.size == 0:
        raise TuneError(
            f"no validation episode from {len(eps)} episodes at val_fraction={cfg.val_fraction}"
        )
    need = layout.window + layout.horizon
    short = [eps[int(i)].meta.episode_id for i in val_idx if len(eps[int(i)]) < need]
    if short:
        raise TuneError(
            f"validation episode(s) {short} are shorter than k + N = {need} samples; "
            "they would give no validation window"
        )
    train_eps = [eps[int(i)] for i in train_idx]
    val_eps = [eps[int(i)] for i in val_idx]
    space = _effective_space(cfg.space, base_train.epochs)
    signature = _signature(space, base_model, base_train, layout, eps, train_idx, val_idx)

    handle = _open(storage, cfg.heartbeat_interval, cfg.grace_period, cfg.connect_timeout)
    sampler = _TrialSeededTPE(seed, cfg.sampler_startup_trials)
    pruner = optuna.pruners.MedianPruner(
        n_startup_trials=cfg.pruner_startup_trials, n_warmup_steps=cfg.pruner_warmup_epochs
    )
    study = _join_study(handle, study_name, signature, sampler, pruner)
    me = _worker_identity()
    own_heartbeat = handle.kind == "journal"

    def objective(trial: Trial) -> float:
        trial.set_user_attr(_ATTR_WORKER, me)
        params = _suggest(trial, space)
        model_config, train_config = configs_from_params(params, base_model, base_train)
        best = math.inf

        def on_epoch(stats: Any) -> None:
            nonlocal best
            if stats.epoch == 0:
                return  # the untrained model: the same for every trial
            value = float(stats.val_e_rms_mm)
            if not math.isfinite(value):
                trial.set_user_attr("diverged_at_epoch", int(stats.epoch))
                raise optuna.TrialPruned(f"validation e_RMS is {value} at epoch {stats.epoch}")
            best = min(best, value)
            trial.report(best, step=int(stats.epoch))
            if trial.should_prune():
                raise optuna.TrialPruned(
                    f"pruned at epoch {stats.epoch}: best e_RMS so far {best:.4f} mm"
                )

        beat = _Heartbeat(trial, cfg.heartbeat_interval) if own_heartbeat else None
        with beat if beat is not None else contextlib.nullcontext():
            result = train_fn(
                train_eps,
                val_eps,
                model_config=model_config,
                train_config=train_config,
                layout=layout,
                on_epoch=on_epoch,
            )
        value, best_epoch = _objective_value(result)
        trial.set_user_attr("best_epoch", best_epoch)
        trial.set_user_attr("train_wall_s", float(getattr(result, "wall_s", 0.0)))
        return value

    deadline = None if timeout is None else time.monotonic() + float(timeout)
    while deadline is None or time.monotonic() < deadline:
        fail_dead_trials(study, grace_period=cfg.grace_period)
        with _claim_lock(handle, study_name):
            if not _claim(study, n_trials, me):
                break
        study.optimize(objective, n_trials=1)
    return study


def _claim(study: Study, n_trials: int, me: dict[str, Any]) -> bool:
    """Reserve one trial of the budget as a WAITING trial (call under the claim lock).

    Returns:
        False when the study's budget is used up.
    """
    live = study.get_trials(
        deepcopy=False,
        states=(TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING, TrialState.WAITING),
    )
    for t in live:
        # A reservation whose worker died before it started the trial: take it over.
        claim = t.user_attrs.get(_ATTR_WORKER)
        if t.state == TrialState.WAITING and isinstance(claim, dict) and _same_host(claim):
            if not _process_alive(claim):
                study._storage.set_trial_user_attr(t._trial_id, _ATTR_WORKER, me)  # noqa: SLF001
                return True
    if len(live) >= n_trials:
        return False
    study.enqueue_trial({}, user_attrs={_ATTR_WORKER: me})
    return True


def _objective_value(result: TrainResult) -> tuple[float, int]:
    """The validation e_RMS (mm) of the epoch whose weights the trainer returned.

    ``train_model`` keeps the best validation epoch, so this is the minimum over epochs
    (epoch 0, the untrained model, included): exactly the error of the model that
    ``train --config`` with the trial's settings would save.
    """
    by_epoch = {int(s.epoch): float(s.val_e_rms_mm) for s in result.history}
    if result.best_epoch not in by_epoch:
        raise TuneError(
            f"trainer returned best_epoch={result.best_epoch} absent from its history "
            f"(epochs {sorted(by_epoch)})"
        )
    value = by_epoch[result.best_epoch]
    if not math.isfinite(value):
        raise optuna.TrialPruned(f"validation e_RMS of the kept epoch is {value}")
    return value, int(result.best_epoch)


# --------------------------------------------------------------------------------------
# Results


def load_tuned_study(storage: str | None, study_name: str) -> Study:
    """Open an existing study made by :func:`tune`.

    Raises:
        TuneError: Storage unreachable, no such study (the message lists the studies
            there) or a study not made by :func:`tune`.
    """
    handle = _open(storage, 30, 120, 10)
    try:
        study = optuna.load_study(study_name=study_name, storage=handle.storage)
    except KeyError:
        names = optuna.get_all_study_names(handle.storage)
        raise TuneError(
            f"no study named {study_name!r} in {handle.where}; studies there: "
            f"{names if names else 'none'}"
        ) from None
    if _ATTR_SIGNATURE not in study.user_attrs:
        raise TuneError(
            f"study {study_name!r} in {handle.where} was not made by phri-intent tune "
            "(no search signature)"
        )
    return study


def best_config(
    storage: str | None, study_name: str
) -> tuple[ModelConfig, TrainConfig, FrozenTrial]:
    """The configs of the study's best complete trial.

    The base configs are rebuilt from the study itself (stored with the search), so this
    needs neither the data nor the preset file.

    Returns:
        (model config, train config, best trial).

    Raises:
        TuneError: No such study, or no complete trial yet (the message gives the trial
            counts per state).
    """
    study = load_tuned_study(storage, study_name)
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if not complete:
        counts = {k: v for k, v in _counts(study).items() if v}
        raise TuneError(
            f"study {study_name!r} has no complete trial yet (trials by state: "
            f"{counts if counts else 'none'}); run `phri-intent tune` until one finishes"
        )
    best = study.best_trial
    base = study.user_attrs[_ATTR_SIGNATURE]["base"]
    model = ModelConfig.from_dict(base["model"], where=f"study {study_name!r} base [model]")
    train = TrainConfig.from_dict(base["train"], where=f"study {study_name!r} base [train]")
    model, train = configs_from_params(dict(best.params), model, train)
    return model, train, best


def _toml_value(v: Any, where: str) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return (
            repr(v)
            if math.isfinite(v)
            else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
        )
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x, where) for x in v) + "]"
    raise TuneError(f"{where}: cannot write {type(v).__name__} value {v!r} to TOML")


def config_toml(model: ModelConfig, train: TrainConfig, *, header: Sequence[str] = ()) -> str:
    """A preset file's text: ``[model]`` and ``[train]`` tables readable by ``load_preset``.

    Args:
        model: Architecture.
        train: Optimisation settings.
        header: Comment lines put at the top.
    """
    lines = [f"# {h}" for h in header]
    for table, d in (("model", model.to_dict()), ("train", train.to_dict())):
        lines += ["", f"[{table}]"]
        for k, v in d.items():
            if v is None:
                continue  # TOML has no null: leave the field at its default
            lines.append(f"{k} = {_toml_value(v, f'[{table}] {k}')}")
    return "\n".join(lines).lstrip("\n") + "\n"


def write_best_config(
    storage: str | None, study_name: str, out: str | Path, *, overwrite: bool = False
) -> Path:
    """Write the best trial's configs as a TOML preset (``train --config OUT`` reads it).

    Args:
        storage: Database URL or journal file path.
        study_name: Study made by :func:`tune`.
        out: File to write (its folder must exist).
        overwrite: Replace an existing file.

    Returns:
        The path written.

    Raises:
        TuneError: No such study, no complete trial, ``out`` exists (without
            ``overwrite``) or its folder is missing.
    """
    out = Path(out)
    if out.exists() and not overwrite:
        raise TuneError(f"{out} exists; pass overwrite=True (--force) to replace it")
    if not out.parent.is_dir():
        raise TuneError(f"cannot write {out}: folder {out.parent} does not exist")
    model, train, best = best_config(storage, study_name)
    where = _describe(storage)
    text = config_toml(
        model,
        train,
        header=(
            f"Best trial of study {study_name!r} in {where}",
            f"trial {best.number}: validation e_RMS {best.value:.4f} mm "
            f"(full horizon, mean over validation episodes), best epoch "
            f"{best.user_attrs.get('best_epoch', '?')}",
            "searched: " + ", ".join(f"{k}={v!r}" for k, v in sorted(best.params.items())),
        ),
    )
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, out)
    return out
