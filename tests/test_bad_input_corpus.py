"""A corpus of bad inputs to the CLI, generated here: each must give a named error.

Every case runs ``phri_intent.cli.main`` in-process and must exit != 0 with one
``error:`` line that names the file, field or flag at fault, no traceback, and nothing
new on disk (no output, no hidden temporary). The corpus covers the holes of a
fault-injection run (issue 16): implausible logs (positions in mm, forces of 1e6 N, 1e200
values, a velocity topic of another time, a truncated topic), malformed logs, diverged or
mismatched checkpoints, and outputs that cannot be written. Bounded in time: no case
trains a model (a refused ``train`` must fail before training).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from phri_intent import cli
from phri_intent.data.layout import FeatureLayout

torch.set_num_threads(1)

N_SAMPLES = 300
DT = 0.008
T0 = 1659516728.9
FILES = {
    "current_pose.csv": ("pose.position.x", "pose.position.y"),
    "current_velocity.csv": ("twist.linear.x", "twist.linear.y"),
    "human_wrench.csv": ("wrench.force.x", "wrench.force.y"),
    "robot_ref_pos.csv": ("pose.position.x", "pose.position.y"),
}


def _signals(n: int) -> dict[str, np.ndarray]:
    """Plausible planar signals (m, m/s, N), as in the recordings."""
    t = np.arange(n) * DT
    x = np.stack([-0.38 + 0.05 * t, -0.59 + 0.03 * np.sin(t)], axis=1)
    return {
        "current_pose.csv": x,
        "current_velocity.csv": np.gradient(x, DT, axis=0),
        "human_wrench.csv": np.stack([3.0 * np.cos(t), 2.0 * np.sin(2 * t)], axis=1),
        "robot_ref_pos.csv": x + 0.002,
    }


def write_topic(path: Path, t_abs: np.ndarray, values: np.ndarray, fields: tuple[str, ...]) -> None:
    """One topic CSV in the recordings' layout (header stamps = the sample times)."""
    secs = np.floor(t_abs).astype(np.int64)
    df = pd.DataFrame(
        {
            "Time": t_abs,
            "header.seq": np.arange(t_abs.size),
            "header.stamp.secs": secs,
            "header.stamp.nsecs": np.round((t_abs - secs) * 1e9).astype(np.int64),
            "header.frame_id": "",
            **{f: values[:, j] for j, f in enumerate(fields)},
        }
    )
    df.to_csv(path, index=False, float_format="%.17g")


Mutation = Callable[[dict[str, tuple[np.ndarray, np.ndarray]]], None]


def write_trial(folder: Path, mutate: Mutation | None = None) -> Path:
    """A trial folder of 4 CSV topics, after ``mutate`` edits {file: (t_abs, values)}."""
    folder.mkdir(parents=True)
    t = T0 + np.arange(N_SAMPLES) * DT
    topics = {f: (t.copy(), v) for f, v in _signals(N_SAMPLES).items()}
    if mutate is not None:
        mutate(topics)
    for f, (tt, v) in topics.items():
        write_topic(folder / f, tt, v, FILES[f])
    return folder


