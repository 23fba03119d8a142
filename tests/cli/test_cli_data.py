"""The data commands end to end: simulate (obstacles, round trips, random robots, bad
names) and subjects."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from cli_run import run  # noqa: E402


def test_simulate_writes_a_dataset(sim_data: Path) -> None:
    meta = json.loads((sim_data / "metadata.json").read_text())
    assert len(meta["episodes"]) == 3
    assert (sim_data / "episodes.parquet").stat().st_size > 0


def test_simulate_obstacle_size_widens_the_detours(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from phri_intent.data.storage import load_dataset

    args = ["simulate", "--trajectory", "linear", "--episodes", "2", "--threads", "1"]
    dev = {}
    for size in ("small", "wide", "0.3,0.3"):
        out = tmp_path / size
        code, _, _ = run(capsys, *args, "--obstacle-size", size, "--out", str(out))
        assert code == 0
        dev[size] = max(
            float(np.abs(e.x_ref_h - e.x_ref_r)[:, :2].max()) for e in load_dataset(out)
        )
    assert dev["small"] < 0.15 < dev["0.3,0.3"]
    assert dev["small"] < dev["wide"]
    code, _, err = run(capsys, *args, "--obstacle-size", "0.5,0.1", "--out", str(tmp_path / "x"))
    assert code != 0 and "--obstacle-size must be small, wide or LOW,HIGH" in err
    assert not (tmp_path / "x").exists()


def test_simulate_round_trip_goes_there_and_back(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from phri_intent.data.storage import load_dataset

    out = tmp_path / "trip"
    args = ["simulate", "--trajectory", "curved", "--episodes", "1", "--threads", "1"]
    assert run(capsys, *args, "--round-trip", "--out", str(out))[0] == 0
    (e,) = load_dataset(out)
    x = e.x_ref_r[:, 0]
    # the reference goes out at least 0.45 m and comes back to where it started
    assert x.max() - x[0] > 0.44 and abs(x[-1] - x[0]) < 1e-6
    assert abs(e.x[-1, 0] - x[0]) < 0.05  # and so does the person
    assert json.loads((out / "metadata.json").read_text())["extra"]["simulate"]["round_trip"]


def test_simulate_random_robots_records_each_episodes_robot(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from phri_intent.data.storage import load_dataset
    from phri_intent.sim import SimConfig, simulate_many
    from phri_intent.sim.robots import random_robots

    out = tmp_path / "dr"
    args = ["simulate", "--trajectory", "linear", "--episodes", "4", "--seed", "1"]
    code, _, _ = run(capsys, *args, "--random-robots", "--out", str(out), "--threads", "1")
    assert code == 0
    meta = json.loads((out / "metadata.json").read_text())
    robots = random_robots(4, seed=1)  # CGT and MG robots, one logging its force early
    assert {r.controller for r in robots} == {"cgt", "mg"}
    assert any(r.force_lead_s > 0 for r in robots)
    assert meta["extra"]["robots"] == [vars(r) for r in robots]
    episodes = load_dataset(out)
    assert len({e.meta.episode_id for e in episodes}) == 4
    # each episode is its own robot's simulation, as its logs would show it
    for i, (robot, ep) in enumerate(zip(robots, episodes, strict=True)):
        kw = robot.sim_kwargs()
        cfg = SimConfig(trajectory="linear", subject="base", episodes=1, seed=1000 + i, **kw)
        expected = robot.log(simulate_many([cfg])[0])
        assert len(ep) == len(expected)
        np.testing.assert_allclose(ep.u_h, expected.u_h)
    code, _, err = run(
        capsys, *args, "--random-robots", "--controller", "mg", "--out", str(tmp_path / "y")
    )
    assert code == 2 and "--random-robots" in err and not (tmp_path / "y").exists()


def test_unknown_names_fail_before_writing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for flag, value in (
        ("--trajectory", "spiral"),
        ("--subject", "nobody"),
        ("--controller", "pid"),
        ("--object", "piano"),
    ):
        args = [
            "simulate",
            "--trajectory",
            "linear",
            "--episodes",
            "1",
            "--out",
            str(tmp_path / "x"),
            flag,
            value,
        ]
        code, _, err = run(capsys, *args)
        assert code == 2
        assert value in err and "allowed" in err
        assert not (tmp_path / "x").exists()


def test_subjects_listing(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "subjects")
    assert code == 0 and "base" in out and len(out.splitlines()) >= 6
