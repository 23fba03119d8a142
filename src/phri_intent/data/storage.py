"""The project's dataset format: a folder with ``episodes.parquet`` and ``metadata.json``.

``episodes.parquet`` has one row per sample. Its columns carry their unit in their name:

- ``episode``: the episode id (string),
- ``t_s``: time (s),
- one column per field and axis, ``<field>_<axis>_<unit>``, except positions, which are
  just ``<axis>_<unit>`` (as in :attr:`FeatureLayout.names`). For 2 DoF:
  ``x_m, y_m, xd_x_mps, xd_y_mps, u_h_x_N, u_h_y_N, u_r_x_N, u_r_y_N, x_ref_r_x_m, ...,
  x_ref_h_y_m``. Rotational axes (``roll``, ``pitch``, ``yaw``) use ``rad``, ``radps``
  and ``Nm`` (e.g. ``roll_rad``, ``xd_yaw_radps``, ``u_h_roll_Nm``).

Every numeric column is float64, so a round trip is bit-exact (NaN included).
``metadata.json`` holds the schema version, dof, axes, each column's unit, every episode's
:class:`EpisodeMeta` and sample count, and a free ``extra`` dict (e.g. the simulation
config).

Writes are atomic: :func:`save_dataset` writes into a hidden temporary sibling folder
(``metadata.json`` last) and renames it into place, so an interrupted write never leaves
a folder that looks like a complete dataset. The temporaries are named after the writing
process (``.<name>.tmp-<pid>-*``, ``.<name>.old-<pid>-*``); a writer killed with -9 leaves
them behind, and the next :func:`save_dataset` into the same folder (or
:func:`clean_stale`) removes those whose process is gone, and puts back a previous dataset
that was moved aside when the kill came between the two renames of an overwrite.

Files that must stay consistent with the episodes (e.g. the forecasts a server sent) can be
written inside the dataset folder by the same atomic rename (``attachments``).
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
import pyarrow.compute as pc
import pyarrow.parquet as pq

from phri_intent import __version__
from phri_intent.data.episode import ARRAY_FIELDS, Episode, EpisodeError, EpisodeMeta, axis_names

SCHEMA_VERSION = 1
FORMAT_NAME = "phri-intent-dataset"
EPISODES_FILE = "episodes.parquet"
METADATA_FILE = "metadata.json"

_ROTATIONAL = ("roll", "pitch", "yaw")
#: Unit of each field for (translational, rotational) axes: (column suffix, unit text).
_UNITS: dict[str, tuple[tuple[str, str], tuple[str, str]]] = {
    "x": (("m", "m"), ("rad", "rad")),
    "xd": (("mps", "m/s"), ("radps", "rad/s")),
    "u_h": (("N", "N"), ("Nm", "N m")),
    "u_r": (("N", "N"), ("Nm", "N m")),
    "x_ref_r": (("m", "m"), ("rad", "rad")),
    "x_ref_h": (("m", "m"), ("rad", "rad")),
}


class DatasetError(ValueError):
    """A dataset folder is missing, incomplete or does not match the schema."""


def field_columns(field: str, dof: int) -> list[tuple[str, str]]:
    """Column names and units of one episode field, one per axis.

    Args:
        field: An episode array field (``x``, ``xd``, ``u_h``, ``u_r``, ``x_ref_r``,
            ``x_ref_h``).
        dof: Degrees of freedom.

    Returns:
        ``[(column, unit), ...]``, e.g. ``[("xd_x_mps", "m/s"), ("xd_y_mps", "m/s")]``.
    """
    if field not in _UNITS:
        raise KeyError(f"unknown episode field {field!r}; allowed: {sorted(_UNITS)}")
    out = []
    for axis in axis_names(dof):
        suffix, unit = _UNITS[field][1 if axis in _ROTATIONAL else 0]
        name = f"{axis}_{suffix}" if field == "x" else f"{field}_{axis}_{suffix}"
        out.append((name, unit))
    return out


def dataset_columns(dof: int) -> dict[str, str]:
    """Every column of ``episodes.parquet`` for ``dof``, in order, with its unit."""
    cols = {"episode": "", "t_s": "s"}
    for field, _ in ARRAY_FIELDS:
        cols.update(field_columns(field, dof))
    return cols


def is_dataset(path: str | Path) -> bool:
    """True when ``path`` is a folder holding ``metadata.json`` (a dataset, maybe broken)."""
    path = Path(path)
    return path.is_dir() and (path / METADATA_FILE).is_file()


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's live process
    return True


def clean_stale(out_dir: str | Path) -> list[Path]:
    """Remove the temporaries that killed writers of ``out_dir`` left beside it.

    ``.<name>.tmp-<pid>-*`` and ``.<name>.old-<pid>-*`` folders whose process no longer runs
    (and such folders of the naming before the pid was added) are removed. When
    ``out_dir`` itself is missing but a complete ``.old`` copy exists (a kill between the
    two renames of an overwrite), that copy is renamed back to ``out_dir`` first.

    Args:
        out_dir: The dataset folder.

    Returns:
        The paths removed (or restored), in name order.
    """
    out_dir = Path(out_dir)
    parent = out_dir.parent
    if not parent.is_dir():
        return []
    done: list[Path] = []
    for kind in ("old", "tmp"):
        for p in sorted(parent.glob(f".{out_dir.name}.{kind}-*")):
            pid_text = p.name[len(f".{out_dir.name}.{kind}-") :].split("-", 1)[0]
            if pid_text.isdigit() and _pid_alive(int(pid_text)):
                continue
            if kind == "old" and not out_dir.exists() and is_dataset(p):
                os.replace(p, out_dir)  # the kill came between the two renames: put it back
            elif p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
            else:
                p.unlink(missing_ok=True)
            done.append(p)
    return done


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
    clean_stale(out_dir)
    if out_dir.exists():
        if not out_dir.is_dir():
            raise FileExistsError(f"{out_dir}: exists and is not a folder")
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


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The validated ``metadata.json`` of a dataset folder.

    Raises:
        DatasetError: The file is missing, not JSON, of another format or schema version,
            or a required key is missing or of the wrong type (the message names it).
    """
    path = Path(path)
    meta_path = path / METADATA_FILE
    if not path.is_dir():
        raise DatasetError(f"{path}: not a dataset folder (does not exist or is not a folder)")
    if not meta_path.is_file():
        raise DatasetError(f"{meta_path}: missing; {path} is not a (complete) dataset folder")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetError(f"{meta_path}: not valid JSON: {e}") from e
    if not isinstance(meta, dict):
        raise DatasetError(f"{meta_path}: expected a JSON object, got {type(meta).__name__}")
    if meta.get("format") != FORMAT_NAME:
        raise DatasetError(
            f"{meta_path}: key 'format' is {meta.get('format')!r}, expected {FORMAT_NAME!r}"
        )
    version = meta.get("schema_version")
    if version != SCHEMA_VERSION:
        newer = isinstance(version, int) and version > SCHEMA_VERSION
        raise DatasetError(
            f"{meta_path}: schema_version {version!r} is not supported (expected "
            f"{SCHEMA_VERSION})" + ("; it was written by a newer phri-intent" if newer else "")
        )
    expected_types: dict[str, type | tuple[type, ...]] = {
        "dof": int,
        "columns": dict,
        "episodes": list,
        "extra": dict,
        "n_samples": int,
    }
    for key, typ in expected_types.items():
        if key not in meta:
            raise DatasetError(f"{meta_path}: missing key {key!r}")
        if not isinstance(meta[key], typ) or isinstance(meta[key], bool):
            raise DatasetError(
                f"{meta_path}: key {key!r} must be {getattr(typ, '__name__', typ)}, got "
                f"{meta[key]!r}"
            )
    try:
        axis_names(meta["dof"])
    except ValueError as e:
        raise DatasetError(f"{meta_path}: key 'dof': {e}") from e
    expected_cols = dataset_columns(meta["dof"])
    if meta["columns"] != expected_cols:
        raise DatasetError(
            f"{meta_path}: key 'columns' is {meta['columns']!r}, expected {expected_cols!r} "
            f"for dof = {meta['dof']}"
        )
    meta_fields = {f.name for f in dataclasses.fields(EpisodeMeta)}
    for i, entry in enumerate(meta["episodes"]):
        where = f"{meta_path}: episodes[{i}]"
        if not isinstance(entry, dict) or set(entry) != {"meta", "n_samples"}:
            raise DatasetError(f"{where} must be an object with keys 'meta' and 'n_samples'")
        m, n = entry["meta"], entry["n_samples"]
        if not isinstance(n, int) or isinstance(n, bool) or n < 2:
            raise DatasetError(f"{where}.n_samples must be an integer >= 2, got {n!r}")
        if not isinstance(m, dict) or not isinstance(m.get("episode_id"), str):
            raise DatasetError(f"{where}.meta must be an object with a string 'episode_id'")
        unknown = sorted(set(m) - meta_fields)
        if unknown:
            raise DatasetError(
                f"{where}.meta has unknown keys {unknown}; allowed: {sorted(meta_fields)}"
            )
    return meta


