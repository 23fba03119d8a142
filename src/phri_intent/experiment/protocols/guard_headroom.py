"""Does the effort guard ever bite in the simulations? Its headroom, and runs with and without it.

The protocol of ``bench/guard_headroom.py`` (:func:`guard_headroom`). Every configuration
of :func:`sweep` (207: ``cgt``, ``mpc``, ``imp``, ``mg`` on every trajectory and simulated
subject, with and without the panel, each with and without a constant-velocity forecast; the three
arbitration policies for ``cgt`` and ``mpc``; alpha 0.5 and 0.95; a constrained MPC; six
random robots) is simulated twice with the same seed: with the default guard
(:data:`~phri_intent.control.guard.DEFAULT_GUARD`) and with bounds of 1e12 N, which never
bite (:func:`~phri_intent.control.guard.guard_defaults`). Recorded: episodes whose arrays
differ at all between the two runs (the target: 0), the largest effort and the largest
change of effort per step seen without the guard (the first step's change from rest
included), their ratios to the bounds, and the largest difference of f_RMS (eq. 15).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from phri_intent.control import ArbitrationConfig, CGTConfig, MPCConfig
from phri_intent.control.guard import DEFAULT_GUARD, EffortGuardConfig, guard_defaults
from phri_intent.metrics import f_rms
from phri_intent.operator import SUBJECTS
from phri_intent.predict.baselines import make_baseline
from phri_intent.sim import SimConfig, simulate
from phri_intent.sim.robots import random_robots
from phri_intent.tasks import TRAJECTORIES

#: Bounds that never bite (finite, as every guard's are).
LOOSE = EffortGuardConfig(max_force_n=1e12, max_force_step_n=1e12)


def sweep(episodes: int = 3) -> Iterator[tuple[str, SimConfig, bool]]:
    """``(name, config, also without a forecast)`` of every configuration checked."""
    for ctrl in ("cgt", "mpc", "imp", "mg"):
        for traj in TRAJECTORIES:
            for subj in SUBJECTS:
                for obj in (None, "panel"):
                    cfg = SimConfig(traj, subj, ctrl, episodes=episodes, seed=21, obj=obj)
                    yield f"{ctrl}-{traj}-{subj}-{obj or 'none'}", cfg, True
    for pol in ("fixed", "force", "confidence"):
        for ctrl in ("cgt", "mpc"):
            arb = ArbitrationConfig(policy=pol)
            cfg = SimConfig("curved", "hasty", ctrl, episodes=episodes, seed=2, arbitration=arb)
            yield f"arbitrated-{pol}-{ctrl}", cfg, False
    for a in (0.5, 0.95):
        game = CGTConfig.paper(2, alpha=a)
        yield (
            f"cgt-alpha-{a}",
            SimConfig("sine", "firm", "cgt", episodes=episodes, seed=4, controller_config=game),
            True,
        )
    mpc = MPCConfig(force_limit=30.0, qp_time_budget_s=1.0)
    cfg = SimConfig("linear", "base", "mpc", episodes=2, seed=4, controller_config=mpc)
    yield "mpc-constrained", cfg, False
    for r in random_robots(6, seed=3):
        yield (
            f"robot-{r.name}",
            SimConfig("curved", "base", episodes=2, seed=5, **r.sim_kwargs()),
            False,
        )


def guard_headroom(episodes: int = 3, limit: int | None = None) -> dict[str, Any]:
    """Simulate every configuration of :func:`sweep` with and without the guard.

    Args:
        episodes: Episodes per configuration (the random robots and the constrained MPC: 2).
        limit: Check only the first ``limit`` configurations (None: all).

    Returns:
        The record (see the module docstring).
    """
    t0 = time.perf_counter()
    runs = differing = n_eps = n_cfg = 0
    differing_configs: list[str] = []
    max_u = max_du = max_df = 0.0
    by_controller: dict[str, dict[str, float]] = {}
    for name, cfg, plain_too in sweep(episodes):
        if limit is not None and n_cfg >= limit:
            break
        n_cfg += 1
        cv = make_baseline("constant-velocity", cfg.layout)
        for pred in (None, cv) if plain_too else (cv,):
            on = simulate(cfg, pred)
            with guard_defaults(LOOSE):
                off = simulate(cfg, pred)
            runs += 1
            for a, b in zip(on, off, strict=True):
                n_eps += 1
                same = all(
                    getattr(a, f).tobytes() == getattr(b, f).tobytes()
                    for f in ("t", "x", "xd", "u_h", "u_r")
                )
                differing += not same
                if not same and name not in differing_configs:
                    differing_configs.append(name)
                u = b.u_r
                peak = float(np.abs(u).max())
                step = max(float(np.abs(np.diff(u, axis=0)).max()), float(np.abs(u[0]).max()))
                max_u, max_du = max(max_u, peak), max(max_du, step)
                max_df = max(max_df, abs(f_rms(a.u_h, a.t) - f_rms(b.u_h, b.t)))
                c = by_controller.setdefault(cfg.controller, {"max_abs_u_r_n": 0.0})
                c["max_abs_u_r_n"] = max(c["max_abs_u_r_n"], peak)
                c["max_abs_du_r_n_per_step"] = max(c.get("max_abs_du_r_n_per_step", 0.0), step)
    g = DEFAULT_GUARD
    return {
        "configurations": n_cfg,
        "runs": runs,
        "episodes": n_eps,
        "episodes_differing": differing,
        "differing_configurations": differing_configs,
        "max_abs_u_r_n": max_u,
        "max_abs_du_r_n_per_step": max_du,
        "max_force_n": g.max_force_n,
        "max_force_step_n": g.max_force_step_n,
        "force_headroom": g.max_force_n / max_u if max_u else None,
        "step_headroom": g.max_force_step_n / max_du if max_du else None,
        "f_rms_max_abs_diff_n": max_df,
        "by_controller": by_controller,
        "config": {"episodes": episodes, "seed": "per configuration (21, 2, 4, 5)"},
        "wall_s": time.perf_counter() - t0,
    }
