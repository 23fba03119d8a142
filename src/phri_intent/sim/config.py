"""The configuration of one batch of simulated trials (:class:`SimConfig`)."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from phri_intent import DT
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
from phri_intent.data.layout import FeatureLayout
from phri_intent.predict.base import REFERENCE_INDEX, Predictor
from phri_intent.robot import ImpedanceParams
from phri_intent.tasks.instance import (
    OBSTACLE_SIZE,
    TaskInstance,
    check_name,
    check_obstacle_size,
)

#: The fields that say how :func:`phri_intent.tasks.make_task` draws a task: a config given a
#: ``task`` does not read them, so they must keep their defaults there.
TASK_DRAW_FIELDS: tuple[str, ...] = ("obstacle", "obstacle_size", "round_trip")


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
            and ``obstacle``, ``obstacle_size`` and ``round_trip`` (:data:`TASK_DRAW_FIELDS`),
            which say how a task is drawn, must keep their defaults: a ValueError names the
            one that does not, rather than ignore it.
    """

    trajectory: str
    subject: str | operator_model.SubjectProfile
    controller: str
    obj: str | None = None
    episodes: int = 1
    seed: int = 0
    dof: int = 2
    dt: float = DT
    reference_index: int = REFERENCE_INDEX
    window: int = 125
    horizon: int = 50
    obstacle: bool = True
    obstacle_size: tuple[float, float] = OBSTACLE_SIZE
    round_trip: bool = False
    controller_config: CGTConfig | IMPConfig | MPCConfig | None = None
    impedance: ImpedanceParams | None = None
    task: TaskInstance | None = None
    arbitration: ArbitrationConfig | None = None

    def __post_init__(self) -> None:
        if self.task is None:
            check_name(self.trajectory)
        elif not isinstance(self.task, TaskInstance):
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
        check_obstacle_size(self.obstacle_size, "SimConfig.obstacle_size")
        if not isinstance(self.round_trip, bool):
            raise ValueError(f"SimConfig.round_trip must be true or false, got {self.round_trip!r}")
        object.__setattr__(self, "obstacle_size", tuple(float(v) for v in self.obstacle_size))
        if self.task is not None:
            for name in TASK_DRAW_FIELDS:
                default = _DEFAULTS[name]
                if getattr(self, name) != default:
                    raise ValueError(
                        f"SimConfig.{name} = {getattr(self, name)!r} is not read when a task is "
                        f"given (the task is run as it is); leave it at {default!r}"
                    )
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


#: Defaults of :data:`TASK_DRAW_FIELDS`.
_DEFAULTS: dict[str, object] = {
    f.name: f.default for f in fields(SimConfig) if f.name in TASK_DRAW_FIELDS
}
