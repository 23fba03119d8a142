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
