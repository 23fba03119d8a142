"""The dataset schema: file names, format version, columns and their units.

``episodes.parquet`` has one row per sample. Its columns carry their unit in their name
(see :mod:`phri_intent.data.storage`); :func:`field_columns` and :func:`dataset_columns`
give them for a dof; :func:`read_metadata` reads a dataset's ``metadata.json`` and
checks it against the schema.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

from phri_intent.data.episode import ARRAY_FIELDS, EpisodeMeta, axis_names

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
