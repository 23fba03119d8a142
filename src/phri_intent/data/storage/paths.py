"""Output paths: the one check every writer goes through, and the atomic file write.

Only a regular file, or a folder the command owns, is ever replaced, and then atomically:
:func:`check_output_file` / :func:`check_output_folder` refuse anything else (a device
node, a FIFO, a socket, a symbolic link, a folder where a file is expected or the
reverse, a path under a file) with an :class:`OutputPathError` naming the path and what it
is. :func:`atomic_write` writes a file beside its target (``.<name>.tmp-<pid>-<hex>``),
fsyncs it and renames it into place, so a reader never sees half a file.

Every temporary carries its writer's pid. :func:`clean_stale_temporaries` removes, from one
folder, the ``.<name>.tmp-<pid>-*`` and ``.<name>.old-<pid>-*`` entries whose process no
longer runs, whatever their name; the checks above call it, so the next start of any
command writing into that folder cleans up after a writer killed with -9 (a dataset moved
aside by a kill between the two renames of an overwrite is put back first).
"""

from __future__ import annotations

import os
import re
import shutil
import stat
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

from phri_intent.data.storage.schema import is_dataset

#: A writer's temporary: ``.<name>.tmp-<pid>-<random>`` or ``.<name>.old-<pid>-<random>``.
TEMPORARY = re.compile(r"^\.(?P<name>.+)\.(?P<kind>tmp|old)-(?P<pid>\d+)-[A-Za-z0-9_]+$")


class OutputPathError(ValueError):
    """An output path that must not be written (the message names it and what it is)."""


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this machine (ours counts as running)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's live process
    except OverflowError:
        return False  # not a pid at all
    return True


def _kind_of(mode: int) -> str:
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _check_parents(path: Path, what: str) -> None:
    """The nearest existing ancestor of ``path`` must be a folder."""
    for parent in path.parents:
        try:
            st = parent.stat()  # follows links: a link to a folder is a folder
        except FileNotFoundError:
            continue
        except NotADirectoryError:
            continue  # an ancestor further up is a file: found on a later iteration
        except OSError as exc:
            raise OutputPathError(f"{what} {path}: cannot inspect {parent}: {exc}") from exc
        if not stat.S_ISDIR(st.st_mode):
            raise OutputPathError(
                f"{what} {path}: its parent {parent} is not a folder; cannot write under a file"
            )
        return


def _lstat(path: Path, what: str) -> os.stat_result | None:
    try:
        return os.lstat(path)
    except FileNotFoundError:
        return None
    except NotADirectoryError:
        _check_parents(path, what)
        raise OutputPathError(f"{what} {path}: a parent of it is not a folder") from None
    except OSError as exc:
        raise OutputPathError(f"{what} {path}: cannot inspect it: {exc}") from exc


