"""Provenance of a measured record: what produced it, where and when.

Every ``bench/results/*.json`` is written by :func:`write_record`, which adds one header,
``provenance``: the commit the code was at (and whether the tree had uncommitted changes),
the date (UTC, ISO 8601), the machine (cores, CPU model, platform), the command line and
the versions of Python and of the packages that shape the figures. A docs page rendered
from a record can then always say what it shows.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import subprocess
import sys
from collections.abc import Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

#: Packages whose versions a record names (those absent are left out).
VERSION_PACKAGES = ("phri-intent", "numpy", "scipy", "torch", "onnxruntime", "osqp", "pyzmq")


def _git(args: Sequence[str], cwd: Path) -> str | None:
    try:
        out = subprocess.run(
            ["git", *args], cwd=cwd, capture_output=True, text=True, timeout=10, check=True
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def provenance(command: Sequence[str] | None = None) -> dict[str, Any]:
    """The header of a record: commit, date, machine, command and versions.

    Args:
        command: The command line that produced the record (default ``sys.argv``).

    Returns:
        A JSON-ready dict: ``commit`` (None outside a git checkout), ``dirty`` (uncommitted
        changes in the tree), ``date`` (UTC), ``machine`` (``cores``, ``cpu``, ``platform``),
        ``command`` and ``versions``.
    """
    here = Path(__file__).resolve().parent
    commit = _git(["rev-parse", "HEAD"], here)
    status = _git(["status", "--porcelain", "--untracked-files=no"], here)
    versions: dict[str, str] = {"python": platform.python_version()}
    for pkg in VERSION_PACKAGES:
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            continue
    argv = list(sys.argv if command is None else command)
    return {
        "commit": commit,
        "dirty": None if status is None else bool(status),
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "machine": {
            "cores": os.cpu_count(),
            "cpu": _cpu_model(),
            "platform": platform.platform(),
        },
        "command": " ".join(argv),
        "versions": versions,
    }


def with_provenance(
    record: Mapping[str, Any], command: Sequence[str] | None = None
) -> dict[str, Any]:
    """``record`` with the :func:`provenance` header first (an old header is replaced)."""
    body = {k: v for k, v in record.items() if k != "provenance"}
    return {"provenance": provenance(command), **body}


def write_record(
    path: str | Path, record: Mapping[str, Any], command: Sequence[str] | None = None
) -> dict[str, Any]:
    """Write a bench record as JSON with its provenance, atomically.

    Args:
        path: The JSON file to write (its folder is created).
        record: The measured figures (JSON-ready).
        command: The command line (default ``sys.argv``).

    Returns:
        What was written.
    """
    out = with_provenance(record, command)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    tmp.replace(p)
    return out
