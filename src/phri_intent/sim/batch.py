"""Simulated trials from configurations: tasks, people and controller into the closed loop.

:func:`simulate` and :func:`simulate_many` draw each episode's task and person from its own
child of ``np.random.SeedSequence(seed)`` (:func:`episode_rngs`), build the controller of
the configuration, run them through :func:`phri_intent.sim.loop.closed_loop` and return the
recorded :class:`~phri_intent.data.episode.Episode` of every trial.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np

from phri_intent import operator as operator_model
from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.predict.base import Predictor
from phri_intent.predict.guard import ForecastGuard
from phri_intent.sim.config import SimConfig, check_predictor
from phri_intent.sim.loop import closed_loop
from phri_intent.tasks.draw import make_task
from phri_intent.tasks.instance import pad_task

#: torch threads the predictor in the loop runs on. Its batch (one window per episode, tens
#: of episodes) is too small for a second thread to pay: on this 2-core machine two threads
#: took 1.5x the CPU time of one for the same wall time, and 20-50x the wall time when
#: other processes held the cores (OpenMP's threads spin while they wait); the second
#: core is better used by another process.
LOOP_THREADS = 1


@contextmanager
def loop_inference() -> Iterator[None]:
    """Run torch at :data:`LOOP_THREADS` threads, in inference mode, if torch is loaded.

    A predictor that runs on torch has loaded it; without torch this does nothing.
    """
    torch = sys.modules.get("torch")
    if torch is None:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(LOOP_THREADS)
    try:
        with torch.inference_mode():
            yield
    finally:
        torch.set_num_threads(before)


def episode_rngs(seed: int, episodes: int) -> list[tuple[np.random.Generator, np.random.Generator]]:
    """Per-episode (task, operator) generators: child b of ``SeedSequence(seed)``, split in two.

    Child b does not depend on how many episodes are spawned, so episode b's task and noise
    are the same in any batch size.
    """
    out = []
    for child in np.random.SeedSequence(seed).spawn(episodes):
        task_ss, op_ss = child.spawn(2)
        out.append((np.random.default_rng(task_ss), np.random.default_rng(op_ss)))
    return out


def simulate(
    config: SimConfig,
    predictor: Predictor | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
    controller_log: list[dict[str, Any]] | None = None,
    guard: ForecastGuard | None = None,
) -> list[Episode]:
    """Simulate ``config.episodes`` trials of the closed loop.

    Args:
        config: What to simulate.
        predictor: Forecaster of the person's motion in the loop (only consulted by
            controllers that use a human reference, i.e. the CGT). None: the CGT takes the
            nominal reference as the human's (how the paper records D_0).
        progress: Called with (steps done, total steps) every few hundred steps and at the end.
        controller_log: If a list, one dict per vectorised loop is appended:
            ``episode_ids`` (its episodes in batch order), ``stats`` (the controller's
            counters: fallbacks, active constraints, alpha steps; empty for a controller that
            keeps none) and ``alpha`` ((T, B) per-step alpha of an arbitrated controller, or
            None), and ``guard`` (the guard's counters, when a guard ran).
        guard: A forecast guard between the forecast and the controller
            (:class:`phri_intent.predict.guard.ForecastGuard`), or None.

    Returns:
        One episode per trial in batch order, each trimmed to its own length: its task's, or
        longer when the subject needs longer to finish
        (:func:`phri_intent.operator.required_duration`; the reference is held meanwhile).

    Raises:
        ValueError: The predictor does not fit the configuration, or returns the wrong shape.
    """
    return _run([config], predictor, progress, controller_log, guard)


def _loop_key(c: SimConfig) -> tuple[object, ...]:
    """What episodes must share to run in one vectorised loop."""
    return (
        c.controller,
        c.obj,
        c.dof,
        c.dt,
        c.window,
        c.horizon,
        c.reference_index,
        id(c.controller_config),
        id(c.impedance),
        id(c.arbitration),
    )


def simulate_many(
    configs: Sequence[SimConfig],
    predictor: Predictor | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
    controller_log: list[dict[str, Any]] | None = None,
    guard: ForecastGuard | None = None,
) -> list[Episode]:
    """Simulate several configurations (e.g. one per trajectory or subject) at once.

    Configurations that share the controller, object and loop settings run in ONE
    vectorised loop, so the predictor is called once per step for all of them; each
    episode is the same as :func:`simulate` of its own configuration would give.

    Args:
        configs: The batches to simulate.
        predictor: As in :func:`simulate`.
        progress: Called with (steps done, total steps) summed over the vectorised loops;
            the total counts the loops not yet started as long as the one running (an
            estimate until the last loop starts).
        controller_log: As in :func:`simulate` (one entry per vectorised loop).
        guard: As in :func:`simulate` (reset for each vectorised loop).

    Returns:
        All episodes, in the order of ``configs`` and, inside one, of its batch.
    """
    groups: dict[tuple[object, ...], list[int]] = {}
    for n, c in enumerate(configs):
        groups.setdefault(_loop_key(c), []).append(n)
    by_config: dict[int, list[Episode]] = {}
    finished = 0  # steps of the loops already run
    for g, members in enumerate(groups.values()):
        step_progress = None
        if progress is not None:
            left, before = len(groups) - g - 1, finished

            def step_progress(done: int, total: int, left: int = left, b: int = before) -> None:
                progress(b + done, b + total * (1 + left))

        eps = _run([configs[n] for n in members], predictor, step_progress, controller_log, guard)
        finished += max(len(ep) for ep in eps)
        pos = 0
        for n in members:
            by_config[n] = eps[pos : pos + configs[n].episodes]
            pos += configs[n].episodes
    return [ep for n in range(len(configs)) for ep in by_config[n]]


def _run(
    configs: Sequence[SimConfig],
    predictor: Predictor | None,
    progress: Callable[[int, int], None] | None,
    controller_log: list[dict[str, Any]] | None = None,
    guard: ForecastGuard | None = None,
) -> list[Episode]:
    """One vectorised loop over every episode of ``configs`` (which share :func:`_loop_key`)."""
    config = configs[0]
    ctrl = config.make_controller()
    robot = ctrl.robot
    use_pred = predictor is not None and ctrl.uses_human_reference
    if predictor is not None:
        for c in configs:
            check_predictor(c, predictor)
    pred_name = predictor.name if use_pred and predictor is not None else "none"
    d = config.dof
    dt = robot.dt

    # One entry per episode: (its config, its index in that config's batch, rngs).
    members: list[tuple[SimConfig, int, np.random.Generator, np.random.Generator]] = []
    for c in configs:
        for b, (r_task, r_op) in enumerate(episode_rngs(c.seed, c.episodes)):
            members.append((c, b, r_task, r_op))
    task_list = [
        c.task
        if c.task is not None
        else make_task(
            c.trajectory,
            r_task,
            dof=d,
            dt=dt,
            obstacle=c.obstacle,
            obstacle_size=c.obstacle_size,
            round_trip=c.round_trip,
        )
        for c, _, r_task, _ in members
    ]
    subjects = [
        operator_model.get_subject(c.subject) if isinstance(c.subject, str) else c.subject
        for c, _, _, _ in members
    ]
    # A subject slower than the reference needs longer than the task to arrive and rest.
    lengths = [
        max(len(t), int(np.ceil(operator_model.required_duration(s, t) / dt - 1e-6)) + 1)
        for s, t in zip(subjects, task_list, strict=True)
    ]
    T = max(lengths)
    padded = [pad_task(t, T) for t in task_list]
    obj = None if config.obj is None else operator_model.get_object(config.obj)
    ops = operator_model.OperatorBatch.create(
        subjects, padded, [r_op for _, _, _, r_op in members], obj
    )

    with loop_inference():
        trace = closed_loop(
            ctrl,
            ops,
            padded,
            predictor=predictor,
            window=config.window,
            horizon=config.horizon,
            reference_index=config.reference_index,
            progress=progress,
            guard=guard,
            lengths=lengths,
        )
    rec_x, rec_xd, rec_uh, rec_ur = trace.x, trace.xd, trace.u_h, trace.u_r

    x_ref_h = np.asarray(ops.x_ref_h)
    episodes = []
    if controller_log is not None:
        diagnostics = ctrl.diagnostics()
        controller_log.append(
            {
                "episode_ids": [
                    f"{c.trajectory}-{c.subject_name}-{c.controller}-s{c.seed}-{b:03d}"
                    for c, b, _, _ in members
                ],
                "stats": dict(diagnostics.stats),
                "alpha": diagnostics.alpha,
            }
        )
        if guard is not None:
            controller_log[-1]["guard"] = dict(guard.stats)
    for m, ((c, b, _, _), n) in enumerate(zip(members, lengths, strict=True)):
        meta = EpisodeMeta(
            episode_id=f"{c.trajectory}-{c.subject_name}-{c.controller}-s{c.seed}-{b:03d}",
            subject=c.subject_name,
            trajectory=c.trajectory,
            controller=c.controller,
            seed=c.seed,
            source="sim",
            obj=c.obj,
            predictor=pred_name,
            robot_mass=tuple(float(v) for v in np.diag(robot.M)),
            robot_damping=tuple(float(v) for v in np.diag(robot.C)),
        )
        episodes.append(
            Episode(
                t=np.arange(n) * dt,
                x=rec_x[:n, m].copy(),
                xd=rec_xd[:n, m].copy(),
                u_h=rec_uh[:n, m].copy(),
                u_r=rec_ur[:n, m].copy(),
                x_ref_r=padded[m].x_ref_r[:n].copy(),
                x_ref_h=x_ref_h[m, :n].copy(),
                meta=meta,
            )
        )
    return episodes