def _scale(file: str, factor: float) -> Mutation:
    def m(topics: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
        t, v = topics[file]
        topics[file] = (t, v * factor)

    return m


def _set(file: str, value: float, rows: slice = slice(100, 101)) -> Mutation:
    def m(topics: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
        t, v = topics[file]
        v = v.copy()
        v[rows, 0] = value
        topics[file] = (t, v)

    return m


def _shift(file: str, seconds: float) -> Mutation:
    def m(topics: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
        t, v = topics[file]
        topics[file] = (t + seconds, v)

    return m


def _truncate(file: str, keep: float) -> Mutation:
    def m(topics: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
        t, v = topics[file]
        n = int(keep * t.size)
        topics[file] = (t[:n], v[:n])

    return m


def _dup_stamp(file: str) -> Mutation:
    def m(topics: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
        t, v = topics[file]
        t = t.copy()
        t[150] = t[149]
        topics[file] = (t, v)

    return m


def _time_scale(factor: float) -> Mutation:
    def m(topics: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
        for f, (t, v) in list(topics.items()):
            topics[f] = (T0 + (t - T0) * factor, v)

    return m


#: name -> (mutation, what the error must name)
BAD_LOGS: dict[str, tuple[Mutation, tuple[str, ...]]] = {
    "positions_in_mm": (_scale("current_pose.csv", 1000.0), ("current_pose.csv", "'x'")),
    "forces_1e6_N": (_set("human_wrench.csv", 1e6), ("human_wrench.csv", "'u_h'")),
    "positions_1e200": (_set("current_pose.csv", 1e200), ("current_pose.csv", "'x'")),
    "forces_1e200": (_set("human_wrench.csv", 1e200), ("human_wrench.csv", "'u_h'")),
    "speed_50_m_s": (_set("current_velocity.csv", 50.0, slice(0, 300)), ("current_velocity",)),
    "velocity_no_overlap": (_shift("current_velocity.csv", 1000.0), ("current_velocity.csv",)),
    "velocity_truncated": (_truncate("current_velocity.csv", 0.4), ("current_velocity.csv",)),
    "force_nan": (_set("human_wrench.csv", np.nan), ("human_wrench.csv",)),
    "force_inf": (_set("human_wrench.csv", np.inf), ("human_wrench.csv",)),
    "duplicated_stamp": (_dup_stamp("current_pose.csv"), ("current_pose.csv",)),
    "times_in_ms": (_time_scale(1000.0), ("current_pose.csv", "'t'")),
}


@dataclass
class Env:
    root: Path
    good: Path
    logs: dict[str, Path]
    model: Path
    nan_model: Path
    other_dt_model: Path


def _tiny_lstm(layout: FeatureLayout):  # noqa: ANN202 - LSTMPredictor, imported lazily
    from phri_intent.predict.config import ModelConfig
    from phri_intent.predict.normalizer import Normalizer
    from phri_intent.predict.window import LSTMPredictor

    torch.manual_seed(0)
    norm = Normalizer(np.zeros(8), np.full(8, 0.5), np.zeros(2), np.full(2, 0.01))
    return LSTMPredictor(ModelConfig(hidden=8, layers=1, fc=(8,)), layout, norm)


@pytest.fixture(scope="module")
def env(tmp_path_factory: pytest.TempPathFactory) -> Env:
    from phri_intent.predict.checkpoint import save_checkpoint

    root = tmp_path_factory.mktemp("corpus")
    good = write_trial(root / "logs" / "good" / "p" / "trial_1")
    logs = {
        name: write_trial(root / "logs" / name / "p" / "trial_1", mutate)
        for name, (mutate, _) in BAD_LOGS.items()
    }
    broken = root / "logs" / "missing_file" / "p" / "trial_1"
    shutil.copytree(good, broken)
    (broken / "human_wrench.csv").unlink()
    logs["missing_file"] = broken
    text = root / "logs" / "text_cell" / "p" / "trial_1"
    shutil.copytree(good, text)
    lines = (text / "human_wrench.csv").read_text().splitlines()
    lines[50] = lines[50].rsplit(",", 1)[0] + ",oops"
    (text / "human_wrench.csv").write_text("\n".join(lines) + "\n")
    logs["text_cell"] = text
    header_only = root / "logs" / "header_only" / "p" / "trial_1"
    shutil.copytree(good, header_only)
    first = (header_only / "current_pose.csv").read_text().splitlines()[0]
    (header_only / "current_pose.csv").write_text(first + "\n")
    logs["header_only"] = header_only

    models = root / "models"
    model = save_checkpoint(models / "ok.pt", _tiny_lstm(FeatureLayout()))
    payload = _tiny_lstm(FeatureLayout()).to_checkpoint()
    first_key = next(iter(payload["state_dict"]))
    payload["state_dict"][first_key][0] = float("nan")
    nan_model = models / "nan.pt"
    torch.save(payload, nan_model)  # bypasses write_checkpoint's check, as a corrupt file
    other = save_checkpoint(
        models / "dt16.pt", _tiny_lstm(FeatureLayout(window=62, horizon=25, dt=0.016))
    )
    return Env(root, good, logs, model, nan_model, other)


def _snapshot(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@dataclass
class Outcome:
    code: int
    err: str
    new_files: set[str]
    crashed: str | None


def run_cli(env: Env, argv: list[str], capsys: pytest.CaptureFixture[str]) -> Outcome:
    """Run the CLI in-process; an exception escaping ``main`` counts as a traceback."""
    before = _snapshot(env.root)
    crashed = None
    capsys.readouterr()
    try:
        code = cli.main(argv)
    except SystemExit as e:  # argparse usage errors
        code = int(e.code or 0)
    except Exception as e:  # noqa: BLE001 - this is what the corpus looks for
        code, crashed = 1, f"{type(e).__name__}: {e}"
    err = capsys.readouterr().err
    return Outcome(code, err, _snapshot(env.root) - before, crashed)


def assert_named_error(o: Outcome, *names: str) -> None:
    assert o.crashed is None, f"traceback instead of a named error: {o.crashed}"
    assert o.code != 0, "exit code 0 on garbage"
    assert "error:" in o.err and "Traceback" not in o.err, o.err
    for name in names:
        assert name in o.err, f"error does not name {name!r}: {o.err}"
    assert not o.new_files, f"files written by a failed run: {sorted(o.new_files)}"


DATA_COMMANDS = ("train", "evaluate", "predict")


def _data_argv(command: str, env: Env, data: Path, case: str) -> list[str]:
    out = env.root / "out" / f"{command}-{case}"
    if command == "train":
        return ["train", "--data", str(data), "--out", f"{out}.pt", "--epochs", "1"]
    if command == "evaluate":
        return ["evaluate", "--baseline", "hold", "--data", str(data), "--json"]
    return ["predict", "--baseline", "hold", "--data", str(data), "--out", f"{out}.npz"]


@pytest.mark.parametrize("command", DATA_COMMANDS)
@pytest.mark.parametrize("case", [*BAD_LOGS, "missing_file", "text_cell", "header_only"])
def test_bad_log_is_refused_with_a_named_error(env, capsys, case, command):
    names = BAD_LOGS[case][1] if case in BAD_LOGS else ()
    t0 = time.perf_counter()
    o = run_cli(env, _data_argv(command, env, env.logs[case], case), capsys)
    assert_named_error(o, *names)
    assert time.perf_counter() - t0 < 20.0  # refused before any training


def test_large_values_name_the_file_not_the_normaliser(env, capsys):
    o = run_cli(env, _data_argv("train", env, env.logs["forces_1e200"], "n"), capsys)
    assert_named_error(o, "human_wrench.csv", "'u_h'")
    assert "normalizer" not in o.err


def test_allow_implausible_accepts_suspicious_but_not_impossible_data(env, capsys, caplog):
    argv = _data_argv("evaluate", env, env.logs["positions_in_mm"], "mm")
    o = run_cli(env, [*argv, "--allow-implausible"], capsys)
    assert o.crashed is None and o.code == 0, o.err
    warned = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any("implausible data accepted" in w and "current_pose.csv" in w for w in warned)
    argv = _data_argv("evaluate", env, env.logs["forces_1e6_N"], "1e6")
    o = run_cli(env, [*argv, "--allow-implausible"], capsys)
    assert_named_error(o, "human_wrench.csv")


def test_good_log_passes(env, capsys):
    o = run_cli(env, _data_argv("evaluate", env, env.good, "good"), capsys)
    assert o.crashed is None and o.code == 0, o.err


def _cli_cases(env: Env) -> dict[str, tuple[list[str], tuple[str, ...]]]:
    out = env.root / "out"
    out.mkdir(exist_ok=True)
    existing_file = out / "a_file"
    existing_file.write_text("x")
    existing_dir = out / "a_dir"
    existing_dir.mkdir(exist_ok=True)
    record = out / "record_used"
    record.mkdir(exist_ok=True)
    (record / "notes.txt").write_text("earlier session")
    not_ckpt = out / "not_a_model.pt"
    not_ckpt.write_text("not a checkpoint")
    g, m = str(env.good), str(env.model)
    return {
        "simulate_out_is_file": (
            ["simulate", "--trajectory", "linear", "--episodes", "1", "--out", str(existing_file)],
            ("--out", "a_file"),
        ),
        "train_out_is_dir": (["train", "--data", g, "--out", str(existing_dir)], ("--out",)),
        "predict_out_is_dir": (
            ["predict", "--baseline", "hold", "--data", g, "--out", str(existing_dir)],
            ("--out",),
        ),
        "predict_out_suffix": (
            ["predict", "--baseline", "hold", "--data", g, "--out", str(out / "f.txt")],
            ("--out",),
        ),
        "export_out_is_dir": (["export", "--model", m, "--out", str(existing_dir)], ("--out",)),
        "serve_threads_0": (["serve", "--model", m, "--threads", "0"], ("--threads",)),
        "serve_endpoint_garbage": (["serve", "--model", m, "--endpoint", "garbage"], ("garbage",)),
        "serve_endpoint_bad_port": (
            ["serve", "--model", m, "--endpoint", "tcp://127.0.0.1:99999"],
            ("99999",),
        ),
        "serve_record_existing": (
            ["serve", "--model", m, "--record", str(record)],
            ("record_used",),
        ),
        "evaluate_nan_checkpoint": (
            ["evaluate", "--model", str(env.nan_model), "--data", g, "--json"],
            ("nan.pt", "non-finite"),
        ),
        "export_nan_checkpoint": (
            ["export", "--model", str(env.nan_model), "--out", str(out / "nan.onnx")],
            ("nan.pt", "non-finite"),
        ),
        "evaluate_other_period_checkpoint": (
            ["evaluate", "--model", str(env.other_dt_model), "--data", g],
            ("dt16.pt", "16 ms"),
        ),
        "evaluate_missing_checkpoint": (
            ["evaluate", "--model", str(out / "nope.pt"), "--data", g],
            ("nope.pt",),
        ),
        "evaluate_not_a_checkpoint": (
            ["evaluate", "--model", str(not_ckpt), "--data", g],
            ("not_a_model.pt",),
        ),
        "evaluate_missing_data": (
            ["evaluate", "--baseline", "hold", "--data", str(out / "nothing")],
            ("nothing",),
        ),
        "finetune_nan_checkpoint": (
            ["finetune", "--model", str(env.nan_model), "--data", g, "--out", str(out / "f.pt")],
            ("nan.pt",),
        ),
    }


CLI_CASE_NAMES = (
    "simulate_out_is_file",
    "train_out_is_dir",
    "predict_out_is_dir",
    "predict_out_suffix",
    "export_out_is_dir",
    "serve_threads_0",
    "serve_endpoint_garbage",
    "serve_endpoint_bad_port",
    "serve_record_existing",
    "evaluate_nan_checkpoint",
    "export_nan_checkpoint",
    "evaluate_other_period_checkpoint",
    "evaluate_missing_checkpoint",
    "evaluate_not_a_checkpoint",
    "evaluate_missing_data",
    "finetune_nan_checkpoint",
)


@pytest.mark.parametrize("case", CLI_CASE_NAMES)
def test_bad_command_line_is_refused_with_a_named_error(env, capsys, monkeypatch, case):
    import phri_intent.runtime.server as server

    def never(*args: object, **kwargs: object) -> None:
        raise AssertionError("serve started despite a bad argument")

    monkeypatch.setattr(server, "serve", never)  # a missed check must not block the test
    argv, names = _cli_cases(env)[case]
    t0 = time.perf_counter()
    o = run_cli(env, argv, capsys)
    assert_named_error(o, *names)
    assert time.perf_counter() - t0 < 20.0  # checked before any long work


def test_real_process_prints_no_traceback(env):
    """One case through the installed entry point: exit 2, one line, no traceback."""
    target = env.root / "out" / "proc_file"
    target.parent.mkdir(exist_ok=True)
    target.write_text("x")
    r = subprocess.run(
        [sys.executable, "-m", "phri_intent.cli", "simulate", "--trajectory", "linear"]
        + ["--episodes", "1", "--out", str(target)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and "is an existing file" in r.stderr
    assert target.read_text() == "x"


def test_training_stops_with_a_named_error_on_a_non_finite_loss():
    from phri_intent.training.config import TrainConfig
    from phri_intent.training.loop import epoch_loop

    module = torch.nn.Linear(2, 2)
    opt = torch.optim.SGD(module.parameters(), lr=0.1)
    losses = iter([1.0, float("nan")])
    with pytest.raises(ValueError, match="training diverged: .* epoch 2 is nan"):
        epoch_loop(
            module,
            opt,
            TrainConfig(epochs=3),
            train_epoch=lambda: next(losses),
            validate=lambda: 1.0,
            initial_loss=lambda: 1.0,
        )


def test_no_checkpoint_with_non_finite_weights_is_written(tmp_path):
    from phri_intent.predict.checkpoint import CheckpointError, write_checkpoint

    payload = _tiny_lstm(FeatureLayout()).to_checkpoint()
    next(iter(payload["state_dict"].values()))[0] = float("inf")
    with pytest.raises(CheckpointError, match="non-finite weights"):
        write_checkpoint(tmp_path / "m.pt", payload)
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- issue 22
# Output paths, the seven tracebacks, the truncated pose log, upper bounds, the quiet ones
# (tune --best, --tau, the ROS parameters before the master) and the checkpoint refusal.
# Each case: a named error naming the flag / file, exit != 0, no traceback, nothing new on
# disk; the output-path cases also check that the target is untouched.


@dataclass
class Extra:
    ridge: Path
    cut_memory: Path
    bad_models: dict[str, Path]
    targets: dict[str, Path]
    logs: dict[str, Path]
    journal: Path
    huge_config: Path
    bad_epochs_config: Path
    ros_configs: dict[str, Path]
    outside: Path
    marker: Path


class _Evil:
    """A pickle that would create ``marker`` if it were ever unpickled."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str, str]]:
        return (open, (str(self.marker), "w"))


def _cut_line(
    file: str, keep_fields: int | None = None, extra: bool = False
) -> Callable[[Path], None]:
    """Edit ``file`` of a trial: its line 151 cut to ``keep_fields`` fields (or one more)."""

    def edit(folder: Path) -> None:
        lines = (folder / file).read_text().splitlines()
        cells = lines[150].split(",")
        lines[150] = ",".join(cells + ["9"]) if extra else ",".join(cells[:keep_fields])
        (folder / file).write_text("\n".join(lines) + "\n")

    return edit


def _cut_file_mid_line(file: str) -> Callable[[Path], None]:
    """``file`` cut in the middle of its line 151, as a killed recorder leaves it."""

    def edit(folder: Path) -> None:
        text = (folder / file).read_text()
        lines = text.splitlines(keepends=True)
        head = "".join(lines[:150])
        (folder / file).write_text(head + lines[150][: len(lines[150]) // 2])

    return edit


def _pose_half(folder: Path) -> None:
    """The pose topic truncated at a line boundary to half its rows, the others whole."""
    lines = (folder / "current_pose.csv").read_text().splitlines()
    (folder / "current_pose.csv").write_text("\n".join(lines[: N_SAMPLES // 2]) + "\n")


#: name -> (edit of a good trial, what the error must name)
TRUNCATED_LOGS: dict[str, tuple[Callable[[Path], None], tuple[str, ...]]] = {
    **{f"cut_line_{f.split('.')[0]}": (_cut_file_mid_line(f), (f, "line 151")) for f in FILES},
    "pose_short_line": (_cut_line("current_pose.csv", 6), ("current_pose.csv", "line 151")),
    "wrench_short_line": (
        _cut_line("human_wrench.csv", 5),
        ("human_wrench.csv", "line 151", "'wrench.force.x'"),
    ),
    "pose_extra_field": (_cut_line("current_pose.csv", extra=True), ("current_pose.csv",)),
    "pose_half_at_line_end": (_pose_half, ("current_pose.csv", "truncated pose log")),
}

#: kinds of output targets that must never be replaced (made by ``_make_target``)
FILE_TARGETS = ("fifo", "link_out", "link_dangling", "folder", "under_file", "chardev")
FOLDER_TARGETS = ("fifo", "link_dir", "file", "under_file", "chardev")


def _make_target(root: Path, kind: str, outside: Path) -> Path:
    """One bad output target under ``root`` (a chardev only where mknod is allowed)."""
    import os
    import stat

    p = root / f"target_{kind}"
    if kind == "fifo":
        os.mkfifo(p)
    elif kind == "link_out":
        p.symlink_to(outside)
    elif kind == "link_dangling":
        p.symlink_to(root / "nowhere" / "x")
    elif kind == "link_dir":
        (root / "real_dir").mkdir(exist_ok=True)
        p.symlink_to(root / "real_dir")
    elif kind == "folder":
        p.mkdir()
    elif kind == "file":
        p.write_text("keep")
    elif kind == "under_file":
        (root / "plain_file").write_text("keep")
        p = root / "plain_file" / "sub"
    elif kind == "chardev":
        try:
            os.mknod(p, stat.S_IFCHR | 0o600, os.makedev(1, 3))
        except (PermissionError, OSError):
            return p  # not allowed here: the cases skip
    return p


def _target_state(p: Path) -> tuple[object, ...]:
    """What a target is, to check that a refused run left it as it was."""
    import os

    try:
        st = os.lstat(p)
    except FileNotFoundError:
        return ("missing",)
    link = os.readlink(p) if p.is_symlink() else None
    return (st.st_mode, st.st_rdev, link, st.st_size)


@pytest.fixture(scope="module")
def extra(env: Env) -> Extra:
    import pickle

    from phri_intent.tuning.storage import open_storage

    root = env.root / "extra"
    root.mkdir()
    ridge = root / "ridge.pt"
    assert cli.main(["train", "--data", str(env.good), "--mode", "ridge", "--out", str(ridge)]) == 0
    memory = root / "mem.npz"
    argv = ["memory", "--baseline", "hold", "--data", str(env.good), "--out", str(memory)]
    assert cli.main([*argv, "--radius", "0.05"]) == 0
    cut_memory = root / "cut_mem.npz"
    cut_memory.write_bytes(memory.read_bytes()[: memory.stat().st_size // 2])
    memory.unlink()

    marker = root / "PWNED"
    outside = env.root.parent / f"{env.root.name}-outside.txt"
    outside.write_text("outside the output folder")
    bad = root / "models"
    bad.mkdir()
    torch.save({"payload": _Evil(marker)}, bad / "evil_torch.pt")
    (bad / "evil_pickle.pt").write_bytes(pickle.dumps(_Evil(marker)))
    (bad / "empty.pt").write_bytes(b"")
    good_bytes = env.model.read_bytes()
    (bad / "truncated.pt").write_bytes(good_bytes[: len(good_bytes) // 3])
    (bad / "text.pt").write_text("definitely not a checkpoint\n")
    bad_models = {p.stem: p for p in sorted(bad.iterdir())}

    tdir = root / "targets"
    tdir.mkdir()
    targets = {}
    for kind in sorted({*FILE_TARGETS, *FOLDER_TARGETS}):
        sub = tdir / kind
        sub.mkdir()
        targets[kind] = _make_target(sub, kind, outside)

    logs = {}
    for name, (edit, _) in TRUNCATED_LOGS.items():
        folder = root / "logs" / name / "p" / "trial_1"
        shutil.copytree(env.good, folder)
        edit(folder)
        logs[name] = folder

    journal = root / "tune.log"
    open_storage(str(journal))  # an empty journal: no study in it
    huge = root / "huge.toml"
    huge.write_text("[model]\nhidden = 100000\n")
    bad_epochs = root / "epochs.toml"
    bad_epochs.write_text("[train]\nepochs = 1000000\n")
    ros = root / "ros"
    ros.mkdir()
    ros_configs = {
        "not_toml": ros / "bad.toml",
        "unknown_key": ros / "unknown.toml",
        "bad_index": ros / "index.toml",
        "bad_backend": ros / "backend.toml",
    }
    ros_configs["not_toml"].write_text("[ros\nmodel = \n")
    ros_configs["unknown_key"].write_text(f'[ros]\nmodel = "{env.model}"\nmodle = "x"\n')
    ros_configs["bad_index"].write_text(f'[ros]\nmodel = "{env.model}"\nreference_index = 999\n')
    ros_configs["bad_backend"].write_text(f'[ros]\nmodel = "{env.model}"\nbackend = "tpu"\n')
    return Extra(
        ridge, cut_memory, bad_models, targets, logs, journal, huge, bad_epochs, ros_configs,
        outside, marker,
    )  # fmt: skip


def _file_writers(env: Env, x: Extra) -> dict[str, Callable[[str], list[str]]]:
    """Commands writing one file, as ``out -> argv`` (each refused before any work)."""
    g, m = str(env.good), str(env.model)
    return {
        "train": lambda out: ["train", "--data", g, "--mode", "ridge", "--out", out],
        "predict": lambda out: ["predict", "--baseline", "hold", "--data", g, "--out", out],
        "memory": lambda out: ["memory", "--baseline", "hold", "--data", g, "--out", out],
        "export": lambda out: ["export", "--model", m, "--out", out],
        "finetune": lambda out: ["finetune", "--model", m, "--data", g, "--out", out],
        "sim_base": lambda out: ["sim-base", "--out", out, "--force"],
        "subjects": lambda out: ["subjects", "--export", "base", out],
        "tune_best": lambda out: ["tune", "--best", "--storage", str(x.journal), "--out", out],
    }


def _folder_writers(env: Env) -> dict[str, Callable[[str], list[str]]]:
    """Commands writing a folder, as ``out -> argv``."""
    return {
        "simulate": lambda out: (
            ["simulate", "--trajectory", "linear", "--episodes", "1"] + ["--out", out, "--force"]
        ),
        "iterate": lambda out: ["iterate", "--out", out, "--force"],
        "reproduce": lambda out: ["reproduce", "--out", out],
        "sim_base_save_data": lambda out: (
            ["sim-base", "--out", str(env.root / "out" / "sb.pt")] + ["--save-data", out, "--force"]
        ),
    }


FILE_WRITERS = (
    "train", "predict", "memory", "export", "finetune", "sim_base", "subjects", "tune_best",
)  # fmt: skip
FOLDER_WRITERS = ("simulate", "iterate", "reproduce", "sim_base_save_data")


def _file_target(x: Extra, kind: str, writer: str) -> Path:
    """The bad target of ``kind`` for ``writer``, with the suffix it requires."""
    import os

    suffix = {"predict": ".npz", "memory": ".npz", "export": ".onnx"}.get(writer)
    base = x.targets[kind]
    if suffix is None:
        return base
    named = base.with_name(base.name + f"-{writer}{suffix}")
    if not os.path.lexists(named):
        if kind == "under_file":
            named = base.parent / f"sub-{writer}{suffix}"
        elif base.is_symlink():
            named.symlink_to(os.readlink(base))
        elif kind == "fifo":
            os.mkfifo(named)
        elif kind == "folder":
            named.mkdir()
        elif kind == "chardev":
            if not os.path.lexists(base):
                return named
            os.mknod(named, os.lstat(base).st_mode, os.lstat(base).st_rdev)
    return named


@pytest.mark.parametrize("kind", FILE_TARGETS)
@pytest.mark.parametrize("writer", FILE_WRITERS)
def test_output_file_that_is_not_a_regular_file_is_refused(env, extra, capsys, writer, kind):
    import os

    target = _file_target(extra, kind, writer)
    if kind == "chardev" and not os.path.lexists(target):
        pytest.skip("mknod is not allowed here")
    probe = target.parent if kind == "under_file" else target  # the file it is under
    before = _target_state(probe)
    argv = _file_writers(env, extra)[writer](str(target))
    t0 = time.perf_counter()
    o = run_cli(env, argv, capsys)
    names = (target.parent.name,) if kind == "under_file" else (target.name,)
    assert_named_error(o, *names)
    assert _target_state(probe) == before, f"{probe} was changed"
    assert extra.outside.read_text() == "outside the output folder"
    assert time.perf_counter() - t0 < 20.0


@pytest.mark.parametrize("kind", FOLDER_TARGETS)
@pytest.mark.parametrize("writer", FOLDER_WRITERS)
def test_output_folder_that_is_not_a_folder_is_refused(env, extra, capsys, writer, kind):
    import os

    target = extra.targets[kind]
    if kind == "chardev" and not os.path.lexists(target):
        pytest.skip("mknod is not allowed here")
    probe = target.parent if kind == "under_file" else target
    before = _target_state(probe)
    argv = _folder_writers(env)[writer](str(target))
    t0 = time.perf_counter()
    o = run_cli(env, argv, capsys)
    flag = "--save-data" if writer == "sim_base_save_data" else "--out"
    names = (target.parent.name,) if kind == "under_file" else (target.name,)
    assert_named_error(o, flag, *names)
    assert _target_state(probe) == before, f"{probe} was changed"
    assert time.perf_counter() - t0 < 20.0


def _issue22_cases(env: Env, x: Extra) -> dict[str, tuple[list[str], tuple[str, ...]]]:
    """The seven tracebacks, the bounds, the quiet ones: argv -> what the error names."""
    out = env.root / "out"
    out.mkdir(exist_ok=True)
    a_file = out / "i22_file"
    a_file.write_text("x")
    a_dir = out / "i22_dir"
    a_dir.mkdir(exist_ok=True)
    g, m = str(env.good), str(env.model)
    sim = ["simulate", "--trajectory", "linear", "--out", str(out / "sim22")]
    train = ["train", "--data", g, "--out", str(out / "t22.pt")]
    ev = ["evaluate", "--baseline", "hold", "--data", g]
    mem = ["memory", "--baseline", "hold", "--data", g, "--out", str(out / "m22.npz")]
    ft = ["finetune", "--model", m, "--data", g, "--out", str(out / "f22.pt")]
    sb = ["sim-base", "--out", str(out / "sb22.pt")]
    it = ["iterate", "--out", str(out / "it22")]
    tune = ["tune", "--data", g, "--storage", str(out / "t22.log")]
    cases: dict[str, tuple[list[str], tuple[str, ...]]] = {
        # the seven tracebacks
        "simulate_out_under_file": (
            ["simulate", "--trajectory", "linear", "--episodes", "1", "--out", f"{a_file}/sub"],
            ("--out", "i22_file", "not a folder"),
        ),
        "iterate_out_is_file": (["iterate", "--out", str(a_file)], ("--out", "i22_file")),
        "reproduce_out_is_file": (["reproduce", "--out", str(a_file)], ("--out", "i22_file")),
        "subjects_export_to_dir": (
            ["subjects", "--export", "base", str(a_dir)],
            ("--export", "i22_dir"),
        ),
        "subjects_export_under_file": (
            ["subjects", "--export", "base", f"{a_file}/x.toml"],
            ("--export", "i22_file"),
        ),
        "export_ridge_model": (
            ["export", "--model", str(x.ridge), "--out", str(out / "r.onnx")],
            ("--model", "ridge.pt", "'ridge'"),
        ),
        "evaluate_truncated_memory": (
            [*ev, "--memory", str(x.cut_memory)],
            ("--memory", "cut_mem"),
        ),
        "predict_truncated_memory": (
            ["predict", "--baseline", "hold", "--data", g, "--out", str(out / "p22.npz")]
            + ["--memory", str(x.cut_memory)],
            ("--memory", "cut_mem.npz"),
        ),
        "evaluate_missing_memory": ([*ev, "--memory", str(out / "no.npz")], ("--memory", "no.npz")),
        "subjects_export_unknown": (
            ["subjects", "--export", "nobody", str(out / "s.toml")],
            ("nobody",),
        ),
        # upper (and lower) bounds, stated with the flag
        "simulate_episodes_1e8": ([*sim, "--episodes", "100000000"], ("--episodes", "10,000")),
        "simulate_episodes_0": ([*sim, "--episodes", "0"], ("--episodes",)),
        "simulate_episodes_text": ([*sim, "--episodes", "ten"], ("--episodes", "'ten'")),
        "simulate_seed_negative": ([*sim, "--seed", "-1"], ("--seed",)),
        "simulate_seed_2_32": ([*sim, "--seed", str(2**32)], ("--seed",)),
        "simulate_threads_0": ([*sim, "--threads", "0"], ("--threads",)),
        "train_stride_100000": ([*train, "--stride", "100000"], ("--stride", "1,000 samples")),
        "train_stride_0": ([*train, "--stride", "0"], ("--stride",)),
        "train_epochs_0": ([*train, "--epochs", "0"], ("--epochs",)),
        "train_epochs_huge": ([*train, "--epochs", "1000000"], ("--epochs", "10,000")),
        "train_seed_negative": ([*train, "--seed", "-3"], ("--seed",)),
        "train_val_fraction_1": ([*train, "--val-fraction", "1"], ("--val-fraction",)),
        "train_val_fraction_nan": ([*train, "--val-fraction", "nan"], ("--val-fraction",)),
        "train_split_seed_negative": ([*train, "--split-seed", "-1"], ("--split-seed",)),
        "train_threads_huge": ([*train, "--threads", "100000"], ("--threads",)),
        "train_config_hidden_huge": (
            [*train, "--config", str(x.huge_config)],
            ("huge.toml", "hidden"),
        ),
        "train_config_epochs_huge": (
            [*train, "--config", str(x.bad_epochs_config)],
            ("epochs.toml", "epochs", "10,000"),
        ),
        "evaluate_stride_0": ([*ev, "--stride", "0"], ("--stride",)),
        "evaluate_stride_huge": ([*ev, "--stride", "100000"], ("--stride",)),
        "predict_stride_huge": (
            ["predict", "--baseline", "hold", "--data", g, "--out", str(out / "p.npz")]
            + ["--stride", "100000"],
            ("--stride",),
        ),
        "memory_tau_nan": ([*mem, "--tau", "nan"], ("--tau",)),
        "memory_tau_inf": ([*mem, "--tau", "inf"], ("--tau",)),
        "memory_tau_0": ([*mem, "--tau", "0"], ("--tau",)),
        "memory_tau_negative": ([*mem, "--tau", "-1"], ("--tau",)),
        "memory_k_0": ([*mem, "--k", "0"], ("--k",)),
        "memory_k_huge": ([*mem, "--k", "1000000"], ("--k",)),
        "memory_stride_huge": ([*mem, "--stride", "100000"], ("--stride",)),
        "memory_radius_nan": ([*mem, "--radius", "nan"], ("--radius",)),
        "memory_radius_negative": ([*mem, "--radius", "-0.1"], ("--radius",)),
        "memory_radius_text": ([*mem, "--radius", "far"], ("--radius",)),
        "finetune_epochs_0": ([*ft, "--epochs", "0"], ("--epochs",)),
        "finetune_epochs_huge": ([*ft, "--epochs", "100000"], ("--epochs",)),
        "finetune_lr_0": ([*ft, "--lr", "0"], ("--lr",)),
        "finetune_lr_nan": ([*ft, "--lr", "nan"], ("--lr",)),
        "finetune_stride_huge": ([*ft, "--stride", "100000"], ("--stride",)),
        "finetune_val_blocks_0": ([*ft, "--val-blocks", "0"], ("--val-blocks",)),
        "finetune_val_blocks_huge": ([*ft, "--val-blocks", "1000"], ("--val-blocks",)),
        "finetune_val_fraction_1": ([*ft, "--val-fraction", "1"], ("--val-fraction",)),
        "sim_base_epochs_0": ([*sb, "--epochs", "0"], ("--epochs",)),
        "sim_base_epochs_huge": ([*sb, "--epochs", "100000"], ("--epochs",)),
        "sim_base_wide_fraction_2": ([*sb, "--wide-fraction", "2"], ("--wide-fraction",)),
        "sim_base_wide_fraction_nan": ([*sb, "--wide-fraction", "nan"], ("--wide-fraction",)),
        "sim_base_seed_negative": ([*sb, "--seed", "-1"], ("--seed",)),
        "iterate_max_iterations_0": ([*it, "--max-iterations", "0"], ("--max-iterations",)),
        "iterate_max_iterations_huge": ([*it, "--max-iterations", "1000"], ("--max-iterations",)),
        "iterate_min_iterations_0": ([*it, "--min-iterations", "0"], ("--min-iterations",)),
        "iterate_tol_0": ([*it, "--tol", "0"], ("--tol",)),
        "iterate_tol_nan": ([*it, "--tol", "nan"], ("--tol",)),
        "iterate_seed_negative": ([*it, "--seed", "-1"], ("--seed",)),
        "reproduce_seed_negative": (
            ["reproduce", "--out", str(out / "rp22"), "--seed", "-1"],
            ("--seed",),
        ),
        "tune_trials_0": ([*tune, "--trials", "0"], ("--trials",)),
        "tune_trials_huge": ([*tune, "--trials", "1000000"], ("--trials", "10,000")),
        "tune_timeout_0": ([*tune, "--trials", "1", "--timeout", "0"], ("--timeout",)),
        "tune_timeout_nan": ([*tune, "--trials", "1", "--timeout", "nan"], ("--timeout",)),
        "tune_val_fraction_0": (
            [*tune, "--trials", "1", "--val-fraction", "0"],
            ("--val-fraction",),
        ),
        # the quiet ones
        "tune_best_missing_journal": (
            ["tune", "--best", "--study", "s22", "--storage", str(out / "none.log")]
            + ["--out", str(out / "b.toml")],
            ("s22", "none.log"),
        ),
        "tune_best_missing_sqlite": (
            ["tune", "--best", "--study", "s22", "--storage", f"sqlite:///{out / 'none.db'}"]
            + ["--out", str(out / "b.toml")],
            ("s22", "none.db"),
        ),
        "tune_best_unknown_study": (
            ["tune", "--best", "--study", "s22", "--storage", str(x.journal)]
            + ["--out", str(out / "b.toml")],
            ("s22", "tune.log"),
        ),
        "tune_best_no_out": (
            ["tune", "--best", "--study", "s22", "--storage", str(x.journal)],
            ("--out",),
        ),
        "ros_config_not_toml": (["ros", "--config", str(x.ros_configs["not_toml"])], ("bad.toml",)),
        "ros_config_missing": (["ros", "--config", str(out / "none.toml")], ("none.toml",)),
        "ros_config_unknown_key": (
            ["ros", "--config", str(x.ros_configs["unknown_key"])],
            ("unknown.toml", "modle"),
        ),
        "ros_config_reference_index": (
            ["ros", "--config", str(x.ros_configs["bad_index"])],
            ("reference_index", "999"),
        ),
        "ros_config_backend": (
            ["ros", "--config", str(x.ros_configs["bad_backend"])],
            ("backend",),
        ),
        "ros_private_reference_index": (
            ["ros", "--model", m, "_reference_index:=999"],
            ("reference_index", "999"),
        ),
        "ros_private_negative_index": (
            ["ros", "--model", m, "_reference_index:=-1"],
            ("reference_index",),
        ),
        "ros_private_unknown": (["ros", "--model", m, "_refernce_index:=3"], ("refernce_index",)),
        "ros_private_missing_model": (
            ["ros", "--model", str(out / "gone.pt")],
            ("model", "gone.pt"),
        ),
        "ros_alpha_out_of_range": (["ros", "--model", m, "--alpha", "2"], ("alpha",)),
    }
    return cases


ISSUE22_CASE_NAMES = (
    "simulate_out_under_file", "iterate_out_is_file", "reproduce_out_is_file",
    "subjects_export_to_dir", "subjects_export_under_file", "export_ridge_model",
    "evaluate_truncated_memory", "predict_truncated_memory", "evaluate_missing_memory",
    "subjects_export_unknown",
    "simulate_episodes_1e8", "simulate_episodes_0", "simulate_episodes_text",
    "simulate_seed_negative", "simulate_seed_2_32", "simulate_threads_0",
    "train_stride_100000", "train_stride_0", "train_epochs_0", "train_epochs_huge",
    "train_seed_negative", "train_val_fraction_1", "train_val_fraction_nan",
    "train_split_seed_negative", "train_threads_huge", "train_config_hidden_huge",
    "train_config_epochs_huge", "evaluate_stride_0", "evaluate_stride_huge",
    "predict_stride_huge", "memory_tau_nan", "memory_tau_inf", "memory_tau_0",
    "memory_tau_negative", "memory_k_0", "memory_k_huge", "memory_stride_huge",
    "memory_radius_nan", "memory_radius_negative", "memory_radius_text",
    "finetune_epochs_0", "finetune_epochs_huge", "finetune_lr_0", "finetune_lr_nan",
    "finetune_stride_huge", "finetune_val_blocks_0", "finetune_val_blocks_huge",
    "finetune_val_fraction_1", "sim_base_epochs_0", "sim_base_epochs_huge",
    "sim_base_wide_fraction_2", "sim_base_wide_fraction_nan", "sim_base_seed_negative",
    "iterate_max_iterations_0", "iterate_max_iterations_huge", "iterate_min_iterations_0",
    "iterate_tol_0", "iterate_tol_nan", "iterate_seed_negative", "reproduce_seed_negative",
    "tune_trials_0", "tune_trials_huge", "tune_timeout_0", "tune_timeout_nan",
    "tune_val_fraction_0",
    "tune_best_missing_journal", "tune_best_missing_sqlite", "tune_best_unknown_study",
    "tune_best_no_out",
    "ros_config_not_toml", "ros_config_missing", "ros_config_unknown_key",
    "ros_config_reference_index", "ros_config_backend", "ros_private_reference_index",
    "ros_private_negative_index", "ros_private_unknown", "ros_private_missing_model",
    "ros_alpha_out_of_range",
)  # fmt: skip

#: internal config names a refusal must no longer use (issue 22: name the flag typed)
INTERNAL_NAMES = (
    "train.epochs", "train.stride", "train.seed", "SimConfig.", "PretrainConfig.",
    "SimToRealConfig.", "SimDataConfig.", "tune.val_fraction", "n_trials", "min_iterations",
    "max_iterations", "memory k", "memory tau",
)  # fmt: skip


@pytest.mark.parametrize("case", ISSUE22_CASE_NAMES)
def test_issue22_bad_input_is_refused_with_a_named_error(env, extra, capsys, monkeypatch, case):
    import phri_intent.runtime.ros as ros

    def no_master(*args: object, **kwargs: object) -> None:
        raise AssertionError("the ROS node started (contacted a master) despite a bad input")

    monkeypatch.setattr(ros, "run", no_master)  # every check must come before the master
    argv, names = _issue22_cases(env, extra)[case]
    t0 = time.perf_counter()
    o = run_cli(env, argv, capsys)
    assert_named_error(o, *names)
    if "--config" not in argv:  # a value from a file keeps its key; a flag is named as typed
        assert not any(n in o.err for n in INTERNAL_NAMES), o.err
    assert time.perf_counter() - t0 < 20.0


@pytest.mark.parametrize("command", DATA_COMMANDS)
@pytest.mark.parametrize("case", TRUNCATED_LOGS)
def test_truncated_log_in_any_topic_is_refused(env, extra, capsys, case, command):
    o = run_cli(env, _data_argv(command, env, extra.logs[case], case), capsys)
    assert_named_error(o, *TRUNCATED_LOGS[case][1])


BAD_MODEL_COMMANDS = ("evaluate", "predict", "export", "finetune", "train_from", "memory")


def _model_argv(command: str, env: Env, model: Path) -> list[str]:
    out = env.root / "out" / f"bad-model-{command}"
    g = str(env.good)
    return {
        "evaluate": ["evaluate", "--model", str(model), "--data", g],
        "predict": ["predict", "--model", str(model), "--data", g, "--out", f"{out}.npz"],
        "export": ["export", "--model", str(model), "--out", f"{out}.onnx"],
        "finetune": ["finetune", "--model", str(model), "--data", g, "--out", f"{out}.pt"],
        "train_from": ["train", "--data", g, "--out", f"{out}.pt", "--from", str(model)],
        "memory": ["memory", "--model", str(model), "--data", g, "--out", f"{out}.npz"],
    }[command]


@pytest.mark.parametrize("command", BAD_MODEL_COMMANDS)
@pytest.mark.parametrize("kind", ("empty", "evil_pickle", "evil_torch", "text", "truncated"))
def test_foreign_checkpoint_is_not_a_phri_intent_checkpoint(env, extra, capsys, kind, command):
    model = extra.bad_models[kind]
    o = run_cli(env, _model_argv(command, env, model), capsys)
    assert_named_error(o, model.name, "is not a phri-intent checkpoint")
    assert "weights_only" not in o.err, o.err  # never the advice that would run its code
    assert not extra.marker.exists(), "the malicious pickle ran"


def test_stale_temporaries_of_dead_writers_are_cleaned_at_the_next_start(env, capsys):
    """kill -9 leaves ``.X.tmp-<pid>-*`` / ``.X.old-<pid>-*``: the next start cleans them."""
    import os

    folder = env.root / "stale"
    folder.mkdir()
    dead = 2**22 + 12345  # above the default pid_max: no such process
    stale = [folder / f".a.pt.tmp-{dead}-0a1b2c3d", folder / f".ds.old-{dead}-xyz"]
    stale[0].write_bytes(b"half a checkpoint")
    stale[1].mkdir()
    (stale[1] / "episodes.parquet").write_bytes(b"")
    live = folder / f".b.pt.tmp-{os.getpid()}-deadbeef"  # a live writer's: kept
    live.write_bytes(b"in progress")
    out = folder / "other.npz"  # another name in the same folder
    o = run_cli(
        env, ["predict", "--baseline", "hold", "--data", str(env.good), "--out", str(out)], capsys
    )
    assert o.code == 0 and o.crashed is None, o.err
    assert not any(p.exists() for p in stale)
    assert live.exists()
    live.unlink()


def test_help_shows_every_default_and_every_flag_has_text():
    """Each flag of the commands this file covers has help, and its default is shown."""
    import argparse

    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, p in sub.choices.items():
        text = p.format_help()
        for action in p._actions:
            if not action.option_strings or action.help == argparse.SUPPRESS:
                continue
            assert action.help, f"{name} {action.option_strings[0]} has no help text"
            shown = action.default not in (None, False) and action.help != argparse.SUPPRESS
            if shown and not isinstance(action, argparse._HelpAction):
                assert "(default: " in p.formatter_class(prog=name)._get_help_string(action), (
                    name,
                    action.option_strings,
                )
        assert "usage:" in text


def test_documented_short_pose_log_is_accepted_only_when_asked(env, extra, capsys, caplog):
    """Documented result: ``inspect`` (which accepts suspicious data) reads it, warning."""
    o = run_cli(env, ["inspect", "--data", str(extra.logs["pose_half_at_line_end"])], capsys)
    assert o.crashed is None and o.code == 0 and not o.new_files, o.err
    warned = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any("truncated pose log" in w and "current_pose.csv" in w for w in warned)


# ---------------------------------------------------------------------------------------
# serve: every flag checked before it serves (issue 22, items 1, 5 and 6). A separate block
# (the safety helper's), so that it merges apart from the CLI cases above.
# ---------------------------------------------------------------------------------------
def _serve_flag_cases(env: Env) -> dict[str, tuple[list[str], tuple[str, ...]]]:
    from phri_intent.predict.checkpoint import save_checkpoint
    from phri_intent.predict.normalizer import Normalizer
    from phri_intent.predict.ridge import RidgeConfig, RidgeResidual

    d = env.root / "serve22"
    d.mkdir(exist_ok=True)
    garbage = d / "garbage.npz"
    garbage.write_bytes(np.random.default_rng(22).bytes(4096))
    ridge = d / "ridge.pt"
    if not ridge.exists():
        model = RidgeResidual(RidgeConfig(), FeatureLayout(), Normalizer.identity(2))
        save_checkpoint(ridge, model)  # type: ignore[arg-type]
    short = d / "short.secret"
    short.write_text("tooshort\n")
    empty_keys = d / "no_keys"
    empty_keys.mkdir(exist_ok=True)
    m = str(env.model)
    serve = ["serve", "--model", m]
    return {
        "serve_reference_index_60": ([*serve, "--reference-index", "60"], ("--reference-index",)),
        "serve_reference_index_neg": ([*serve, "--reference-index", "-1"], ("--reference-index",)),
        "serve_reference_index_huge": (
            [*serve, "--reference-index", "100000"],
            ("--reference-index", "100000"),
        ),
        "serve_memory_random_bytes": ([*serve, "--memory", str(garbage)], ("--memory", "garbage")),
        "serve_memory_missing": (
            [*serve, "--memory", str(d / "nope.npz")],
            ("--memory", "nope.npz"),
        ),
        "serve_model_missing": (["serve", "--model", str(d / "nope.pt")], ("--model", "nope.pt")),
        "serve_model_nan": (["serve", "--model", str(env.nan_model)], ("--model", "nan.pt")),
        "serve_model_not_a_checkpoint": (
            ["serve", "--model", str(garbage)],
            ("--model", "garbage.npz"),
        ),
        "serve_onnx_on_ridge": (
            ["serve", "--model", str(ridge), "--backend", "onnx"],
            ("--backend", "ridge"),
        ),
        "serve_every_interface_without_allow_remote": (
            [*serve, "--endpoint", "tcp://*:5557"],
            ("--endpoint", "--allow-remote"),
        ),
        "serve_remote_without_authentication": (
            [*serve, "--endpoint", "tcp://0.0.0.0:5557", "--allow-remote"],
            ("--allow-remote", "--curve-dir", "--secret-file"),
        ),
        "serve_short_secret": (
            [*serve, "--endpoint", "tcp://0.0.0.0:5557", "--allow-remote"]
            + ["--secret-file", str(short)],
            ("--secret-file", "short.secret"),
        ),
        "serve_missing_secret": (
            [*serve, "--secret-file", str(d / "none.secret")],
            ("--secret-file", "none.secret"),
        ),
        "serve_curve_dir_without_keys": (
            [*serve, "--endpoint", "tcp://0.0.0.0:5557", "--allow-remote"]
            + ["--curve-dir", str(empty_keys)],
            ("--curve-dir", "no_keys"),
        ),
        "serve_max_force_zero": ([*serve, "--max-force", "0"], ("--max-force",)),
        "serve_max_force_nan": ([*serve, "--max-force", "nan"], ("--max-force",)),
        "serve_max_force_step_negative": (
            [*serve, "--max-force-step", "-1"],
            ("--max-force-step",),
        ),
        "export_ridge_to_onnx": (
            ["export", "--model", str(ridge), "--out", str(d / "r.onnx")],
            ("--model", "ridge"),
        ),
    }


SERVE_FLAG_CASE_NAMES = (
    "serve_reference_index_60",
    "serve_reference_index_neg",
    "serve_reference_index_huge",
    "serve_memory_random_bytes",
    "serve_memory_missing",
    "serve_model_missing",
    "serve_model_nan",
    "serve_model_not_a_checkpoint",
    "serve_onnx_on_ridge",
    "serve_every_interface_without_allow_remote",
    "serve_remote_without_authentication",
    "serve_short_secret",
    "serve_missing_secret",
    "serve_curve_dir_without_keys",
    "serve_max_force_zero",
    "serve_max_force_nan",
    "serve_max_force_step_negative",
    "export_ridge_to_onnx",
)


@pytest.mark.parametrize("case", SERVE_FLAG_CASE_NAMES)
def test_serve_flags_are_checked_before_it_serves(env, capsys, monkeypatch, case):
    import phri_intent.runtime.server as server

    def never(*args: object, **kwargs: object) -> None:
        raise AssertionError("serve started despite a bad flag")

    monkeypatch.setattr(server, "serve", never)
    argv, names = _serve_flag_cases(env)[case]
    o = run_cli(env, argv, capsys)
    assert_named_error(o, *names)
    assert "weights_only=False" not in o.err


def test_serve_with_good_flags_reaches_serve(env, capsys, monkeypatch):
    """The refusals above are not vacuous: the same command with good flags gets to serve."""
    import phri_intent.runtime.server as server

    called: dict[str, object] = {}

    def fake(*args: object, **kwargs: object) -> server.ServeSummary:
        called.update(kwargs)
        return server.ServeSummary()

    monkeypatch.setattr(server, "serve", fake)
    argv = ["serve", "--model", str(env.model), "--reference-index", "49", "--controller", "mpc"]
    o = run_cli(env, argv, capsys)
    assert o.crashed is None and o.code == 0, o.err
    assert isinstance(called.get("server"), server.ForecastServer)
