"""Settings of the sim-to-real comparison, one frozen config per concern.

:class:`SimToRealConfig` groups :class:`SimDataConfig` (the simulated base dataset),
:class:`PretrainConfig`, :class:`ScheduleConfig` (the learned rows' schedules),
:class:`FoldConfig` (splits and scoring on the real trials), :class:`MemoryConfig` (the
``+mem`` rows) and :class:`TwinConfig` (the ``sim+twin`` row), plus the shared preset and
seed. Each validates itself and quotes the bad value. The JSON record keeps the flat keys
it always had (:meth:`SimToRealConfig.to_dict`, :data:`FLAT_KEYS`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from phri_intent.experiment.protocols.sim_to_real.robot_sets import RANDOM_ROBOTS
from phri_intent.operator.subjects import get_subject
from phri_intent.predict.config import ModelConfig
from phri_intent.predict.memory import RADII, check_radii
from phri_intent.sim.robots import SimRobot
from phri_intent.tasks import TRAJECTORIES, WIDE_OBSTACLE_SIZE, check_obstacle_size
from phri_intent.training.config import TrainConfig, load_preset
from phri_intent.training.transfer import FINETUNE


def _number(v: Any) -> bool:
    """A real number, not a bool."""
    return not isinstance(v, bool) and isinstance(v, int | float)


def _check_counts(owner: object, names: tuple[str, ...]) -> None:
    """Raise unless each named field is an integer >= 1."""
    for name in names:
        v = getattr(owner, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{type(owner).__name__}.{name} must be an integer >= 1, got {v!r}")


def _check_positive(owner: object, names: tuple[str, ...]) -> None:
    """Raise unless each named field is a finite number > 0."""
    for name in names:
        v = getattr(owner, name)
        if not _number(v) or not (np.isfinite(v) and v > 0):
            raise ValueError(f"{type(owner).__name__}.{name} must be a positive number, got {v!r}")


def _check_fraction(owner: object, name: str, *, open_half: bool = False) -> None:
    """Raise unless the field is in [0, 1] (or in (0, 0.5) with ``open_half``)."""
    v = getattr(owner, name)
    where = type(owner).__name__
    if open_half:
        if not isinstance(v, int | float) or not 0.0 < v < 0.5:
            raise ValueError(f"{where}.{name} must be in (0, 0.5), got {v!r}")
    elif not _number(v) or not 0.0 <= v <= 1.0:
        raise ValueError(f"{where}.{name} must be in [0, 1], got {v!r}")


@dataclass(frozen=True)
class SimDataConfig:
    """The simulated base dataset: robots, operators and their randomisation.

    Attributes:
        trajectories: Trajectories of the base dataset (training ones only, not ``eval``).
        subjects: Simulated subjects (names in :data:`phri_intent.operator.SUBJECTS`).
        robots: Robots the base dataset is simulated on (default:
            :data:`~phri_intent.experiment.protocols.sim_to_real.robot_sets.RANDOM_ROBOTS`).
        scales: Spatial scales the simulated episodes are copied at (see
            :func:`~phri_intent.experiment.protocols.sim_to_real.base.scale_episode`): 1 keeps
            them as simulated; larger scales give the faster, longer motions of adriano's trials
            (0.2 m/s peaks, where the simulated tasks move at ~0.06 m/s).
        intermittent_fraction: Fraction of the (robot, trajectory, subject) batches whose
            subject moves intermittently (operator randomisation): its
            ``SubjectProfile.intermittency`` and ``burst_s`` are drawn uniformly from
            ``intermittency`` and ``burst_s``. adriano tracks in stop-and-go bursts that no
            smooth simulated follower shows.
        intermittency: Range of the drawn intermittency.
        burst_s: Range of the drawn burst duration (s).
        wide_fraction: Fraction of the batches whose tasks have a wide obstacle, with a
            half-width drawn from ``wide_obstacle`` instead of the small obstacles'
            2-4 cm (operator randomisation: the recordings' people deviate from the nominal
            path by 35 to 520 mm; adriano runs 0.17-0.23 m off it in the median). Drawn
            from its own stream, so 0 gives the same dataset as before it existed.
        wide_obstacle: Range of a wide obstacle's half-width (m).
        pace_fraction: Fraction of the batches whose subject's ``speed_factor`` is
            multiplied by a factor drawn log-uniformly from ``pace`` (operator
            randomisation of the timing: adriano takes about twice as long as his reference
            over each leg). Drawn from its own stream, like ``wide_fraction``.
        pace: Range of that factor.
        round_trip_fraction: Fraction of the batches whose tasks go there and back
            (``make_task(round_trip=True)``: adriano's kind of task, a longer and faster
            path with a wait at the far end). Drawn from its own stream, like
            ``wide_fraction``.
        sensor_lowpass_hz: Corner frequency (Hz) of the F/T driver's first-order low-pass
            given to every base subject (``SubjectProfile.sensor_lowpass_hz``; 0: none).
            12.7 Hz is the pole of 0.529 per 8 ms measured on the real force. Unfiltered,
            the white sensor noise reaches the simulated velocity, and the impedance
            rollout's error relative to constant velocity at H5 is 16-22 % above the real
            trials' (docs/calibration.md, "Rollout baselines").
        motor_noise_hz_scale: Factor on every base subject's ``motor_noise_hz`` (the
            corner of the arm's coloured force noise). 0.5 with the low-pass above puts the
            rollout / constant-velocity ratios at H5-H50 within 1-3 % of the centre of
            davide's and adriano's (1: the subjects as they are; their ratio is then 7 %
            above it at H5).
        sensor_rate_hz: Rate (Hz) of every base subject's F/T sensor, held into the 125
            Hz loop between its samples (``SubjectProfile.sensor_rate_hz``; 0: a fresh
            sample every step). 100 Hz: the shared logs repeat the wrench on every fifth
            sample (20.0 % and 21.5 % of the samples in contact, davide and adriano); so
            does sim-base with it (20.0 %, 0 without), and its rollout ratios come a
            little closer to the real ones (mean |sim / real - 1| 0.0579, 0.0597 without;
            ``bench/sensor_rate.py --calibration``).
        episodes: Episodes per (trajectory, subject, robot).
    """

    trajectories: tuple[str, ...] = ("linear", "curved", "sine")
    subjects: tuple[str, ...] = ("base", "laggard", "firm", "gentle", "hasty", "cautious")
    robots: tuple[SimRobot, ...] = RANDOM_ROBOTS
    scales: tuple[float, ...] = (1.0,)
    intermittent_fraction: float = 0.5
    intermittency: tuple[float, float] = (0.5, 1.0)
    burst_s: tuple[float, float] = (0.4, 0.9)
    wide_fraction: float = 0.75
    wide_obstacle: tuple[float, float] = WIDE_OBSTACLE_SIZE
    pace_fraction: float = 0.0
    pace: tuple[float, float] = (0.4, 1.0)
    round_trip_fraction: float = 0.0
    sensor_lowpass_hz: float = 12.7
    motor_noise_hz_scale: float = 0.5
    sensor_rate_hz: float = 100.0
    episodes: int = 1

    def __post_init__(self) -> None:
        for name in ("trajectories", "subjects", "robots", "intermittency", "burst_s", "pace"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        object.__setattr__(self, "scales", tuple(float(v) for v in self.scales))
        check_obstacle_size(self.wide_obstacle, "SimDataConfig.wide_obstacle")
        object.__setattr__(self, "wide_obstacle", tuple(float(v) for v in self.wide_obstacle))
        f_c = self.sensor_lowpass_hz
        if not _number(f_c) or not 0 <= f_c <= 1000:
            raise ValueError(
                f"SimDataConfig.sensor_lowpass_hz must be in [0, 1000] Hz (0: no filter), "
                f"got {f_c!r}"
            )
        _check_positive(self, ("motor_noise_hz_scale",))
        if not _number(self.sensor_rate_hz) or not 0 <= self.sensor_rate_hz <= 10000:
            raise ValueError(
                "SimDataConfig.sensor_rate_hz must be in [0, 10000] Hz (0: a fresh sample "
                f"every step), got {self.sensor_rate_hz!r}"
            )
        for name in (
            "intermittent_fraction",
            "wide_fraction",
            "pace_fraction",
            "round_trip_fraction",
        ):
            _check_fraction(self, name)
        for name, (lo_ok, hi_ok) in (
            ("intermittency", (0.0, 1.0)),
            ("burst_s", (0.1, 5.0)),
            ("pace", (0.2, 3.0)),
        ):
            rng_ = getattr(self, name)
            if len(rng_) != 2 or not lo_ok <= rng_[0] <= rng_[1] <= hi_ok:
                raise ValueError(
                    f"SimDataConfig.{name} must be (low, high) with {lo_ok:g} <= low <= "
                    f"high <= {hi_ok:g}, got {rng_!r}"
                )
        if not self.scales or not all(np.isfinite(v) and v > 0 for v in self.scales):
            raise ValueError(
                f"SimDataConfig.scales must be positive numbers, got {list(self.scales)}"
            )
        if not self.trajectories:
            raise ValueError("SimDataConfig.trajectories must not be empty")
        for t in self.trajectories:
            if t not in TRAJECTORIES or t == "eval":
                allowed = [x for x in TRAJECTORIES if x != "eval"]
                raise ValueError(
                    f"SimDataConfig.trajectories: {t!r} is not a training trajectory; "
                    f"allowed: {allowed}"
                )
        if not self.subjects:
            raise ValueError("SimDataConfig.subjects must not be empty")
        for s in self.subjects:
            get_subject(s)  # raises naming the unknown subject
        if not self.robots or not all(isinstance(r, SimRobot) for r in self.robots):
            raise ValueError("SimDataConfig.robots must be a non-empty tuple of SimRobot")
        names = [r.name for r in self.robots]
        if len(set(names)) != len(names):
            raise ValueError(f"SimDataConfig.robots: duplicate robot names {names}")
        _check_counts(self, ("episodes",))


@dataclass(frozen=True)
class PretrainConfig:
    """Pre-training the window LSTM+FC on the simulated episodes.

    Attributes:
        val_fraction: Fraction of the simulated episodes held out to pick the epoch.
        epochs: Pre-training epochs (overrides the preset). 30 (was 40; issue 23: the
            model fine-tuned from it scores as before on the unseen real trials, see
            docs/speed.md).
        stride: Step between pre-training windows (samples).
        val_stride: Step between the held-out episodes' windows scored after every epoch
            (samples). At the preset's 4 an epoch took 1.3 times as long as at the
            training stride 24 (docs/speed.md).
        lr_decay_fraction: Share of the epochs over which the learning rate decays to the
            preset's final factor (``train.lr_decay_epochs = round(fraction * epochs)``),
            so a shorter schedule keeps its shape: 0.75 is the quick preset's 30 decay
            epochs of the former 40.
    """

    val_fraction: float = 0.15
    epochs: int = 30
    stride: int = 24
    val_stride: int = 24
    lr_decay_fraction: float = 0.75

    def __post_init__(self) -> None:
        _check_fraction(self, "val_fraction", open_half=True)
        _check_counts(self, ("epochs", "stride", "val_stride"))
        f = self.lr_decay_fraction
        if not _number(f) or not 0 < f <= 1:
            raise ValueError(f"PretrainConfig.lr_decay_fraction must be in (0, 1], got {f!r}")

    @property
    def lr_decay_epochs(self) -> int:
        """Epochs of the learning-rate decay (at least 1)."""
        return max(1, round(self.lr_decay_fraction * self.epochs))


@dataclass(frozen=True)
class ScheduleConfig:
    """Schedules of the learned rows trained on the real trials (without twins).

    Attributes:
        epochs: Fine-tuning epochs, both for the FC head only and for all layers.
        fc_lr: Fine-tuning learning rate (FC head only).
        all_lr: Fine-tuning learning rate (all layers).
        scratch_epochs: Epochs of the model trained on the real trials only.
    """

    epochs: int = FINETUNE.epochs
    fc_lr: float = FINETUNE.lr_by_freeze["lstm"]
    all_lr: float = FINETUNE.lr_by_freeze["none"]
    scratch_epochs: int = 30

    def __post_init__(self) -> None:
        _check_counts(self, ("epochs", "scratch_epochs"))
        _check_positive(self, ("fc_lr", "all_lr"))


@dataclass(frozen=True)
class FoldConfig:
    """How a fold's real trials are cut into windows, validation blocks and scores.

    Attributes:
        stride: Step between training windows cut from real trials (samples).
        val_fraction: Fraction of each training trial kept for validation (model
            selection), in ``val_blocks`` blocks
            (:func:`phri_intent.data.windows.split_validation`).
        val_blocks: Number of validation blocks per training trial: 1 is the middle.
        eval_stride: Step between scored windows of the held-out trial.
    """

    stride: int = FINETUNE.stride
    val_fraction: float = FINETUNE.val_fraction
    val_blocks: int = FINETUNE.val_blocks
    eval_stride: int = 1

    def __post_init__(self) -> None:
        _check_counts(self, ("stride", "val_blocks", "eval_stride"))
        _check_fraction(self, "val_fraction", open_half=True)


@dataclass(frozen=True)
class MemoryConfig:
    """The task memory of the ``+mem`` rows (:mod:`phri_intent.predict.memory`).

    Attributes:
        k: Neighbours a task memory averages.
        tau: Seconds that scale velocity in the memory's state key.
        radii: Radii (m) a task memory's weight may fade over; each fold keeps, per row,
            the one with the lowest cross-fitted validation e_RMS at H50; the first where a
            fold has a single training trial.
        stride: Step between the training windows a task memory stores (samples).
    """

    k: int = 40
    tau: float = 1.0
    radii: tuple[float, ...] = RADII
    stride: int = 2

    def __post_init__(self) -> None:
        object.__setattr__(self, "radii", check_radii(self.radii, "MemoryConfig.radii"))
        if not (np.isfinite(self.tau) and self.tau > 0):
            raise ValueError(f"MemoryConfig.tau must be a positive number, got {self.tau!r}")
        _check_counts(self, ("k", "stride"))


@dataclass(frozen=True)
class TwinConfig:
    """Simulated twins of the training trials and the ``sim+twin`` row's schedule.

    Attributes:
        count: Simulated twins per training trial
            (:func:`~phri_intent.experiment.protocols.sim_to_real.twins.simulate_twins`).
        lead_s: Range of how far the twin's intent runs ahead of the recorded path (s).
        force_ratio: A drawn twin is kept only if its mean force is within this factor of
            the trial's (a robot and arm that reproduce the trial at about its force); at
            most ``10 * count`` are drawn.
        epochs: Epochs of the ``sim+twin`` fine-tuning (every layer; the last is kept: the
            twins cover the validation blocks' paths, so those cannot pick it).
        lr: Its learning rate.
    """

    count: int = 64
    lead_s: tuple[float, float] = (0.0, 0.2)
    force_ratio: float = 2.0
    epochs: int = 8
    lr: float = 1e-3

    def __post_init__(self) -> None:
        object.__setattr__(self, "lead_s", tuple(self.lead_s))
        lead = self.lead_s
        if len(lead) != 2 or not 0.0 <= lead[0] <= lead[1] <= 2.0:
            raise ValueError(
                f"TwinConfig.lead_s must be (low, high) s with 0 <= low <= high <= 2, got {lead!r}"
            )
        r = self.force_ratio
        if not _number(r) or not (np.isfinite(r) and r > 1):
            raise ValueError(f"TwinConfig.force_ratio must be a number > 1, got {r!r}")
        _check_counts(self, ("count", "epochs"))
        _check_positive(self, ("lr",))


#: The record's flat config keys, in the record's order, each with its (group, field):
#: group ``""`` is :class:`SimToRealConfig` itself.
FLAT_KEYS: tuple[tuple[str, str, str], ...] = (
    *((f.name, "sim", f.name) for f in fields(SimDataConfig) if f.name != "robots"),
    ("sim_val_fraction", "pretrain", "val_fraction"),
    ("preset", "", "preset"),
    ("pretrain_epochs", "pretrain", "epochs"),
    ("pretrain_stride", "pretrain", "stride"),
    ("pretrain_val_stride", "pretrain", "val_stride"),
    ("pretrain_lr_decay_fraction", "pretrain", "lr_decay_fraction"),
    ("finetune_epochs", "schedule", "epochs"),
    ("finetune_lr", "schedule", "fc_lr"),
    ("finetune_all_lr", "schedule", "all_lr"),
    ("scratch_epochs", "schedule", "scratch_epochs"),
    ("real_stride", "folds", "stride"),
    ("val_fraction", "folds", "val_fraction"),
    ("val_blocks", "folds", "val_blocks"),
    ("eval_stride", "folds", "eval_stride"),
    ("memory_k", "memory", "k"),
    ("memory_tau", "memory", "tau"),
    ("memory_radii", "memory", "radii"),
    ("memory_stride", "memory", "stride"),
    ("twins", "twins", "count"),
    ("twin_lead_s", "twins", "lead_s"),
    ("twin_force_ratio", "twins", "force_ratio"),
    ("twin_epochs", "twins", "epochs"),
    ("twin_lr", "twins", "lr"),
    ("seed", "", "seed"),
    ("robots", "sim", "robots"),
)


@dataclass(frozen=True)
class SimToRealConfig:
    """Everything the sim-to-real comparison depends on.

    Attributes:
        sim: The simulated base dataset.
        pretrain: Pre-training on it.
        schedule: The learned rows' schedules on the real trials.
        folds: Splits, strides and scoring on the real trials.
        memory: The task memory of the ``+mem`` rows.
        twins: The simulated twins and the ``sim+twin`` row.
        preset: Model / training preset (``quick``, ``paper`` or a TOML file).
        seed: Seed of the simulation, the weight initialisation and the shuffling.
    """

    sim: SimDataConfig = field(default_factory=SimDataConfig)
    pretrain: PretrainConfig = field(default_factory=PretrainConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    folds: FoldConfig = field(default_factory=FoldConfig)
    memory: MemoryConfig = field(default_factory=MemoryConfig)
    twins: TwinConfig = field(default_factory=TwinConfig)
    preset: str = "quick"
    seed: int = 0

    def __post_init__(self) -> None:
        for name, kind in (
            ("sim", SimDataConfig),
            ("pretrain", PretrainConfig),
            ("schedule", ScheduleConfig),
            ("folds", FoldConfig),
            ("memory", MemoryConfig),
            ("twins", TwinConfig),
        ):
            v = getattr(self, name)
            if not isinstance(v, kind):
                raise ValueError(
                    f"SimToRealConfig.{name} must be a {kind.__name__}, got {type(v).__name__}"
                )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"SimToRealConfig.seed must be an integer >= 0, got {self.seed!r}")
        load_preset(self.preset)  # raises naming a bad preset

    def configs(self) -> tuple[ModelConfig, TrainConfig]:
        """The preset's model config and its training config with this seed."""
        model_config, train_config = load_preset(self.preset)
        return model_config, replace(train_config, seed=self.seed)

    def _value(self, group: str, name: str) -> Any:
        return getattr(self if not group else getattr(self, group), name)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON types, under the record's flat keys (:data:`FLAT_KEYS`)."""
        d: dict[str, Any] = {}
        for key, group, name in FLAT_KEYS:
            v = self._value(group, name)
            if key == "robots":
                d[key] = [vars(r).copy() for r in v]
            else:
                d[key] = list(v) if isinstance(v, tuple) else v
        return d

    @classmethod
    def from_dict(cls, flat: dict[str, Any]) -> SimToRealConfig:
        """The config of a record (:meth:`to_dict`); missing keys keep their defaults.

        Raises:
            ValueError: A key that is not one of :data:`FLAT_KEYS`.
        """
        where = {key: (group, name) for key, group, name in FLAT_KEYS}
        unknown = sorted(set(flat) - set(where))
        if unknown:
            raise ValueError(f"SimToRealConfig.from_dict: unknown keys {unknown}")
        groups: dict[str, dict[str, Any]] = {}
        for key, v in flat.items():
            group, name = where[key]
            if key == "robots":
                v = tuple(r if isinstance(r, SimRobot) else SimRobot(**r) for r in v)
            groups.setdefault(group, {})[name] = v
        kinds = {
            "sim": SimDataConfig,
            "pretrain": PretrainConfig,
            "schedule": ScheduleConfig,
            "folds": FoldConfig,
            "memory": MemoryConfig,
            "twins": TwinConfig,
        }
        parts = {g: kinds[g](**kw) for g, kw in groups.items() if g}
        return cls(**parts, **groups.get("", {}))
