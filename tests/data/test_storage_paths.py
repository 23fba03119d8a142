"""The one output-path check and the atomic write (data.storage.paths)."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np
import pytest

from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.data.storage import (
    OutputPathError,
    atomic_write,
    atomic_write_text,
    check_output_file,
    check_output_folder,
    clean_stale_temporaries,
    load_dataset,
    save_dataset,
)

DEAD = 2**22 + 4321  # above the default pid_max: no such process


def _episode(eid: str) -> Episode:
    t = np.arange(10) * 0.008
    x = np.stack([t, 0 * t], axis=1)
    nan = np.full_like(x, np.nan)
    return Episode(t, x, x, x, nan, x, nan.copy(), EpisodeMeta(eid))


def test_missing_and_regular_files_pass(tmp_path: Path) -> None:
    assert check_output_file(tmp_path / "new" / "a.pt", what="--out") == tmp_path / "new" / "a.pt"
    (tmp_path / "b.pt").write_text("old")
    assert check_output_file(tmp_path / "b.pt", what="--out") == tmp_path / "b.pt"
    assert check_output_folder(tmp_path / "ds", what="--out") == tmp_path / "ds"


@pytest.mark.parametrize("kind", ["fifo", "link_out", "link_dangling", "folder", "under_file"])
def test_a_file_target_that_is_not_a_regular_file_is_refused(tmp_path: Path, kind: str) -> None:
    outside = tmp_path / "outside.txt"
    outside.write_text("keep")
    folder = tmp_path / "out"
    folder.mkdir()
    target = folder / "t"
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "link_out":
        target.symlink_to(outside)
    elif kind == "link_dangling":
        target.symlink_to(tmp_path / "nowhere")
    elif kind == "folder":
        target.mkdir()
    else:
        (folder / "f").write_text("keep")
        target = folder / "f" / "t"
    with pytest.raises(OutputPathError, match="--out") as exc:
        atomic_write_text(target, "new", what="--out")
    assert (target.parent.name if kind == "under_file" else target.name) in str(exc.value)
    assert outside.read_text() == "keep"
    assert sorted(p.name for p in folder.iterdir()) == (["f"] if kind == "under_file" else ["t"])


def test_a_character_device_is_never_replaced(tmp_path: Path) -> None:
    dev = tmp_path / "fn"
    try:
        os.mknod(dev, stat.S_IFCHR | 0o600, os.makedev(1, 3))
    except (PermissionError, OSError):
        pytest.skip("mknod is not allowed here")
    with pytest.raises(OutputPathError, match="character device"):
        atomic_write_text(dev, "zip", what="--out")
    assert stat.S_ISCHR(os.lstat(dev).st_mode)
    with pytest.raises(OutputPathError, match="character device"):
        check_output_folder(dev, what="--out")


def test_a_folder_target_that_is_a_file_or_link_is_refused(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("keep")
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    with pytest.raises(OutputPathError, match="existing file; expected a folder"):
        save_dataset([_episode("a")], tmp_path / "f")
    with pytest.raises(OutputPathError, match="symbolic link"):
        save_dataset([_episode("a")], tmp_path / "link")
    with pytest.raises(OutputPathError, match="not a folder"):
        save_dataset([_episode("a")], tmp_path / "f" / "ds")
    assert (tmp_path / "f").read_text() == "keep" and not any((tmp_path / "real").iterdir())


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "a.bin"
    target.write_bytes(b"old")

    def fail(fh: object) -> None:
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic_write(target, fail, what="checkpoint")
    assert target.read_bytes() == b"old" and os.listdir(tmp_path) == ["a.bin"]
    atomic_write(target, lambda fh: None if fh.write(b"new") else None, what="checkpoint")
    assert target.read_bytes() == b"new" and os.listdir(tmp_path) == ["a.bin"]


def test_stale_temporaries_of_any_name_are_cleaned_and_live_ones_kept(tmp_path: Path) -> None:
    save_dataset([_episode("a")], tmp_path / "ds")
    os.replace(tmp_path / "ds", tmp_path / f".ds.old-{DEAD}-abcd1234")  # killed mid-overwrite
    (tmp_path / f".m.pt.tmp-{DEAD}-0f0f0f0f").write_bytes(b"half")
    (tmp_path / f".other.tmp-{DEAD}-xyz").mkdir()
    live = tmp_path / f".x.pt.tmp-{os.getpid()}-aaaa"
    live.write_bytes(b"being written")
    keep = tmp_path / ".hidden-user-file"
    keep.write_text("not a temporary")
    done = clean_stale_temporaries(tmp_path)
    assert len(done) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["ds", live.name, keep.name])
    assert [ep.meta.episode_id for ep in load_dataset(tmp_path / "ds")] == ["a"]


def test_the_check_at_start_cleans_the_folder(tmp_path: Path) -> None:
    stale = tmp_path / f".a.pt.tmp-{DEAD}-12345678"
    stale.write_bytes(b"half")
    check_output_file(tmp_path / "b.npz", what="--out")
    assert not stale.exists()
