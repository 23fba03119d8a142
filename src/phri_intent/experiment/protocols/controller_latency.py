"""Per-step latency of the controllers at batch 1, N = 50 (the latency bench's ``controller-*``).

``controller-cgt``, ``controller-mpc``, ``controller-mpc-qp`` (and ``-6dof``): one controller
step on a moving reference, with the thread's CPU-time percentiles beside the wall-time
ones (the QP's bounds: :data:`QP_SCENARIO`). Also the row statistics every latency mode
shares (:func:`latency_row`).
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np

from phri_intent.control import MPCConfig, make_controller

#: Steps run before timing starts (model forecasts or controller steps).
WARM = 50

#: The constrained scenario of ``controller-mpc-qp``: a person leads the tip along a
#: 0.1 m sine on each axis (0.3 to 0.5 Hz) with a forecast 1 cm ahead of the nominal path;
#: the robot's effort is limited to 8 N per axis, its speed to 0.17 m/s, its tip to a
#: +-0.1 m box. Unconstrained, |u_r| peaks at 7.4 / 9.6 N, |xd| at 0.15 / 0.19 m/s and the
#: forecast leaves the box near the sine's peaks: each bound is active on some steps,
#: none on all (the row records the share). OSQP at eps 1e-3, no polishing, state bounds
#: at plan steps 1, 5, 10, .., 50 (``state_every=5``), human inputs eliminated exactly.
QP_SCENARIO = {
    "force_limit": 8.0,
    "speed_limit": 0.17,
    "workspace": 0.1,
    "qp_eps": 1e-3,
    "qp_polish": False,
    "state_every": 5,
}


def latency_row(mode: str, model: str, lat: np.ndarray) -> dict[str, Any]:
    """One row of the latency record: ``steps`` and p50 / p99 / max (ms) of ``lat`` (s)."""
    ms = lat * 1e3
    return {
        "mode": mode,
        "model": model,
        "steps": int(ms.size),
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
    }


def qp_config(dof: int, *, strict: bool = False) -> MPCConfig:
    """The MPC configuration of :data:`QP_SCENARIO` for ``dof`` axes.

    ``strict``: the same bounds at :class:`MPCConfig`'s own solver settings (its default
    ``qp_eps``, polishing, state bounds at every plan step) instead of the relaxed ones.
    """
    sc = QP_SCENARIO
    relaxed = MPCConfig(
        force_limit=sc["force_limit"],
        speed_limit=sc["speed_limit"],
        workspace_lo=[-sc["workspace"]] * dof,
        workspace_hi=[sc["workspace"]] * dof,
        human_force="measured",
        qp_eps=sc["qp_eps"],
        qp_polish=bool(sc["qp_polish"]),
        state_every=int(sc["state_every"]),
        qp_time_budget_s=0.05,
    )
    if not strict:
        return relaxed
    lib = MPCConfig()
    return replace(relaxed, qp_eps=lib.qp_eps, qp_polish=lib.qp_polish, state_every=lib.state_every)


def time_controller(
    name: str, dof: int, steps: int, *, constrained: bool = False, strict: bool = False
) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """Latencies of ``steps`` controller steps at batch 1, N = 50, on a moving reference.

    ``cgt`` takes the forecast's 20th point (``effort``), ``mpc`` the whole forecast
    (``effort_trajectory``, closed form), ``constrained`` adds the bounds of
    :data:`QP_SCENARIO` (OSQP, warm-started from the last plan shifted), ``strict`` at the
    library's own solver settings (:func:`qp_config`).

    Returns:
        Wall times (s), the thread's CPU times (s) of the same steps (they leave out the
        time the thread waits for a core on a shared machine), and the QP's counters
        (share of steps with an active bound, fallbacks, mean OSQP iterations; empty for
        the unconstrained ones).
    """
    n = 50
    cfg = qp_config(dof, strict=strict) if constrained else None
    ctrl = make_controller(name, dof=dof, config=cfg)
    dt = ctrl.robot.dt
    k = np.arange(WARM + steps + n + 1)[:, None] * dt
    f = np.linspace(0.3, 0.5, dof)[None, :]
    path = 0.1 * np.sin(2 * np.pi * f * k)  # (T, d) m
    vel = np.gradient(path, dt, axis=0)
    z = np.zeros((1, 2 * dof))
    lat, cpu = [], []
    active, iters = 0, 0
    groups = ("active_force", "active_speed", "active_workspace")

    def active_now() -> float:  # episode-steps whose plan touched a bound, so far
        return sum(ctrl.diagnostics().stats.get(g, 0) for g in groups)

    for i in range(WARM + steps):
        xr, vr = path[None, i + 1 : i + n + 1], vel[None, i + 1 : i + n + 1]
        xh, vh = xr + 0.01, vr
        u_h = 200.0 * (xh[:, 19] - z[:, :dof]) - 20.0 * z[:, dof:]  # a person's pull (N)
        before = active_now()
        c0 = time.thread_time()
        t0 = time.perf_counter()
        if name == "cgt":
            u = ctrl.effort(z, path[None, i], vel[None, i], xh[:, 19], vh[:, 19])
        else:
            u = ctrl.effort_trajectory(z, xr, vr, xh, vh, u_h=u_h)
        lat.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        if constrained and i >= WARM:
            active += int(active_now() > before)
            iters += int(ctrl._qp.info.iter)  # type: ignore[attr-defined]
        z = ctrl.robot.step(z, u_h, u)
    extra: dict[str, float] = {}
    if constrained:
        stats = ctrl.diagnostics().stats
        extra = {
            "active_share": active / steps,
            "mean_osqp_iter": iters / steps,
            "fallbacks": float(stats["fallback_qp_shift"] + stats["fallback_qp_cgt"]),
        }
    return np.asarray(lat[WARM:]), np.asarray(cpu[WARM:]), extra


#: The timed cases: (dof, mode, controller, constrained, strict solver settings).
CASES: tuple[tuple[int, str, str, bool, bool], ...] = (
    (2, "cgt", "cgt", False, False),
    (2, "mpc", "mpc", False, False),
    (2, "mpc-qp", "mpc", True, False),
    (2, "mpc-qp-strict", "mpc", True, True),
    (6, "cgt", "cgt", False, False),
    (6, "mpc", "mpc", False, False),
    (6, "mpc-qp", "mpc", True, False),
)


def controller_rows(steps: int) -> list[dict[str, Any]]:
    """One latency row per :data:`CASES` entry.

    ``controller-cgt``, ``controller-mpc``, ``controller-mpc-qp`` (+ ``-6dof``) and
    ``controller-mpc-qp-strict`` (2 DoF, the QP at the library's own solver settings).
    """
    rows = []
    for dof, mode, name, qp, strict in CASES:
        suffix = "" if dof == 2 else "-6dof"
        desc = f"{name.upper()} dof={dof} N=50 batch 1"
        if qp:
            desc += ", OSQP constraints (QP_SCENARIO" + (", library settings)" if strict else ")")
        lat, cpu, extra = time_controller(name, dof, steps, constrained=qp, strict=strict)
        row = latency_row(f"controller-{mode}{suffix}", desc, lat)
        row["cpu_p50_ms"] = float(np.percentile(cpu, 50) * 1e3)
        row["cpu_p99_ms"] = float(np.percentile(cpu, 99) * 1e3)
        row.update(extra)
        rows.append(row)
    return rows
