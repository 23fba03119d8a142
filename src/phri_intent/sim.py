"""The closed loop of Fig. 1, simulated for a batch of episodes at once.

Each 8 ms step does what the real setup does: the F/T sensor measures the person's force at
the tip (:meth:`phri_intent.operator.OperatorBatch.force`), the predictor (if any) forecasts
the person's next N positions from the last k samples and the controller takes the
``reference_index``-th of them as the human reference (paper III-A: the 20th), the controller
computes its effort, and the impedance law (eq. 1) moves the tip. The measured force drives
the impedance law, as on the robot.

The human reference handed to the CGT is the nominal reference (with its velocity) when
there is no predictor or fewer than k samples exist yet; otherwise it is the forecast's
``reference_index``-th point, with the velocity taken from the forecast's own central
difference around that point (so a forecast of a moving person is not read as a person at
rest).

A co-carried object is modelled by the operator (the sensor measures the object's inertial
force, :mod:`phri_intent.operator`); the robot keeps its impedance, so the simulator does
not add the object's mass to it (:meth:`ImpedanceRobot.with_added_mass` would count it
twice).

Episodes of one batch share the robot and the controller and are stepped together (no Python
loop over episodes); each has its own task, obstacle and operator draws from its own child of
``np.random.SeedSequence(seed)``. Episode b's task and intention therefore do not depend on
the batch size; its noise does not either as long as the operator model draws each noise
signal so that a longer padded episode only appends samples.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from phri_intent import DT, tasks
from phri_intent import operator as operator_model
from phri_intent.control import (
    ARBITRATED,
    CONFIG_TYPES,
    ArbitrationConfig,
    CGTConfig,
    IMPConfig,
    MPCConfig,
    check_controller_name,
)
from phri_intent.control import make_controller as _make_controller
from phri_intent.control.base import Controller
from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.data.layout import FeatureLayout
from phri_intent.predict.base import Predictor
from phri_intent.robot import ImpedanceParams

#: Steps between two progress callbacks.
_PROGRESS_EVERY = 100


@dataclass(frozen=True, eq=False)
class SimConfig:
    """One batch of simulated trials.

    Attributes:
        trajectory: Nominal trajectory, one of :data:`phri_intent.tasks.TRAJECTORIES`.
        subject: Simulated subject: a name in :data:`phri_intent.operator.SUBJECTS` or a
            :class:`phri_intent.operator.SubjectProfile`.
        controller: ``cgt``, ``imp`` or ``mg``.
        obj: Co-carried object name (:data:`phri_intent.operator.OBJECTS`) or None.
        episodes: Number of episodes B, simulated together; >= 1.
        seed: Seed of the batch; episode b uses child b of ``SeedSequence(seed)``.
        dof: Cartesian degrees of freedom.
        dt: Control period (s).
        reference_index: Which predicted point (0-based; 19 is the paper's 20th) the CGT takes
            as the human reference.
        window: k, past samples the predictor needs before it is consulted.
        horizon: N, samples it predicts.
        obstacle: Whether each task has an obstacle (the paper's always do).
        obstacle_size: Range of the obstacle's half-width (m), see
            :func:`phri_intent.tasks.make_task`.
        round_trip: Whether each task goes there and back, with a wait at the far end
            (adriano's kind of task, see :func:`phri_intent.tasks.make_task`).
        controller_config: :class:`CGTConfig` / :class:`IMPConfig` / :class:`MPCConfig` for
            the controller, or None for the paper's values.
        arbitration: An online alpha (:class:`ArbitrationConfig`) for ``cgt`` or ``mpc``;
            None: the config's fixed alpha. Such a controller (and the MPC) reads the whole
            forecast each step.
        impedance: Base inertia and damping of the robot (None: the paper's).
        task: A given task instead of drawn ones (e.g. a recorded trial's,
            :func:`phri_intent.tasks.task_from_episode`): every episode of the batch runs
            it, each with its own person's draws. ``trajectory`` must then be its name,
            and ``obstacle``, ``obstacle_size`` and ``round_trip`` are not read.
    """

    trajectory: str
    subject: str | operator_model.SubjectProfile
    controller: str
    obj: str | None = None
    episodes: int = 1
    seed: int = 0
    dof: int = 2
    dt: float = DT
    reference_index: int = 19
    window: int = 125
    horizon: int = 50
    obstacle: bool = True
    obstacle_size: tuple[float, float] = tasks.OBSTACLE_SIZE
    round_trip: bool = False
    controller_config: CGTConfig | IMPConfig | MPCConfig | None = None
    impedance: ImpedanceParams | None = None
    task: tasks.TaskInstance | None = None
    arbitration: ArbitrationConfig | None = None

    def __post_init__(self) -> None:
        if self.task is None:
            tasks.check_name(self.trajectory)
        elif not isinstance(self.task, tasks.TaskInstance):
            raise ValueError(
                f"SimConfig.task must be a TaskInstance or None, got {type(self.task).__name__}"
            )
        elif self.trajectory != self.task.name or self.task.dof != self.dof:
            raise ValueError(
                f"SimConfig.task is a {self.task.name!r} task with dof {self.task.dof}; the "
                f"config says trajectory {self.trajectory!r}, dof {self.dof}"
            )
        elif abs(self.task.dt - self.dt) > 1e-9:
            raise ValueError(
                f"SimConfig.task is sampled every {self.task.dt} s; the loop runs every {self.dt} s"
            )
        tasks.check_obstacle_size(self.obstacle_size, "SimConfig.obstacle_size")
        if not isinstance(self.round_trip, bool):
            raise ValueError(f"SimConfig.round_trip must be true or false, got {self.round_trip!r}")
        object.__setattr__(self, "obstacle_size", tuple(float(v) for v in self.obstacle_size))
        if isinstance(self.subject, str):
            operator_model.get_subject(self.subject)
        elif not isinstance(self.subject, operator_model.SubjectProfile):
            raise ValueError(
                "SimConfig.subject must be a subject name or a SubjectProfile, got "
                f"{type(self.subject).__name__}"
            )
        check_controller_name(self.controller)
        if self.obj is not None:
            operator_model.get_object(self.obj)
        for name in ("episodes", "seed", "dof", "window", "horizon", "reference_index"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer):
                raise ValueError(f"SimConfig.{name} must be an integer, got {v!r}")
        if self.episodes < 1:
            raise ValueError(f"SimConfig.episodes must be >= 1, got {self.episodes}")
        if self.seed < 0:
            raise ValueError(f"SimConfig.seed must be >= 0, got {self.seed}")
        if not (isinstance(self.dt, int | float) and np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"SimConfig.dt must be a positive number of seconds, got {self.dt!r}")
        FeatureLayout(dof=self.dof, window=self.window, horizon=self.horizon, dt=self.dt)
        if not 0 <= self.reference_index < self.horizon:
            raise ValueError(
                f"SimConfig.reference_index must be in [0, horizon={self.horizon}), got "
                f"{self.reference_index}"
            )
        expected = CONFIG_TYPES[self.controller]
        cc = self.controller_config
        if cc is not None and (expected is None or not isinstance(cc, expected)):
            allowed = "no config" if expected is None else f"a {expected.__name__}"
            raise ValueError(
                f"SimConfig.controller_config: controller {self.controller!r} takes {allowed}, "
                f"got a {type(cc).__name__}"
            )
        if self.arbitration is not None and (
            not isinstance(self.arbitration, ArbitrationConfig) or self.controller not in ARBITRATED
        ):
            raise ValueError(
                f"SimConfig.arbitration must be an ArbitrationConfig for one of "
                f"{', '.join(ARBITRATED)}; got a {type(self.arbitration).__name__} for "
                f"controller {self.controller!r}"
            )
        # Builds (and so validates) the controller before anything runs.
        ctrl = self.make_controller()
        if ctrl.reference_horizon > self.horizon:
            raise ValueError(
                f"controller {self.controller!r} reads {ctrl.reference_horizon} forecast "
                f"steps (MPCConfig.horizon / ArbitrationConfig.error_lag), longer than the "
                f"forecast, SimConfig.horizon = {self.horizon}"
            )

    @property
    def subject_name(self) -> str:
        """Name of the subject."""
        return self.subject if isinstance(self.subject, str) else self.subject.name

    @property
    def layout(self) -> FeatureLayout:
        """The predictor input layout this loop feeds."""
        return FeatureLayout(dof=self.dof, window=self.window, horizon=self.horizon, dt=self.dt)

    def make_controller(self) -> Controller:
        """The controller (with its impedance model) this configuration runs."""
        return _make_controller(
            self.controller,
            self.dof,
            config=self.controller_config,
            impedance=self.impedance,
            dt=self.dt,
            arbitration=self.arbitration,
            reference_index=self.reference_index,
        )


def check_predictor(config: SimConfig, predictor: Predictor) -> None:
    """Raise ValueError unless ``predictor`` fits the loop's dof, window, horizon and period."""
    if not isinstance(predictor, Predictor):
        raise ValueError(
            f"predictor must implement phri_intent.predict.base.Predictor (name, layout, "
            f"predict), got {type(predictor).__name__}"
        )
    lay = predictor.layout
    want = config.layout
    if (lay.dof, lay.window, lay.horizon) != (want.dof, want.window, want.horizon) or not (
        abs(lay.dt - want.dt) <= 1e-9
    ):
        raise ValueError(
            f"predictor {predictor.name!r} has layout (dof={lay.dof}, window={lay.window}, "
            f"horizon={lay.horizon}, dt={lay.dt}); the simulation needs (dof={want.dof}, "
            f"window={want.window}, horizon={want.horizon}, dt={want.dt})"
        )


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
            None).

    Returns:
        One episode per trial in batch order, each trimmed to its own length: its task's, or
        longer when the subject needs longer to finish
        (:func:`phri_intent.operator.required_duration`; the reference is held meanwhile).

    Raises:
        ValueError: The predictor does not fit the configuration, or returns the wrong shape.
    """
    return _run([config], predictor, progress, controller_log)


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
) -> list[Episode]:
    """Simulate several configurations (e.g. one per trajectory or subject) at once.

    Configurations that share the controller, object and loop settings run in ONE
    vectorised loop, so the predictor is called once per step for all of them; each
    episode is the same as :func:`simulate` of its own configuration would give.

    Args:
        configs: The batches to simulate.
        predictor: As in :func:`simulate`.
        progress: Called with (steps done, total steps) of the loop running.
        controller_log: As in :func:`simulate` (one entry per vectorised loop).

    Returns:
        All episodes, in the order of ``configs`` and, inside one, of its batch.
    """
    groups: dict[tuple[object, ...], list[int]] = {}
    for n, c in enumerate(configs):
        groups.setdefault(_loop_key(c), []).append(n)
    by_config: dict[int, list[Episode]] = {}
    for members in groups.values():
        eps = _run([configs[n] for n in members], predictor, progress, controller_log)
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
    d, k, N = config.dof, config.window, config.horizon
    j = config.reference_index
    dt = robot.dt

    # One entry per episode: (its config, its index in that config's batch, rngs).
    members: list[tuple[SimConfig, int, np.random.Generator, np.random.Generator]] = []
    for c in configs:
        for b, (r_task, r_op) in enumerate(episode_rngs(c.seed, c.episodes)):
            members.append((c, b, r_task, r_op))
    B = len(members)
    task_list = [
        c.task
        if c.task is not None
        else tasks.make_task(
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
    padded = [tasks.pad_task(t, T) for t in task_list]
    obj = None if config.obj is None else operator_model.get_object(config.obj)
    ops = operator_model.OperatorBatch.create(
        subjects, padded, [r_op for _, _, _, r_op in members], obj
    )

    # References as (T, B, d): each step reads one contiguous (B, d) block.
    ref = np.ascontiguousarray(np.stack([p.x_ref_r for p in padded], axis=1))
    ref_d = np.ascontiguousarray(np.stack([p.xd_ref_r for p in padded], axis=1))
    ref_dd = np.ascontiguousarray(np.stack([p.xdd_ref_r for p in padded], axis=1))

    rec_x = np.empty((T, B, d))
    rec_xd = np.empty((T, B, d))
    rec_uh = np.empty((T, B, d))
    rec_ur = np.empty((T, B, d))
    # A controller with a horizon (the MPC, an online alpha) reads whole trajectories.
    horizon_ctrl = ctrl.reference_horizon > 0
    if use_pred:
        # Every sample's features, (B, T, 4d) float32 as the training windows are: the window
        # ending at step i is the view feats[:, i-k+1:i+1] (no copying of history).
        feats = np.zeros((B, T, 4 * d), dtype=np.float32)
    if use_pred or horizon_ctrl:
        # Nominal reference ahead, held after the end: (B, T + N, d).
        ref_ahead = np.concatenate(
            [ref.transpose(1, 0, 2), np.repeat(ref[-1][:, None, :], N, axis=1)], axis=1
        )
    if horizon_ctrl:
        # Its velocity ahead (at rest after the end), (B, T + N, d).
        refd_ahead = np.concatenate([ref_d.transpose(1, 0, 2), np.zeros((B, N, d))], axis=1)

    z = np.concatenate([ref[0], np.zeros((B, d))], axis=1)  # at rest on the reference
    xdd = np.zeros((B, d))
    for i in range(T):
        x, xd = z[:, :d], z[:, d:]
        u_h = ops.force(i, x, xd, xdd)  # (B, d) N, what the F/T sensor reads
        x_r, xd_r = ref[i], ref_d[i]
        x_h, xd_h = x_r, xd_r  # no forecast: the nominal reference is taken as the human's
        forecast = None
        if use_pred:
            row = feats[:, i]
            row[:, :d] = x
            row[:, d : 2 * d] = xd
            row[:, 2 * d : 3 * d] = u_h
            row[:, 3 * d :] = x_r
            if i >= k - 1:
                # A contiguous copy (B*k*4d floats): torch's LSTM runs several times slower
                # on the strided view of the (B, T, 4d) history.
                window = np.ascontiguousarray(feats[:, i - k + 1 : i + 1])
                pred = predictor.predict(  # type: ignore[union-attr]
                    window, ref_ahead[:, i + 1 : i + N + 1]
                )
                if np.shape(pred) != (B, N, d):
                    raise ValueError(
                        f"predictor {pred_name!r} returned shape {np.shape(pred)}, expected "
                        f"(B, N, dof) = {(B, N, d)}"
                    )
                x_h, xd_h = _reference_and_velocity(np.asarray(pred), x, j, dt)
                forecast = np.asarray(pred)
        if horizon_ctrl:
            xr_traj = ref_ahead[:, i + 1 : i + N + 1]
            vr_traj = refd_ahead[:, i + 1 : i + N + 1]
            if forecast is None:
                xh_traj, vh_traj = xr_traj, vr_traj
            else:
                xh_traj, vh_traj = forecast, trajectory_velocity(forecast, x, dt)
            u_r = ctrl.effort_trajectory(
                z, xr_traj, vr_traj, xh_traj, vh_traj, u_h=u_h, x_ref_r_now=x_r, xd_ref_r_now=xd_r
            )
        else:
            u_r = ctrl.effort(z, x_r, xd_r, x_h, xd_h)
        rec_x[i] = x
        rec_xd[i] = xd
        rec_uh[i] = u_h
        rec_ur[i] = u_r
        eq = ctrl.equilibrium(x_r, xd_r, ref_dd[i])
        z_next = robot.step(z, u_h, u_r, *eq) if eq is not None else robot.step(z, u_h, u_r)
        xdd = (z_next[:, d:] - xd) / dt  # mean acceleration over the step
        z = z_next
        if progress is not None and ((i + 1) % _PROGRESS_EVERY == 0 or i + 1 == T):
            progress(i + 1, T)

    x_ref_h = np.asarray(ops.x_ref_h)
    episodes = []
    if controller_log is not None:
        alpha_log = getattr(ctrl, "alpha_log", None)
        controller_log.append(
            {
                "episode_ids": [
                    f"{c.trajectory}-{c.subject_name}-{c.controller}-s{c.seed}-{b:03d}"
                    for c, b, _, _ in members
                ],
                "stats": dict(getattr(ctrl, "stats", {})),
                "alpha": None if not alpha_log else np.stack(alpha_log),
            }
        )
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


def trajectory_velocity(pred: np.ndarray, x: np.ndarray, dt: float) -> np.ndarray:
    """Velocity along a forecast, point by point as :func:`_reference_and_velocity` takes it.

    Args:
        pred: (B, N, d) predicted positions at T+1..T+N (m).
        x: (B, d) position at T (m), the point before the forecast.
        dt: Sample period (s).

    Returns:
        (B, N, d) velocities (m/s): central differences, the current position before the
        start, one-sided at the end.
    """
    padded = np.concatenate([x[:, None, :], pred, pred[:, -1:]], axis=1)  # (B, N + 2, d)
    v = (padded[:, 2:] - padded[:, :-2]) / (2.0 * dt)
    v[:, -1] = (pred[:, -1] - padded[:, -3]) / dt
    return v


def _reference_and_velocity(
    pred: np.ndarray, x: np.ndarray, j: int, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """The j-th predicted point and its velocity from the forecast's own differences.

    Args:
        pred: (B, N, d) predicted positions at T+1..T+N (m).
        x: (B, d) position at T (m), the point before the forecast.
        j: Index into the horizon.
        dt: Sample period (s).

    Returns:
        ``(x_h, xd_h)``, two (B, d): the point and the central difference around it (one-sided
        at the end of the horizon; the current position stands before its start).
    """
    n = pred.shape[1]
    before = pred[:, j - 1] if j >= 1 else x
    if j + 1 < n:
        return pred[:, j], (pred[:, j + 1] - before) / (2.0 * dt)
    return pred[:, j], (pred[:, j] - before) / dt
