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

Every writer checks its output path first (:mod:`~phri_intent.data.storage.paths`): only
a regular file or a folder the command owns is ever replaced; a device, a FIFO, a link or a
path under a file is refused by name, and the stale temporaries of killed writers in that
folder are removed.

Files that must stay consistent with the episodes (e.g. the forecasts a server sent) can be
written inside the dataset folder by the same atomic rename (``attachments``).
"""

from phri_intent.data.storage.paths import (
    OutputPathError,
    atomic_write,
    atomic_write_text,
    check_output_file,
    check_output_folder,
    clean_stale_temporaries,
)
from phri_intent.data.storage.read import load_dataset
from phri_intent.data.storage.schema import (
    EPISODES_FILE,
    FORMAT_NAME,
    METADATA_FILE,
    SCHEMA_VERSION,
    DatasetError,
    dataset_columns,
    field_columns,
    is_dataset,
    read_metadata,
)
from phri_intent.data.storage.write import clean_stale, save_dataset

__all__ = [
    "EPISODES_FILE",
    "METADATA_FILE",
    "SCHEMA_VERSION",
    "DatasetError",
    "FORMAT_NAME",
    "OutputPathError",
    "atomic_write",
    "atomic_write_text",
    "check_output_file",
    "check_output_folder",
    "clean_stale",
    "clean_stale_temporaries",
    "dataset_columns",
    "field_columns",
    "is_dataset",
    "load_dataset",
    "read_metadata",
    "save_dataset",
]
