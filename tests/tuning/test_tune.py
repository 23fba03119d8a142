"""Tests of the Optuna search: shared journal / PostgreSQL studies, dead workers, bad input.

Most tests inject a fake trainer (instant, deterministic per-epoch errors) so that they
test the search machinery, not the network; one test runs the real ``train_model`` on a
tiny model.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import numpy as np
import optuna
import pytest
import torch
from optuna.trial import TrialState

from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.data.layout import FeatureLayout
from phri_intent.training.config import load_preset
from phri_intent.training.loop import EpochStats
from phri_intent.training.window import TrainResult
from phri_intent.tuning import (
    SearchSpace,
    TuneConfig,
    TuneError,
    best_config,
    configs_from_params,
    fail_dead_trials,
    load_tuned_study,
    open_storage,
    tune,
    write_best_config,
)
from phri_intent.tuning.workers import worker_identity

torch.set_num_threads(1)
optuna.logging.set_verbosity(optuna.logging.WARNING)

LAYOUT = FeatureLayout(dof=2, window=10, horizon=5)
SRC = str(Path(__file__).resolve().parents[2] / "src")


def make_episodes(n: int = 4, length: int = 60, seed: int = 0) -> list[Episode]:
    rng = np.random.default_rng(seed)
    eps = []
    for i in range(n):
        t = np.arange(length) * 0.008
        xd = np.cumsum(rng.normal(0, 0.01, (length, 2)), axis=0)
        x = np.cumsum(xd, axis=0) * 0.008
        nan = np.full((length, 2), np.nan)
        eps.append(
            Episode(
                t=t,
                x=x,
                xd=xd,
                u_h=rng.normal(0, 1, (length, 2)),
                u_r=nan,
                x_ref_r=x + 0.01,
                x_ref_h=nan,
                meta=EpisodeMeta(f"ep{i}"),
            )
        )
    return eps


def fake_trainer(train_eps, val_eps, *, model_config, train_config, layout, on_epoch=None):
    """Instant 'training': the validation error is a smooth function of the settings."""
    assert not {e.meta.episode_id for e in train_eps} & {e.meta.episode_id for e in val_eps}
    base = 1.0 + abs(math.log10(train_config.lr) + 2.5) + 0.01 * model_config.hidden
    history = []
    for epoch in range(train_config.epochs + 1):
        stats = EpochStats(epoch, 1.0, base * (1.0 + 1.0 / (epoch + 1)), train_config.lr, 0.0)
        history.append(stats)
        if on_epoch is not None:
            on_epoch(stats)
    best = int(np.argmin([s.val_e_rms_mm for s in history]))
    return TrainResult(predictor=None, history=history, best_epoch=best)  # type: ignore[arg-type]


@pytest.fixture
def preset(tmp_path: Path) -> Path:
    p = tmp_path / "tiny.toml"
    p.write_text(
        "[model]\nhidden = 8\nlayers = 1\nfc = [8]\n\n"
        "[train]\nepochs = 3\nbatch_size = 32\nlr = 1e-3\nstride = 5\nval_stride = 5\nseed = 0\n"
    )
    return p


SPACE = SearchSpace(hidden=(4, 8, 16), layers=(1, 2), decay_epochs=(1, 3))
NO_PRUNE = TuneConfig(space=SPACE, pruner_startup_trials=1000)


def run_fake(tmp_path: Path, preset: Path, **kw):
    args = dict(
        n_trials=4,
        storage=str(tmp_path / "s.journal"),
        study_name="s",
        base_preset=preset,
        seed=1,
        config=NO_PRUNE,
        layout=LAYOUT,
        trainer=fake_trainer,
    )
    args.update(kw)
    return tune(make_episodes(), **args)


# ------------------------------------------------------------------------------------------
# In-process search


def test_search_finishes_budget_and_best_config_round_trips(tmp_path, preset):
    study = run_fake(tmp_path, preset, n_trials=5)
    trials = study.get_trials()
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 5
    assert set(trials[0].params) == {
        "lr",
        "lr_final_factor",
        "lr_decay_epochs",
        "optimizer",
        "hidden",
        "layers",
    }
    for t in trials:
        assert 1e-4 <= t.params["lr"] <= 1e-2
        assert t.params["hidden"] in (4, 8, 16)
        assert 1 <= t.params["lr_decay_epochs"] <= 3  # clipped by the preset's 3 epochs
        # The fake trainer's best epoch is the last; its error is base * (1 + 1/4).
        expected = (1 + abs(math.log10(t.params["lr"]) + 2.5) + 0.01 * t.params["hidden"]) * 1.25
        assert t.value == pytest.approx(expected)
    # Running the same worker again adds nothing: the study already holds 5 trials.
    again = run_fake(tmp_path, preset, n_trials=5)
    assert len(again.get_trials()) == 5
    # ... and a larger budget adds exactly the difference.
    assert len(run_fake(tmp_path, preset, n_trials=7).get_trials()) == 7

    model, train, best = best_config(str(tmp_path / "s.journal"), "s")
    all_trials = load_tuned_study(str(tmp_path / "s.journal"), "s").get_trials()
    assert best.value == min(t.value for t in all_trials)
    assert (model.hidden, model.layers) == (best.params["hidden"], best.params["layers"])
    assert train.lr == best.params["lr"] and train.optimizer == best.params["optimizer"]
    assert train.stride == 5 and model.fc == (8,)  # the rest comes from the base preset

    out = write_best_config(str(tmp_path / "s.journal"), "s", tmp_path / "best.toml")
    m2, t2 = load_preset(out)
    assert (m2, t2) == (model, train)
    with pytest.raises(TuneError, match="exists"):
        write_best_config(str(tmp_path / "s.journal"), "s", out)


def test_same_seed_reproduces_the_search(tmp_path, preset):
    a = run_fake(tmp_path, preset, storage=str(tmp_path / "a.journal"), n_trials=3)
    b = run_fake(tmp_path, preset, storage=str(tmp_path / "b.journal"), n_trials=3)
    c = run_fake(tmp_path, preset, storage=str(tmp_path / "c.journal"), n_trials=3, seed=2)
    pa, pb, pc = ([t.params for t in s.get_trials()] for s in (a, b, c))
    assert pa == pb
    assert pa != pc


def test_median_pruner_stops_bad_trials(tmp_path, preset):
    def trainer(train_eps, val_eps, *, model_config, train_config, layout, on_epoch=None):
        # Good trials (lr < 1e-3) improve per epoch, bad ones stay high.
        good = train_config.lr < 1e-3
        history = []
        for epoch in range(train_config.epochs + 1):
            v = (1.0 / (epoch + 1)) if good else 10.0
            stats = EpochStats(epoch, 1.0, v, train_config.lr, 0.0)
            history.append(stats)
            if on_epoch is not None:
                on_epoch(stats)
        return TrainResult(predictor=None, history=history, best_epoch=len(history) - 1)  # type: ignore[arg-type]

    cfg = TuneConfig(space=SPACE, pruner_startup_trials=1, pruner_warmup_epochs=0)
    study = run_fake(tmp_path, preset, n_trials=12, config=cfg, trainer=trainer)
    states = {t.number: t.state for t in study.get_trials()}
    assert len(states) == 12
    pruned = [t for t in study.get_trials() if t.state == TrialState.PRUNED]
    complete = [t for t in study.get_trials() if t.state == TrialState.COMPLETE]
    assert pruned, "no trial was pruned"
    # Only trials worse than the median get pruned, and they stop at the first epoch.
    assert all(t.params["lr"] >= 1e-3 for t in pruned)
    assert all(max(t.intermediate_values) == 1 for t in pruned)
    assert any(t.params["lr"] < 1e-3 for t in complete)


def test_real_train_model_tiny(tmp_path, preset):
    study = tune(
        make_episodes(n=3, length=80),
        n_trials=2,
        storage=str(tmp_path / "r.journal"),
        study_name="real",
        base_preset=preset,
        seed=0,
        config=TuneConfig(space=SearchSpace(hidden=(4, 8), layers=(1, 2)), val_fraction=0.34),
        layout=LAYOUT,
    )
    trials = study.get_trials()
    assert len(trials) == 2
    assert all(t.state in (TrialState.COMPLETE, TrialState.PRUNED) for t in trials)
    done = [t for t in trials if t.state == TrialState.COMPLETE]
    assert done and all(math.isfinite(t.value) and t.value > 0 for t in done)
    assert all(0 <= t.user_attrs["best_epoch"] <= 3 for t in done)


# ------------------------------------------------------------------------------------------
# Bad input


def test_unreachable_postgres_fails_fast():
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    with pytest.raises(TuneError, match=r"cannot reach storage .*127\.0\.0\.1") as exc:
        open_storage(f"postgresql://u:secret@127.0.0.1:{port}/db", connect_timeout=3)
    assert time.monotonic() - t0 < 15
    assert "secret" not in str(exc.value)  # password masked


def test_bad_storage_specs(tmp_path):
    with pytest.raises(TuneError, match="unsupported scheme 'http'"):
        open_storage("http://example.org/x")
    with pytest.raises(TuneError, match="does not exist"):
        open_storage(str(tmp_path / "missing" / "s.journal"))
    with pytest.raises(TuneError, match="is a directory"):
        open_storage(str(tmp_path))


def test_study_with_other_search_space_is_refused(tmp_path, preset):
    run_fake(tmp_path, preset, n_trials=1)
    other = TuneConfig(space=SearchSpace(hidden=(4, 8, 16), layers=(1, 2), lr=(1e-3, 1e-1)))
    with pytest.raises(TuneError, match=r"different search.*space\.lr"):
        run_fake(tmp_path, preset, n_trials=2, config=other)
    with pytest.raises(TuneError, match=r"different search.*train_episodes"):
        tune(
            make_episodes(seed=5),
            n_trials=2,
            storage=str(tmp_path / "s.journal"),
            study_name="s",
            base_preset=preset,
            config=NO_PRUNE,
            layout=LAYOUT,
            trainer=fake_trainer,
        )
    # The refused workers added no trial.
    assert len(load_tuned_study(str(tmp_path / "s.journal"), "s").get_trials()) == 1


def test_best_without_complete_trial_and_missing_study(tmp_path, preset):
    storage = str(tmp_path / "s.journal")

    def failing(*args, **kwargs):
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        run_fake(tmp_path, preset, n_trials=1, trainer=failing)
    with pytest.raises(TuneError, match=r"no complete trial.*FAIL"):
        best_config(storage, "s")
    with pytest.raises(TuneError, match=r"no study named 'nope'.*\['s'\]"):
        write_best_config(storage, "nope", tmp_path / "out.toml")


def test_argument_validation(tmp_path, preset):
    with pytest.raises(ValueError, match="n_trials"):
        run_fake(tmp_path, preset, n_trials=0)
    with pytest.raises(TuneError, match=">= 2 episodes"):
        tune(make_episodes(n=1), n_trials=1, storage=None, study_name="x", trainer=fake_trainer)
    with pytest.raises(ValueError, match="search.optimizers"):
        SearchSpace(optimizers=("lbfgs",))
    with pytest.raises(ValueError, match="search.lr"):
        SearchSpace(lr=(1e-2, 1e-4))
    with pytest.raises(ValueError, match="grace_period"):
        TuneConfig(heartbeat_interval=30, grace_period=10)
    with pytest.raises(ValueError, match="unknown trial parameter"):
        configs_from_params({"momentum": 0.5}, *load_preset(preset))


# ------------------------------------------------------------------------------------------
# Several worker processes

WORKER = textwrap.dedent(
    """
    import math, os, sys, time
    from pathlib import Path
    import numpy as np, optuna, torch
    torch.set_num_threads(1)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sys.path.insert(0, {tests!r})
    from test_tune import LAYOUT, NO_PRUNE, make_episodes, fake_trainer
    from phri_intent.tuning import tune

    storage, study, n_trials, run_dir, mode, workers = sys.argv[1:7]
    run_dir = Path(run_dir)
    (run_dir / f"ready-{{os.getpid()}}").touch()

    def trainer(*args, **kwargs):
        with open(run_dir / "calls.log", "a") as f:
            f.write(f"{{os.getpid()}} {{kwargs['train_config'].lr!r}}\\n")
        if mode == "hang":
            (run_dir / "started").touch()
            time.sleep(120)
        # Wait until every worker is up, so that all of them take part.
        t0 = time.monotonic()
        while len(list(run_dir.glob("ready-*"))) < int(workers) and time.monotonic() - t0 < 60:
            time.sleep(0.05)
        time.sleep(0.3)
        return fake_trainer(*args, **kwargs)

    tune(make_episodes(), n_trials=int(n_trials), storage=storage, study_name=study,
         base_preset=sys.argv[7], seed=0, config=NO_PRUNE, layout=LAYOUT, trainer=trainer)
    """
)


def start_worker(tmp_path, storage, study, n_trials, mode, workers, preset):
    script = tmp_path / "worker.py"
    if not script.exists():
        script.write_text(WORKER.format(tests=str(Path(__file__).parent)))
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.Popen(
        [
            sys.executable,
            str(script),
            storage,
            study,
            str(n_trials),
            str(tmp_path),
            mode,
            str(workers),
            str(preset),
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def check_shared_budget(tmp_path, storage, study_name, n_trials, preset):
    procs = [
        start_worker(tmp_path, storage, study_name, n_trials, "ok", 2, preset) for _ in range(2)
    ]
    for p in procs:
        out, _ = p.communicate(timeout=120)
        assert p.returncode == 0, out
    study = load_tuned_study(storage, study_name)
    trials = study.get_trials()
    assert len(trials) == n_trials
    assert sorted(t.number for t in trials) == list(range(n_trials))
    assert all(t.state == TrialState.COMPLETE for t in trials)
    # Each trial was trained exactly once: one trainer call per trial, distinct settings.
    calls = (tmp_path / "calls.log").read_text().split()
    lrs = [float(v) for v in calls[1::2]]
    assert len(lrs) == n_trials
    assert sorted(lrs) == sorted(t.params["lr"] for t in trials)
    assert len(set(lrs)) == n_trials
    # Both workers ran trials.
    pids = {t.user_attrs["phri_worker"]["pid"] for t in trials}
    assert pids == {p.pid for p in procs}


def test_two_workers_share_one_journal(tmp_path, preset):
    check_shared_budget(tmp_path, str(tmp_path / "shared.journal"), "shared", 6, preset)


@pytest.mark.postgres
def test_two_workers_share_one_postgres_study(tmp_path, preset):
    check_shared_budget(tmp_path, postgres_url(), f"pg-{uuid.uuid4().hex[:8]}", 6, preset)


def test_worker_killed_mid_trial_leaves_study_usable(tmp_path, preset):
    storage = str(tmp_path / "k.journal")
    p = start_worker(tmp_path, storage, "k", 3, "hang", 1, preset)
    t0 = time.monotonic()
    while not (tmp_path / "started").exists():
        assert p.poll() is None, p.communicate()[0]
        assert time.monotonic() - t0 < 60, "worker did not start its trial"
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=10)
    study = load_tuned_study(storage, "k")
    assert [t.state for t in study.get_trials()] == [TrialState.RUNNING]
    assert fail_dead_trials(study) == [0]
    assert study.get_trials()[0].state == TrialState.FAIL
    # A new worker then completes the budget; the failed trial does not count.
    study = run_fake(tmp_path, preset, storage=storage, study_name="k", n_trials=3, seed=0)
    states = [t.state for t in study.get_trials()]
    assert states == [TrialState.FAIL] + [TrialState.COMPLETE] * 3


def postgres_url() -> str:
    url = os.environ.get("PHRI_TEST_POSTGRES_URL")
    if not url:
        pytest.skip(
            "PHRI_TEST_POSTGRES_URL is not set; start a throwaway server with "
            "`source .ci/postgres.sh` to run the PostgreSQL tests"
        )
    return url


@pytest.mark.parametrize("kind", ["journal", pytest.param("postgres", marks=pytest.mark.postgres)])
def test_new_worker_fails_dead_trial_by_itself(tmp_path, preset, kind):
    storage = str(tmp_path / "k.journal") if kind == "journal" else postgres_url()
    name = f"k-{uuid.uuid4().hex[:8]}"
    p = start_worker(tmp_path, storage, name, 2, "hang", 1, preset)
    t0 = time.monotonic()
    while not (tmp_path / "started").exists():
        assert p.poll() is None, p.communicate()[0]
        assert time.monotonic() - t0 < 60
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=10)
    study = run_fake(tmp_path, preset, storage=storage, study_name=name, n_trials=2, seed=0)
    assert [t.state for t in study.get_trials()] == [TrialState.FAIL] + [TrialState.COMPLETE] * 2


def dead_worker_identity() -> dict:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    ident = worker_identity()
    ident.update(pid=p.pid, start=None)
    return ident


def test_fail_dead_trials_by_heartbeat_and_by_pid(tmp_path, preset):
    run_fake(tmp_path, preset, n_trials=1)
    study = load_tuned_study(str(tmp_path / "s.journal"), "s")
    other_host = {"host": "elsewhere", "boot": "x", "pid": 1, "start": None}
    stale, fresh, dead, alive = (study.ask() for _ in range(4))
    stale.set_user_attr("phri_worker", other_host)
    stale.set_user_attr("phri_heartbeat", time.time() - 1000)
    fresh.set_user_attr("phri_worker", other_host)
    fresh.set_user_attr("phri_heartbeat", time.time())
    dead.set_user_attr("phri_worker", dead_worker_identity())
    alive.set_user_attr("phri_worker", worker_identity())
    assert sorted(fail_dead_trials(study, grace_period=120)) == [stale.number, dead.number]
    states = {t.number: t.state for t in study.get_trials()}
    assert states[fresh.number] == states[alive.number] == TrialState.RUNNING
    assert states[stale.number] == states[dead.number] == TrialState.FAIL


def test_reservation_of_dead_worker_is_taken_over(tmp_path, preset):
    run_fake(tmp_path, preset, n_trials=1)
    study = load_tuned_study(str(tmp_path / "s.journal"), "s")
    # A worker reserved a trial (WAITING) and died before starting it.
    study.enqueue_trial({}, user_attrs={"phri_worker": dead_worker_identity()})
    study = run_fake(tmp_path, preset, n_trials=2)
    trials = study.get_trials()
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 2
    assert trials[1].user_attrs["phri_worker"]["pid"] == os.getpid()


def test_tiny_search_on_real_recordings(tmp_path):
    root = Path(os.environ.get("PHRI_SHARED_DATA", "/work/shared/data")) / "real"
    if not root.is_dir():
        pytest.skip(f"real recordings not found at {root} (set PHRI_SHARED_DATA)")
    from phri_intent.data.io import load_episodes

    eps = load_episodes([root / "davide"])[:3]
    p = tmp_path / "tiny.toml"
    p.write_text(
        "[model]\nhidden = 8\nlayers = 1\nfc = [8]\n\n"
        "[train]\nepochs = 1\nbatch_size = 64\nstride = 40\nval_stride = 40\nseed = 0\n"
    )
    study = tune(
        eps,
        n_trials=2,
        storage=str(tmp_path / "real.journal"),
        study_name="real",
        base_preset=p,
        config=TuneConfig(space=SearchSpace(hidden=(4, 8), layers=(1, 1)), val_fraction=0.34),
    )
    done = [t for t in study.get_trials() if t.state == TrialState.COMPLETE]
    assert len(done) == 2
    # Sub-mm to a few cm: the e_RMS of a 0.4 s forecast of a person's hand motion.
    assert all(0.05 < t.value < 50.0 for t in done)
    model, train, _ = best_config(str(tmp_path / "real.journal"), "real")
    assert model.hidden in (4, 8) and train.epochs == 1


def test_best_on_a_missing_storage_creates_nothing(tmp_path: Path) -> None:
    """``tune --best`` reads: a mistyped journal or SQLite file is refused, not created."""
    from phri_intent.tuning.best import write_best_config
    from phri_intent.tuning.storage import TuneError

    for storage in (str(tmp_path / "typo.log"), f"sqlite:///{tmp_path / 'typo.db'}"):
        with pytest.raises(TuneError, match="no study named 's'.*typo.*nothing was created"):
            write_best_config(storage, "s", tmp_path / "best.toml")
    assert list(tmp_path.iterdir()) == []
