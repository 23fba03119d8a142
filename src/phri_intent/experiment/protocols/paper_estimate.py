"""How long ``reproduce --preset paper`` takes here, extrapolated from measured fractions.

A full paper run is days on a 2-core CPU, so this measures its unit costs on this machine
and multiplies them by what the preset does:

- one training batch of the paper's model (3 x 250 LSTM, FC 250-200, batch 64, forward,
  backward and step) and one forward batch (validation, scoring, FC-only fine-tuning);
- one closed-loop forecast of the whole batch of episodes in the loop, at two batch sizes
  (linear in between);
- the counts: windows per epoch (stride 1), epochs, episodes and steps per collection,
  taken from a real D_0 of the preset (simulated without a model: about a second).

Simulation without the forecast, baselines, checkpoints and the report are left out
(seconds against hours). The result is an estimate and says so.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import torch

from phri_intent.data.layout import FeatureLayout
from phri_intent.data.windows import make_windows
from phri_intent.experiment.paper.config import experiment_preset
from phri_intent.experiment.paper.iterate import collect_training
from phri_intent.experiment.paper.transfer_cases import ABSOLUTE_EPOCH_FACTOR
from phri_intent.predict.window import LSTMPredictor, fit_normalizer
from phri_intent.training.config import load_preset


def _timed(fn: Any, n: int) -> float:
    """Process CPU seconds per call of ``fn`` (after one warm-up call).

    On one thread that is the wall time of a machine running nothing else, also when other
    processes share the cores while measuring.
    """
    fn()  # warm-up
    t0 = time.process_time()
    for _ in range(n):
        fn()
    return (time.process_time() - t0) / n


def estimate_paper(*, batches: int = 6, steps: int = 20) -> dict[str, Any]:
    """Measure the unit costs and extrapolate each stage of the paper preset (hours).

    Everything is timed on one torch thread, in process CPU time (see :func:`_timed`): the
    estimate is for one core; the paper's own figure is 45 min per iteration on a GPU.

    Args:
        batches: Training batches timed.
        steps: Closed-loop forecasts timed per batch size.

    Returns:
        ``unit_s`` (the measured costs), ``counts``, ``stages_h`` (per stage), ``total_h``,
        ``per_iteration_min`` and ``note``.
    """
    cfg = experiment_preset("paper")
    model_cfg, train_cfg = load_preset(cfg.preset)
    layout = FeatureLayout()
    torch.set_num_threads(1)
    d0 = collect_training(cfg, seed=0, predictor=None)
    train_w = make_windows(d0.train, layout, stride=cfg.window_stride)
    val_w = make_windows(d0.val, layout, stride=train_cfg.val_stride)
    steps_per_collection = max(len(e) for e in d0.train)
    windows_per_episode = len(train_w) / len(d0.train)
    norm = fit_normalizer(train_w.features[:4096], train_w.target[:4096], layout, model_cfg)
    pred = LSTMPredictor(model_cfg, layout, norm)
    module = pred.module
    opt = torch.optim.Adam(module.parameters(), lr=train_cfg.lr)
    b = train_cfg.batch_size
    f = torch.as_tensor(train_w.features[:b], dtype=torch.float32)
    t = torch.as_tensor(train_w.target[:b], dtype=torch.float32)

    def train_batch() -> None:
        y = module.core(module.encode_inputs(f))
        loss = torch.mean((y - module.encode_target(f, t)) ** 2)
        opt.zero_grad()
        loss.backward()
        opt.step()

    module.train()
    train_s = _timed(train_batch, batches)
    module.eval()
    fwd_s = _timed(lambda: pred.predict(train_w.features[:b]), batches)
    loop_s = {}
    for n in (16, 64):
        x = np.repeat(train_w.features[:1], n, axis=0)
        with torch.inference_mode():
            loop_s[n] = _timed(lambda x=x: pred.predict(x), steps)
    slope = (loop_s[64] - loop_s[16]) / 48

    def loop_h(episodes: int) -> float:
        per_step = loop_s[16] + slope * (episodes - 16)
        return per_step * steps_per_collection / 3600

    def train_h(windows: float, epochs: int, per_batch: float) -> float:
        return math.ceil(windows / b) * epochs * per_batch / 3600

    n_traj = len(cfg.trajectories)
    ep_train = cfg.episodes_per_trajectory * n_traj
    ep_val = cfg.val_episodes_per_trajectory * n_traj
    ep_test = cfg.test_episodes_per_trajectory * n_traj
    epochs = train_cfg.epochs
    wpe = windows_per_episode
    val_windows = len(val_w)
    test_windows = ep_test * wpe  # scored at stride 1, like validation
    iteration = (
        train_h(ep_train * wpe, epochs, train_s)
        + train_h(val_windows, epochs + 1, fwd_s)
        + loop_h(ep_train + ep_val + ep_test)
        + train_h(test_windows, 1, fwd_s)
    )
    iterations = cfg.max_iterations * iteration - loop_h(ep_train + ep_val)  # last: test only
    tl_eps = cfg.transfer_episodes_per_trajectory
    tl_test = cfg.transfer_test_episodes_per_trajectory

    def finetune_h(trajs: int) -> float:
        # FC-only: the LSTM runs forward (no backward); scoring before and after.
        return train_h(tl_eps * trajs * wpe, cfg.transfer_epochs, fwd_s) + train_h(
            2 * tl_test * trajs * wpe, 1, fwd_s
        )

    per_tl = tl_eps + 1 + tl_test
    case_i = (
        loop_h(per_tl)
        + 2 * finetune_h(1)
        + loop_h(ep_train + ep_val)
        + train_h(ep_train * wpe, epochs * ABSOLUTE_EPOCH_FACTOR, train_s)
        + train_h(val_windows, epochs * ABSOLUTE_EPOCH_FACTOR + 1, fwd_s)
    )
    n_sub = len(cfg.transfer_subjects)
    case_ii = loop_h(per_tl * n_traj * n_sub) + n_sub * finetune_h(n_traj)
    case_iii = loop_h(per_tl * n_traj) + finetune_h(n_traj)
    trials = cfg.controller_trials_per_trajectory * n_traj
    controllers = 4 * loop_h(trials)  # CGT+TL and three MPC rows read the forecast
    stages = {
        "iterations": iterations,
        "case_I": case_i,
        "case_II": case_ii,
        "case_III": case_iii,
        "controllers": controllers,
    }
    total = float(sum(stages.values()))
    return {
        "preset": "paper",
        "threads": 1,
        "clock": "process CPU time on one thread (the wall time of an idle core)",
        "unit_s": {
            "train_batch": train_s,
            "forward_batch": fwd_s,
            "loop_forecast": {str(k): v for k, v in loop_s.items()},
        },
        "counts": {
            "train_windows_per_iteration": int(ep_train * wpe),
            "val_windows": int(val_windows),
            "epochs": epochs,
            "steps_per_collection": int(steps_per_collection),
            "episodes_in_the_loop_per_iteration": ep_train + ep_val + ep_test,
        },
        "stages_h": stages,
        "total_h": total,
        "per_iteration_min": 60 * iteration,
        "note": "extrapolated from measured unit costs (training and forward batches, "
        "in-loop forecasts) times the preset's counts; not a measured paper run",
    }
