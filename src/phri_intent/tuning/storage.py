"""Where a search's trials are stored: journal files and databases, claim locks, URLs.

A storage is a journal file (one machine, any file system, NFS too) or a database URL
(PostgreSQL for many machines; MySQL, SQLite). :func:`open_storage` opens either and
turns every way it can fail (unreachable server, missing driver, bad URL, missing
folder) into a :class:`TuneError` that says what to do; URLs are quoted with their
password masked. :func:`claim_lock` serialises "count the study's trials, then claim
one" across workers (a file lock next to a journal or SQLite file, an advisory lock on
PostgreSQL).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import importlib.util
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit, urlunsplit

import optuna
from optuna.storages import BaseStorage, JournalStorage, RDBStorage
from optuna.storages.journal import JournalFileBackend, JournalFileOpenLock

#: Storage used when none is given: a journal file in the working directory.
DEFAULT_STORAGE = "phri-tune.journal"

_RDB_SCHEMES = ("postgresql", "mysql", "sqlite", "mariadb", "oracle", "mssql")


class TuneError(RuntimeError):
    """A search cannot start or its result cannot be read.

    The message says why and what to do (unreachable storage, mismatching study, no
    finished trial, bad input).
    """


@dataclass(frozen=True, eq=False)
class StorageHandle:
    """An opened storage with what the coordination needs to know about it."""

    storage: BaseStorage
    kind: str  # "journal" or "rdb"
    where: str  # URL with the password masked, or the journal file path
    lock_path: Path | None  # file to flock while claiming a trial (journal, sqlite)
    rdb: RDBStorage | None  # for PostgreSQL advisory locks


def describe(storage: str | None) -> str:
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
    return open_handle(storage, heartbeat_interval, grace_period, connect_timeout).storage


def _spec(storage: str | None) -> str:
    """The storage spec without ``journal:`` (or ``journal://``), the default for None."""
    spec = DEFAULT_STORAGE if storage is None else str(storage).strip()
    if not spec:
        raise TuneError("storage: empty string; give a database URL or a journal file path")
    if spec.startswith("journal:"):
        spec = spec[len("journal:") :].removeprefix("//")
    return spec


def _rdb_scheme(spec: str) -> str:
    """The database scheme of the URL ``spec`` (``sqlite``, ...), else :class:`TuneError`."""
    scheme = urlsplit(spec).scheme.split("+")[0].lower()
    if scheme not in _RDB_SCHEMES:
        raise TuneError(
            f"storage {_mask_url(spec)!r}: unsupported scheme {scheme!r}; give a database URL "
            f"({', '.join(s + '://' for s in _RDB_SCHEMES)}) or a journal file path"
        )
    return scheme


def open_handle(
    storage: str | None, heartbeat_interval: int, grace_period: int, connect_timeout: int
) -> StorageHandle:
    """Open a storage as :func:`open_storage` does, with what the coordination needs."""
    spec = _spec(storage)
    if "://" not in spec:
        return _open_journal(Path(spec))
    scheme = _rdb_scheme(spec)
    return _open_rdb(spec, scheme, heartbeat_interval, grace_period, connect_timeout)


def check_spec(storage: str | None) -> None:
    """The checks of :func:`open_storage` that need no server and create nothing.

    An empty string, an unsupported URL scheme, a journal path that is a folder or whose
    folder is missing: checked before a search loads its data.

    Raises:
        TuneError: The message names the storage.
    """
    spec = _spec(storage)
    if "://" not in spec:
        path = Path(spec).expanduser()
        if path.is_dir():
            raise TuneError(f"journal storage {str(path)!r} is a directory; expected a file path")
        if not path.parent.is_dir():
            raise TuneError(
                f"journal storage {str(path)!r}: folder {str(path.parent)!r} does not exist"
            )
        return
    _rdb_scheme(spec)


def check_readable(storage: str | None, study_name: str) -> None:
    """Refuse, creating nothing, a journal or SQLite file that does not exist.

    Opening a storage creates a missing journal (or SQLite) file; reading a result
    (``tune --best``) must not, so a mistyped ``--storage`` is refused instead of leaving an
    empty journal behind. Database servers are left to :func:`open_storage`.

    Raises:
        TuneError: The file is missing (names it and the study).
    """
    spec = DEFAULT_STORAGE if storage is None else str(storage).strip()
    if spec.startswith("journal:"):
        spec = spec[len("journal:") :].removeprefix("//")
    if "://" not in spec:
        path: Path | None = Path(spec).expanduser()
    elif urlsplit(spec).scheme.split("+")[0].lower() == "sqlite":
        db = urlsplit(spec).path.removeprefix("/")
        path = Path(db) if db and db != ":memory:" else None
    else:
        path = None
    if path is not None and not path.is_file():
        raise TuneError(
            f"no study named {study_name!r}: the storage {describe(storage)!r} does not exist "
            f"(no file {str(path)!r}); nothing was created. Run `phri-intent tune --storage "
            "... --study ...` first, or check --storage"
        )


def _open_journal(path: Path) -> StorageHandle:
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
        handle = StorageHandle(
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
) -> StorageHandle:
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
    import sqlalchemy.exc as sa_exc  # lazy, as in optuna: only database storages need it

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
    return StorageHandle(storage=rdb, kind="rdb", where=where, lock_path=lock_path, rdb=rdb)


def _first_line(exc: BaseException) -> str:
    lines = str(getattr(exc, "orig", None) or exc).strip().splitlines()
    return lines[0] if lines else type(exc).__name__


def _with_postgres_driver(url: str) -> str:
    """Name an installed driver in a bare ``postgresql://`` URL.

    SQLAlchemy 2.1 maps a bare ``postgresql://`` to psycopg 3, while the project's
    ``postgres`` extra installs psycopg2; use whichever is installed (psycopg 3 first).
    """
    for module, driver in (("psycopg", "psycopg"), ("psycopg2", "psycopg2")):
        if importlib.util.find_spec(module) is not None:
            return f"postgresql+{driver}" + url[len("postgresql") :]
    return url  # the ImportError below names the missing driver


@contextlib.contextmanager
def claim_lock(handle: StorageHandle, study_name: str) -> Iterator[None]:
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
        import sqlalchemy  # lazy, as in optuna: only database storages need it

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
