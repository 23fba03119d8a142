"""Project datasets: bit-exact round trip, atomic writes, and schema errors that name the fault."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch

from phri_intent.data.episode import ARRAY_FIELDS, Episode, EpisodeMeta
from phri_intent.data.storage import (
    DatasetError,
    dataset_columns,
    is_dataset,
    load_dataset,
    read_metadata,
    save_dataset,
)
from phri_intent.data.storage import write as storage_write

torch.set_num_threads(1)


def random_episode(rng: np.random.Generator, eid: str, n: int, dof: int = 2, **meta) -> Episode:
    t = np.cumsum(rng.uniform(0.007, 0.009, n))
    arrays = {name: rng.normal(size=(n, dof)) for name, _ in ARRAY_FIELDS}
    arrays["u_r"][::7] = np.nan  # NaN must survive the round trip
    return Episode(t=t, meta=EpisodeMeta(eid, **meta), **arrays)


def assert_same(a: Episode, b: Episode) -> None:
    assert a.meta == b.meta
    for name in ("t", *(f for f, _ in ARRAY_FIELDS)):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype == np.float64
        # bit-exact, NaN payloads included
        assert np.array_equal(x.view(np.uint64), y.view(np.uint64)), name


@pytest.mark.parametrize("dof", [2, 6])
def test_round_trip_is_bit_exact(tmp_path: Path, dof: int) -> None:
    rng = np.random.default_rng(0)
    eps = [
        random_episode(rng, "sim-000001", 50, dof, subject="base", seed=1, trajectory="sine"),
        random_episode(rng, "davide/trial_2", 31, dof, source="csv", path="/x/y", obj="panel"),
        random_episode(rng, "sim-000000", 2, dof),
    ]
    out = save_dataset(eps, tmp_path / "ds", extra_meta={"sim": {"n": 3, "dt": 0.008}})
    assert out == tmp_path / "ds"
    assert sorted(p.name for p in out.iterdir()) == ["episodes.parquet", "metadata.json"]
    back = load_dataset(out)
    assert [e.meta.episode_id for e in back] == ["sim-000001", "davide/trial_2", "sim-000000"]
    for a, b in zip(eps, back, strict=True):
        assert_same(a, b)
    meta = read_metadata(out)
    assert meta["extra"] == {"sim": {"n": 3, "dt": 0.008}}
    assert meta["dof"] == dof and meta["n_samples"] == 83


def test_column_names_carry_units(tmp_path: Path) -> None:
    assert list(dataset_columns(2)) == [
        "episode", "t_s", "x_m", "y_m", "xd_x_mps", "xd_y_mps", "u_h_x_N", "u_h_y_N",
        "u_r_x_N", "u_r_y_N", "x_ref_r_x_m", "x_ref_r_y_m", "x_ref_h_x_m", "x_ref_h_y_m",
    ]  # fmt: skip
    cols6 = dataset_columns(6)
    assert cols6["yaw_rad"] == "rad" and cols6["xd_roll_radps"] == "rad/s"
    assert cols6["u_h_pitch_Nm"] == "N m" and cols6["x_ref_h_z_m"] == "m"
    rng = np.random.default_rng(1)
    save_dataset([random_episode(rng, "a", 5)], tmp_path / "ds")
    assert pq.read_schema(tmp_path / "ds" / "episodes.parquet").names == list(dataset_columns(2))


def test_refuses_non_empty_folder_unless_overwrite(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    first = [random_episode(rng, "a", 10)]
    second = [random_episode(rng, "b", 12), random_episode(rng, "c", 3)]
    save_dataset(first, tmp_path / "ds")
    with pytest.raises(FileExistsError, match="overwrite=True"):
        save_dataset(second, tmp_path / "ds")
    assert [e.meta.episode_id for e in load_dataset(tmp_path / "ds")] == ["a"]
    save_dataset(second, tmp_path / "ds", overwrite=True)
    assert [e.meta.episode_id for e in load_dataset(tmp_path / "ds")] == ["b", "c"]
    (tmp_path / "empty").mkdir()
    save_dataset(first, tmp_path / "empty")  # an empty folder is fine
    assert is_dataset(tmp_path / "empty")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "empty"]  # no leftovers


def test_interrupted_write_leaves_no_complete_looking_dataset(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    rng = np.random.default_rng(3)
    eps = [random_episode(rng, "a", 10)]

    def crash(path: Path, metadata: dict) -> None:
        path.write_text('{"format": "phri-intent-dataset", "sch')  # half written
        raise OSError("disk full")

    monkeypatch.setattr(storage_write, "_write_metadata", crash)
    with pytest.raises(OSError, match="disk full"):
        save_dataset(eps, tmp_path / "ds")
    assert not (tmp_path / "ds").exists()
    assert list(tmp_path.iterdir()) == []  # the temporary folder is gone too

    # An interrupted overwrite keeps the old dataset intact.
    monkeypatch.undo()
    save_dataset(eps, tmp_path / "ds")
    monkeypatch.setattr(storage_write, "_write_metadata", crash)
    with pytest.raises(OSError):
        save_dataset([random_episode(rng, "b", 10)], tmp_path / "ds", overwrite=True)
    back = load_dataset(tmp_path / "ds")
    assert len(back) == 1
    assert_same(eps[0], back[0])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_a_killed_write_is_not_loadable(tmp_path: Path) -> None:
    """What a process killed after the Parquet file leaves: a hidden temp folder."""
    rng = np.random.default_rng(4)
    save_dataset([random_episode(rng, "a", 10)], tmp_path / "ds")
    tmp = tmp_path / ".ds2.tmp-abc"
    tmp.mkdir()
    (tmp / "episodes.parquet").write_bytes((tmp_path / "ds" / "episodes.parquet").read_bytes())
    assert not is_dataset(tmp)
    from phri_intent.data.io import discover

    assert discover(tmp_path) == [("dataset", tmp_path / "ds")]


def _rewrite(path: Path, table: pa.Table) -> None:
    pq.write_table(table, path / "episodes.parquet")


def _edit_meta(path: Path, **changes: object) -> None:
    meta = json.loads((path / "metadata.json").read_text())
    meta.update(changes)
    (path / "metadata.json").write_text(json.dumps(meta))


@pytest.fixture
def ds(tmp_path: Path) -> Path:
    rng = np.random.default_rng(5)
    return save_dataset([random_episode(rng, "a", 10), random_episode(rng, "b", 6)], tmp_path / "d")


def test_bad_schema_version(ds: Path) -> None:
    _edit_meta(ds, schema_version=99)
    with pytest.raises(DatasetError, match=r"metadata\.json.*schema_version 99.*newer"):
        load_dataset(ds)


def test_wrong_format_and_missing_key(ds: Path) -> None:
    _edit_meta(ds, format="something-else")
    with pytest.raises(DatasetError, match="'format'.*something-else"):
        load_dataset(ds)
    _edit_meta(ds, format="phri-intent-dataset", dof="two")
    with pytest.raises(DatasetError, match="'dof' must be int"):
        load_dataset(ds)


def test_missing_column(ds: Path) -> None:
    table = pq.read_table(ds / "episodes.parquet")
    _rewrite(ds, table.drop_columns(["u_h_y_N"]))
    with pytest.raises(DatasetError, match=r"episodes\.parquet: missing column\(s\) \['u_h_y_N'\]"):
        load_dataset(ds)


def test_unexpected_column(ds: Path) -> None:
    table = pq.read_table(ds / "episodes.parquet")
    _rewrite(ds, table.append_column("z_m", pa.array(np.zeros(table.num_rows))))
    with pytest.raises(DatasetError, match=r"unexpected column\(s\) \['z_m'\]"):
        load_dataset(ds)


def test_wrong_dtype(ds: Path) -> None:
    table = pq.read_table(ds / "episodes.parquet")
    i = table.column_names.index("xd_x_mps")
    col = pa.array(table.column(i).to_numpy().astype(np.float32))
    _rewrite(ds, table.set_column(i, "xd_x_mps", col))
    with pytest.raises(DatasetError, match="'xd_x_mps' has dtype float, expected float64"):
        load_dataset(ds)


def test_rows_and_metadata_disagree(ds: Path) -> None:
    table = pq.read_table(ds / "episodes.parquet")
    _rewrite(ds, table.slice(0, 15))
    with pytest.raises(DatasetError, match="15 rows.*n_samples = 16"):
        load_dataset(ds)
    _edit_meta(ds, n_samples=15)
    with pytest.raises(DatasetError, match="episode 'b' has 5 rows.*says 6"):
        load_dataset(ds)


def test_missing_files(ds: Path) -> None:
    (ds / "episodes.parquet").unlink()
    with pytest.raises(DatasetError, match=r"episodes\.parquet: missing"):
        load_dataset(ds)
    (ds / "metadata.json").unlink()
    assert not is_dataset(ds)
    with pytest.raises(DatasetError, match=r"metadata\.json: missing"):
        load_dataset(ds)


def test_save_validates_its_input(tmp_path: Path) -> None:
    rng = np.random.default_rng(6)
    a, b = random_episode(rng, "a", 5), random_episode(rng, "a", 5)
    with pytest.raises(ValueError, match="'a' appears twice"):
        save_dataset([a, b], tmp_path / "x")
    with pytest.raises(ValueError, match="3 DoF"):
        save_dataset([a, random_episode(rng, "c", 5, dof=3)], tmp_path / "x")
    with pytest.raises(ValueError, match=r"extra_meta\.cfg\.when: ndarray"):
        save_dataset([a], tmp_path / "x", extra_meta={"cfg": {"when": np.zeros(2)}})
    with pytest.raises(ValueError, match="no episodes"):
        save_dataset([], tmp_path / "x")
    assert not (tmp_path / "x").exists()


# ------------------------------------------------------------ kill -9 mid-write (issue 16)
_WRITER = """
import sys
import numpy as np
from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.data.storage import save_dataset
n = 20000
t = np.arange(n) * 0.008
a = np.random.default_rng(0).normal(size=(n, 2))
eps = [Episode(t, a, a, a, a, a, a, EpisodeMeta(f"e{i}")) for i in range(8)]
save_dataset(eps, sys.argv[1], overwrite=True)
print("ready", flush=True)
while True:
    save_dataset(eps, sys.argv[1], overwrite=True)
