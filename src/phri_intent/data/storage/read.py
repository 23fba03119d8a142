"""Reading datasets: the episodes, in saved order, checked against their metadata."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from phri_intent.data.episode import ARRAY_FIELDS, Episode, EpisodeError, EpisodeMeta
from phri_intent.data.storage.schema import (
    EPISODES_FILE,
    METADATA_FILE,
    DatasetError,
    dataset_columns,
    field_columns,
    read_metadata,
)


def load_dataset(path: str | Path) -> list[Episode]:
    """Read a dataset folder written by :func:`~phri_intent.data.storage.write.save_dataset`.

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
