import subprocess
import sys
from pathlib import Path

import numpy as np

from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.data.storage import save_dataset
from phri_intent.experiment.protocols.kill9 import (
    dataset_state,
    hidden,
    recording_ok,
    recording_state,
    summarise,
    temporaries_of,
)
from phri_intent.experiment.protocols.kill9.disk import kill9


def _episode(eid: str, n: int = 20) -> Episode:
    t = np.arange(n) * 0.008
    x = np.stack([0.1 * t, -0.5 + 0 * t], axis=1)
    return Episode(
        t=t,
        x=x,
        xd=np.full_like(x, 0.1) * [1, 0],
        u_h=np.zeros_like(x),
        u_r=np.full_like(x, np.nan),
        x_ref_r=x,
        x_ref_h=np.full_like(x, np.nan),
        meta=EpisodeMeta(eid),
    )


def test_hidden_and_temporaries_of(tmp_path: Path) -> None:
    for name in (".ds.tmp-12-a", ".ds.old-12-b", ".ds.tmp-13-c", "ds", ".other"):
        (tmp_path / name).mkdir()
    assert hidden(tmp_path) == [".ds.old-12-b", ".ds.tmp-12-a", ".ds.tmp-13-c", ".other"]
    assert temporaries_of(tmp_path, "ds", 12) == [".ds.old-12-b", ".ds.tmp-12-a"]
    assert hidden(tmp_path / "absent") == []


def test_dataset_state(tmp_path: Path) -> None:
    assert dataset_state(tmp_path / "ds") == {
        "exists": False,
        "loads": False,
        "episodes": None,
        "error": None,
    }
    (tmp_path / "broken").mkdir()
    broken = dataset_state(tmp_path / "broken")
    assert broken["exists"] and not broken["loads"] and broken["error"]
    save_dataset([_episode("a"), _episode("b")], tmp_path / "ds")
    ok = dataset_state(tmp_path / "ds")
    assert ok["loads"] and ok["episodes"] == 2 and ok["seed"] is None


def test_recording_state_matches_forecasts_to_episodes(tmp_path: Path) -> None:
    root = tmp_path / "rec"
    assert recording_ok({"exists": False, "other_entries": []})  # nothing recorded yet
    ds = root / "dataset"
    save_dataset([_episode("a"), _episode("b")], ds)
    fc = ds / "forecasts"
    fc.mkdir()
    ep = _episode("a")
    np.savez(fc / "a.npz", t=ep.t, horizon=np.zeros((len(ep), 3, 2)))
    state = recording_state(root)
    assert state["missing_forecasts"] == ["b"] and not recording_ok(state)
    np.savez(fc / "b.npz", t=ep.t, horizon=np.zeros((len(ep), 3, 2)))
    np.savez(fc / "c.npz", t=ep.t[:3], horizon=np.zeros((3, 3, 2)))
    state = recording_state(root)
    assert state["orphan_forecasts"] == ["c"] and not recording_ok(state)
    (fc / "c.npz").unlink()
    state = recording_state(root)
    assert recording_ok(state) and state["samples"] == 40


def test_summarise_counts() -> None:
    def run(killed: bool, mid: bool, loads: bool, ok_next: bool) -> dict:
        return {
            "exit_before_kill": not killed,
            "temporaries_at_kill": [".ds.tmp-1-x"] if mid else [],
            "after_kill": {"loads": loads, "exists": loads},
            "consistent_after_kill": loads,
            "next_run_consistent": ok_next,
            "leftovers_after_next_run": [],
        }

    s = summarise([run(True, True, True, True), run(False, False, False, True)])
    assert s == {
        "runs": 2,
        "killed": 1,
        "landed_mid_write": 1,
        "loadable_after_kill": 1,
        "no_dataset_after_kill": 1,
        "inconsistent_after_kill": 1,
        "next_run_ok": 2,
        "leftovers_after_next_run": 0,
    }


def test_kill9_reaps_the_process() -> None:
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    kill9(proc)
    assert proc.returncode == -9
    kill9(proc)  # already gone: no error


def test_checkpoint_state(tmp_path: Path) -> None:
    from phri_intent.experiment.protocols.kill9 import checkpoint_state

    assert checkpoint_state(tmp_path / "m.pt") == {
        "exists": False,
        "loads": False,
        "sha256": None,
        "error": None,
    }
    (tmp_path / "m.pt").write_bytes(b"half a checkpoint")
    cut = checkpoint_state(tmp_path / "m.pt")
    assert cut["exists"] and not cut["loads"] and "not a phri-intent checkpoint" in cut["error"]
    assert len(cut["sha256"]) == 64


def test_run_kill9_names_its_parts(tmp_path: Path) -> None:
    import pytest

    from phri_intent.experiment.protocols.kill9 import run_kill9

    with pytest.raises(ValueError, match="'train'"):
        run_kill9(1, tmp_path, only="everything")