"""


def test_kill_9_mid_write_leaves_a_loadable_dataset_and_next_write_cleans(tmp_path: Path) -> None:
    import os
    import signal
    import subprocess
    import sys
    import time

    from phri_intent.data.storage import clean_stale

    script = tmp_path / "writer.py"
    script.write_text(_WRITER)
    out = tmp_path / "ds"
    rng = np.random.default_rng(0)
    for run in range(3):
        p = subprocess.Popen(
            [sys.executable, str(script), str(out)], stdout=subprocess.PIPE, text=True
        )
        assert p.stdout is not None and p.stdout.readline().strip() == "ready"
        time.sleep(float(rng.uniform(0.3, 1.5)))
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=30)
        # Whatever the moment: the dataset (or the one moved aside) is complete...
        clean_stale(out)
        assert [q.name for q in tmp_path.iterdir() if q.name.startswith(".ds.")] == []
        eps = load_dataset(out)
        assert len(eps) == 8 and all(len(e) == 20000 for e in eps), run


def test_stale_temporaries_are_removed_by_the_next_save(tmp_path: Path) -> None:
    import os

    from phri_intent.data.storage import save_dataset

    stale_tmp = tmp_path / ".ds.tmp-999999999-abc"
    legacy_tmp = tmp_path / ".ds.tmp-q1w2e3"
    for d in (stale_tmp, legacy_tmp):
        d.mkdir()
        (d / "episodes.parquet").write_bytes(b"partial")
    live = tmp_path / f".ds.tmp-{os.getpid()}-live"
    live.mkdir()
    save_dataset([random_episode(np.random.default_rng(0), "a", 10)], tmp_path / "ds")
    assert not stale_tmp.exists() and not legacy_tmp.exists()
    assert live.exists()  # a live writer's temporary is left alone
