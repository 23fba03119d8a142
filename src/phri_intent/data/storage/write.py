"""Writing datasets atomically, and cleaning up after writers killed with -9.

:func:`save_dataset` writes into a hidden temporary sibling folder (``metadata.json``
last) and renames it into place, so an interrupted write never leaves a folder that looks
like a complete dataset. The temporaries are named after the writing process
(``.<name>.tmp-<pid>-*``, ``.<name>.old-<pid>-*``); a writer killed with -9 leaves them
behind, and the next :func:`save_dataset` into the same folder (or :func:`clean_stale`)
removes those whose process is gone, and puts back a previous dataset that was moved
aside when the kill came between the two renames of an overwrite.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import tempfile
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from phri_intent import __version__
from phri_intent.data.episode import ARRAY_FIELDS, Episode, axis_names
from phri_intent.data.storage.paths import (
    check_output_folder,
    clean_stale_temporaries,
    pid_alive,
)
from phri_intent.data.storage.schema import (
    EPISODES_FILE,
    FORMAT_NAME,
    METADATA_FILE,
    SCHEMA_VERSION,
    dataset_columns,
    field_columns,
    is_dataset,
)


def clean_stale(out_dir: str | Path) -> list[Path]:
    """Remove the temporaries that killed writers of ``out_dir`` left beside it.

    ``.<name>.tmp-<pid>-*`` and ``.<name>.old-<pid>-*`` folders whose process no longer runs
    (and such folders of the naming before the pid was added) are removed. When
    ``out_dir`` itself is missing but a complete ``.old`` copy exists (a kill between the
    two renames of an overwrite), that copy is renamed back to ``out_dir`` first. The
    stale temporaries of other names in the same folder go too
    (:func:`~phri_intent.data.storage.paths.clean_stale_temporaries`).

    Args:
        out_dir: The dataset folder.

    Returns:
        The paths removed (or restored), in name order.
    """
    out_dir = Path(out_dir)
    parent = out_dir.parent
    if not parent.is_dir():
        return []
    done = clean_stale_temporaries(parent)
    for kind in ("old", "tmp"):
        for p in sorted(parent.glob(f".{out_dir.name}.{kind}-*")):
            pid_text = p.name[len(f".{out_dir.name}.{kind}-") :].split("-", 1)[0]
            if pid_text.isdigit() and pid_alive(int(pid_text)):
                continue
            if kind == "old" and not out_dir.exists() and is_dataset(p):
                os.replace(p, out_dir)  # the kill came between the two renames: put it back
            elif p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
            else:
                p.unlink(missing_ok=True)
            done.append(p)
    return sorted(done, key=lambda p: p.name)


def _check_attachment_name(name: str) -> None:
    rel = Path(name)
    if (
        rel.is_absolute()
        or ".." in rel.parts
        or rel.suffix != ".npz"
        or rel.parts[0] in (EPISODES_FILE, METADATA_FILE)
    ):
        raise ValueError(
            f"save_dataset: attachment name {name!r} must be a relative path ending in .npz, "
            "inside the dataset folder"
        )


def _json_ready(value: Any, where: str) -> Any:
    """Check that ``value`` is plain JSON data, naming the first key that is not."""
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{where}: {value!r} cannot be stored in JSON; use None or a string")
        return value
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise ValueError(f"{where}: key {k!r} must be a string")
            out[k] = _json_ready(v, f"{where}.{k}")
        return out
    if isinstance(value, list | tuple):
        return [_json_ready(v, f"{where}[{i}]") for i, v in enumerate(value)]
    raise ValueError(
        f"{where}: {type(value).__name__} value {value!r} is not JSON data "
        "(use dict, list, str, int, float, bool or None)"
    )


def _fsync_file(path: Path) -> None:
    with open(path, "rb") as f:
        os.fsync(f.fileno())


def save_dataset(
    episodes: Sequence[Episode],
    out_dir: str | Path,
    *,
    overwrite: bool = False,
    extra_meta: Mapping[str, Any] | None = None,
    attachments: Mapping[str, Mapping[str, np.ndarray]] | None = None,
) -> Path:
    """Write episodes as a dataset folder, atomically.

    Stale temporaries of killed earlier writers are removed first (:func:`clean_stale`).

    Args:
        episodes: At least one episode; all of the same dof, with unique ids.
        out_dir: Dataset folder to create.
        overwrite: Replace an existing non-empty ``out_dir``. The old dataset stays in
            place until the new one is complete.
        extra_meta: Free JSON data stored under ``extra`` (e.g. the simulation config).
        attachments: Relative ``.npz`` paths inside ``out_dir`` (e.g.
            ``"forecasts/<id>.npz"``) -> their arrays, written by the same atomic rename,
            so they are there exactly when the episodes are.

    Returns:
        ``out_dir``.

    Raises:
        FileExistsError: ``out_dir`` exists, is not empty, and ``overwrite`` is False.
        OutputPathError: ``out_dir`` is a file, a link, a device, or under a file.
        ValueError: No episodes, mixed dof, duplicate ids, or ``extra_meta`` not JSON data.
    """
    out_dir = Path(out_dir)
    if not episodes:
        raise ValueError("save_dataset: no episodes to write")
    dof = episodes[0].dof
    ids: set[str] = set()
    for ep in episodes:
        if ep.dof != dof:
            raise ValueError(
                f"save_dataset: episode {ep.meta.episode_id!r} has {ep.dof} DoF, the first "
                f"episode {episodes[0].meta.episode_id!r} has {dof}; a dataset has one dof"
            )
        if ep.meta.episode_id in ids:
            raise ValueError(f"save_dataset: episode id {ep.meta.episode_id!r} appears twice")
        ids.add(ep.meta.episode_id)
    extra = _json_ready(dict(extra_meta or {}), "extra_meta")
    for name in attachments or {}:
        _check_attachment_name(name)
    check_output_folder(out_dir, what="dataset folder")
    clean_stale(out_dir)
    if out_dir.exists():
        if any(out_dir.iterdir()) and not overwrite:
            raise FileExistsError(
                f"{out_dir}: exists and is not empty; pass overwrite=True to replace it"
            )

    columns = dataset_columns(dof)
    data: dict[str, pa.Array] = {}
    lengths = [len(ep) for ep in episodes]
    codes = np.repeat(np.arange(len(episodes), dtype=np.int32), lengths)
    data["episode"] = pa.DictionaryArray.from_arrays(
        pa.array(codes), pa.array([ep.meta.episode_id for ep in episodes], type=pa.string())
    )
    data["t_s"] = pa.array(np.concatenate([ep.t for ep in episodes]), type=pa.float64())
    for field, _ in ARRAY_FIELDS:
        stacked = np.concatenate([getattr(ep, field) for ep in episodes], axis=0)  # (R, dof)
        for j, (name, _unit) in enumerate(field_columns(field, dof)):
            data[name] = pa.array(np.ascontiguousarray(stacked[:, j]), type=pa.float64())
    table = pa.table(data)
    metadata = {
        "format": FORMAT_NAME,
        "schema_version": SCHEMA_VERSION,
        "written_by": f"phri-intent {__version__}",
        "dof": dof,
        "axes": list(axis_names(dof)),
        "columns": columns,
        "n_samples": int(sum(lengths)),
        "episodes": [
            {"meta": _json_ready(dataclasses.asdict(ep.meta), "meta"), "n_samples": n}
            for ep, n in zip(episodes, lengths, strict=True)
        ],
        "extra": extra,
    }

    parent = out_dir.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-{os.getpid()}-", dir=parent))
    try:
        pq.write_table(table, tmp / EPISODES_FILE)
        _fsync_file(tmp / EPISODES_FILE)
        for name, arrays in (attachments or {}).items():
            target = tmp / name
            target.parent.mkdir(parents=True, exist_ok=True)
            with open(target, "wb") as fh:
                np.savez(fh, **arrays)  # type: ignore[arg-type]
            _fsync_file(target)
        _write_metadata(tmp / METADATA_FILE, metadata)  # last: its presence marks completion
        if out_dir.exists():
            old = parent / f".{out_dir.name}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}"
            os.replace(out_dir, old)
            try:
                os.replace(tmp, out_dir)
            except BaseException:
                os.replace(old, out_dir)
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir


def _write_metadata(path: Path, metadata: Mapping[str, Any]) -> None:
    with open(path, "w", encoding="utf-8") as f:
        json.dump(metadata, f, indent=2)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