def check_output_file(path: str | Path, *, what: str = "output", suffix: str | None = None) -> Path:
    """An output file path that may be (re)written, else :class:`OutputPathError`.

    Allowed: a missing path whose nearest existing ancestor is a folder, or an existing
    regular file. Refused: a folder, a symbolic link (even to a file: replacing it would
    cut the link, writing through it would write elsewhere), a device, a FIFO, a socket,
    a path under a file, or another suffix than ``suffix``. Stale temporaries of killed
    writers in its folder are removed (:func:`clean_stale_temporaries`).

    Args:
        path: The file to write.
        what: How the message names it (the CLI flag, e.g. ``--out``).
        suffix: Required suffix (e.g. ``.npz``), or None.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    out = Path(path)
    if suffix is not None and out.suffix != suffix:
        raise OutputPathError(f"{what} must end in {suffix}, got {out}")
    _check_output(out, what, folder=False)
    return out


def check_output_folder(path: str | Path, *, what: str = "output") -> Path:
    """An output folder path that may be created or written into, else :class:`OutputPathError`.

    Allowed: a missing path whose nearest existing ancestor is a folder, or an existing
    folder (whether it may be replaced is the caller's policy, e.g. ``--force``). Refused:
    a file, a symbolic link, a device, a FIFO, a socket, or a path under a file. Stale
    temporaries of killed writers beside it are removed (:func:`clean_stale_temporaries`).

    Args:
        path: The folder to write.
        what: How the message names it (the CLI flag, e.g. ``--out``).

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    out = Path(path)
    _check_output(out, what, folder=True)
    return out


def _check_output(out: Path, what: str, *, folder: bool) -> None:
    """What :func:`check_output_path` (a file) and :func:`check_output_folder` refuse."""
    _check_parents(out, what)
    st = _lstat(out, what)
    if st is not None:
        if stat.S_ISLNK(st.st_mode):
            action = "write through it" if folder else "replace it"
            raise OutputPathError(
                f"{what} {out} is a symbolic link (to {os.readlink(out)}); refusing to {action}: "
                f"give the real {'folder' if folder else 'file'}'s path"
            )
        if (stat.S_ISREG if folder else stat.S_ISDIR)(st.st_mode):
            other, expected = ("file", "a folder") if folder else ("folder", "a file path")
            raise OutputPathError(f"{what} {out} is an existing {other}; expected {expected}")
        if not (stat.S_ISDIR if folder else stat.S_ISREG)(st.st_mode):
            rule = (
                "expected a folder to write into"
                if folder
                else "only a regular file is ever replaced"
            )
            raise OutputPathError(f"{what} {out} is {_kind_of(st.st_mode)}; {rule}")
    clean_stale_temporaries(out.parent)


def clean_stale_temporaries(folder: str | Path) -> list[Path]:
    """Remove the temporaries that killed writers left in ``folder``, whatever their name.

    An entry ``.<name>.tmp-<pid>-*`` or ``.<name>.old-<pid>-*`` whose process no longer
    runs is removed, except that an ``.old`` dataset whose ``<name>`` is missing (a kill
    between the two renames of an overwrite) is renamed back to ``<name>``. Entries of
    live processes are left alone. A folder that does not exist has nothing to clean.

    Returns:
        The paths removed or restored, in name order.
    """
    folder = Path(folder)
    try:
        entries = sorted(folder.iterdir(), key=lambda p: p.name)
    except OSError:
        return []
    done: list[Path] = []
    # .old first: a dataset put back is then not mistaken for a missing one.
    for kind in ("old", "tmp"):
        for p in entries:
            m = TEMPORARY.match(p.name)
            if m is None or m["kind"] != kind or pid_alive(int(m["pid"])):
                continue
            target = folder / m["name"]
            try:
                if kind == "old" and not os.path.lexists(target) and is_dataset(p):
                    os.replace(p, target)
                elif p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p, ignore_errors=True)
                else:
                    p.unlink(missing_ok=True)
            except OSError:
                continue  # not ours to remove (permissions): leave it
            done.append(p)
    return done


def temporary_name(path: Path, kind: str = "tmp") -> Path:
    """A fresh temporary beside ``path``: ``.<name>.<kind>-<pid>-<hex>``."""
    return path.with_name(f".{path.name}.{kind}-{os.getpid()}-{uuid.uuid4().hex[:8]}")


def atomic_write(path: str | Path, write: Callable[[BinaryIO], None], *, what: str) -> Path:
    """Write a file atomically: ``write(fh)`` into a temporary beside it, fsync, rename.

    The target is checked first (:func:`check_output_file`): only a regular file is ever
    replaced. A failed or interrupted write leaves the previous file intact and no
    temporary (a kill -9 leaves one, removed by the next check in that folder).

    Args:
        path: The file to write (missing parent folders are created).
        write: Writes the content to the open binary file.
        what: How errors name the file (e.g. ``checkpoint``).

    Returns:
        ``path``.
    """
    out = check_output_file(path, what=what)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_name(out)
    try:
        with open(tmp, "xb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        check_output_file(out, what=what)  # nothing became a device or a link meanwhile
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return out


def atomic_write_text(path: str | Path, text: str, *, what: str) -> Path:
    """:func:`atomic_write` of UTF-8 text."""
    data = text.encode("utf-8")

    def write(fh: BinaryIO) -> None:
        fh.write(data)

    return atomic_write(path, write, what=what)