def load_dataset(path: str | Path) -> list[Episode]:
    """Read a dataset folder written by :func:`save_dataset`.

    The episodes come back in the order they were saved, with their stored metadata
    unchanged (``source`` and ``path`` stay as recorded).

    Raises:
        DatasetError: A file is missing or malformed, a column is missing, unexpected or of
            the wrong dtype, or rows and metadata disagree; the message names the file,
            the column or episode, and what was expected.
    """
    path = Path(path)
    meta = read_metadata(path)
    pq_path = path / EPISODES_FILE
    if not pq_path.is_file():
        raise DatasetError(f"{pq_path}: missing; the dataset folder {path} is incomplete")
    try:
        table = pq.read_table(pq_path)
    except (pa.ArrowInvalid, OSError) as e:
        raise DatasetError(f"{pq_path}: cannot be read as Parquet: {e}") from e
    dof = meta["dof"]
    expected = dataset_columns(dof)
    present = table.column_names
    missing = [c for c in expected if c not in present]
    if missing:
        raise DatasetError(
            f"{pq_path}: missing column(s) {missing} (dof = {dof}); it has {present}"
        )
    extra_cols = [c for c in present if c not in expected]
    if extra_cols:
        raise DatasetError(
            f"{pq_path}: unexpected column(s) {extra_cols}; expected exactly {list(expected)}"
        )
    for name in expected:
        typ = table.schema.field(name).type
        if name == "episode":
            ok = pa.types.is_string(typ) or pa.types.is_large_string(typ)
            ok = ok or (pa.types.is_dictionary(typ) and pa.types.is_string(typ.value_type))
            want = "string"
        else:
            ok = pa.types.is_float64(typ)
            want = "float64 (double)"
        if not ok:
            raise DatasetError(f"{pq_path}: column {name!r} has dtype {typ}, expected {want}")
    if table.num_rows != meta["n_samples"]:
        raise DatasetError(
            f"{pq_path}: has {table.num_rows} rows, {path / METADATA_FILE} says n_samples = "
            f"{meta['n_samples']}"
        )

    ep_col = table.column("episode").combine_chunks()
    if not pa.types.is_dictionary(ep_col.type):
        ep_col = pc.dictionary_encode(ep_col)
    if ep_col.null_count:
        raise DatasetError(f"{pq_path}: column 'episode' has {ep_col.null_count} empty values")
    names = ep_col.dictionary.to_pylist()
    codes = ep_col.indices.to_numpy(zero_copy_only=False).astype(np.int64)
    order = np.argsort(codes, kind="stable")  # rows grouped by episode, in file order
    counts = np.bincount(codes, minlength=len(names))
    starts = np.concatenate([[0], np.cumsum(counts)])
    rows_of = {
        name: order[starts[i] : starts[i + 1]] for i, name in enumerate(names) if counts[i] > 0
    }
    listed = [e["meta"]["episode_id"] for e in meta["episodes"]]
    not_listed = sorted(set(rows_of) - set(listed))
    if not_listed:
        raise DatasetError(
            f"{pq_path}: episode(s) {not_listed[:5]} are not listed in {METADATA_FILE}"
        )
    if len(set(listed)) != len(listed):
        dup = sorted({e for e in listed if listed.count(e) > 1})
        raise DatasetError(f"{path / METADATA_FILE}: episode id(s) {dup} listed twice")

    arrays = {name: table.column(name).to_numpy() for name in expected if name != "episode"}
    episodes = []
    for entry in meta["episodes"]:
        eid = entry["meta"]["episode_id"]
        rows = rows_of.get(eid)
        n = 0 if rows is None else rows.size
        if n != entry["n_samples"]:
            raise DatasetError(
                f"{pq_path}: episode {eid!r} has {n} rows, {METADATA_FILE} says "
                f"{entry['n_samples']}"
            )
        fields = {
            field: np.stack([arrays[c][rows] for c, _ in field_columns(field, dof)], axis=1)
            for field, _ in ARRAY_FIELDS
        }
        try:
            episodes.append(
                Episode(t=arrays["t_s"][rows], meta=EpisodeMeta(**entry["meta"]), **fields)
            )
        except (EpisodeError, TypeError) as e:
            raise DatasetError(f"{pq_path}: episode {eid!r}: {e}") from e
    return episodes


__all__ = [
    "EPISODES_FILE",
    "METADATA_FILE",
    "SCHEMA_VERSION",
    "DatasetError",
    "clean_stale",
    "dataset_columns",
    "field_columns",
    "is_dataset",
    "load_dataset",
    "read_metadata",
    "save_dataset",
]
