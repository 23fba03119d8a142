"""Sim-to-real transfer: pre-train on simulated operators, fine-tune to a real person.

The procedure (issue "Experiments", item 2):

1. Simulate a base dataset (:func:`simulate_base`): the training trajectories (linear,
   curved, sine), several simulated subjects, and many robots (:class:`SimRobot`) drawn
   at random (domain randomisation, :func:`random_robots`): CGT or plain mass-damper,
   inertia, damping, pull and a force logged early, over ranges that span the paper's
   robot and both real ones (davide's pulled with ~310 N/m, adriano's barely pulled and
   logged his force ~0.13 s early; ``docs/calibration.md``). Half of the batches' subjects
   move intermittently, in stop-and-go bursts, as adriano does, and three quarters of the
   batches have a wide obstacle (0.05-0.4 m half-width), whose detours take the person as
   far off the reference as adriano goes (operator randomisation).
2. Pre-train the window LSTM+FC on it (:func:`pretrain`).
3. For each real person and each of their trials held out in turn (leave-one-trial-out
   inside the person, :func:`run_fold`), compare on the held-out trial: the pre-trained
   model fine-tuned on the person's other trials (LSTM frozen, FC only; the paper's
   transfer learning), the same model with every layer fine-tuned, the same architecture
   trained on those real trials only, the pre-trained model as is, and constant velocity.
4. Beyond the paper: a task memory (:mod:`phri_intent.predict.memory`) of the person's
   training trials added to the fine-tuned model, to the real-only model and to constant
   velocity (``+mem`` rows), so that the memory is compared on equal terms.
5. Beyond the paper: simulated twins of the person's training trials
   (:func:`simulate_twins`; the ``sim+twin`` row). Each twin runs a training trial's own
   reference and the person's own recorded path as the simulated person's intent
   (:func:`phri_intent.tasks.task_from_episode`), on a robot and with an arm drawn from the
   base dataset's, at the recording's pace give or take the arm's timing jitter. The
   pre-trained model is fine-tuned (every layer) on the real training trials plus their
   twins: the simulator turns a person's two trials into many of the same paths, with
   other forces, lags and timing.

Model selection never sees the held-out trial: every learned row keeps the epoch with the
lowest e_RMS on a validation split *inside the training trials* (``val_fraction`` of each
of them, in ``val_blocks`` contiguous blocks, so the validation windows do not overlap the
training windows), and the normaliser is the base model's (fine-tuning) or is fitted on
the training split (from scratch).
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from phri_intent.control import CGTConfig
from phri_intent.data.episode import Episode
from phri_intent.data.windows import split_by_episode, split_validation
from phri_intent.metrics import HORIZONS, mean_std
from phri_intent.operator import SubjectProfile, follow_recording, get_subject
from phri_intent.predict.baselines import make_baseline
from phri_intent.predict.checkpoint import load_predictor, save_checkpoint
from phri_intent.predict.evaluate import EvalResult, evaluate
from phri_intent.predict.memory import RADII, MemoryPredictor, check_radii, cross_fit
from phri_intent.predict.model import LSTMPredictor, ModelConfig
from phri_intent.predict.train import TrainConfig, TrainResult, load_preset, train_model
from phri_intent.predict.transfer import (
    FINETUNE_EPOCHS,
    FINETUNE_LR,
    FINETUNE_STRIDE,
    FINETUNE_VAL_BLOCKS,
    FINETUNE_VAL_FRACTION,
    finetune,
)
from phri_intent.robot import ImpedanceParams
from phri_intent.sim import SimConfig, simulate_many
from phri_intent.tasks import (
    OBSTACLE_SIZE,
    TRAJECTORIES,
    WIDE_OBSTACLE_SIZE,
    check_obstacle_size,
    task_from_episode,
)

#: Rows of the comparison, in table order. ``+mem`` rows add a task memory
#: (:class:`~phri_intent.predict.memory.TaskMemory`) fitted on the same training trials.
ROWS: tuple[str, ...] = (
    "sim+ft-fc",
    "sim+ft-all",
    "sim+twin",
    "real-only",
    "sim-only",
    "constant-velocity",
    "constant-acceleration",
    "impedance",
    "sim+ft-fc+mem",
    "real-only+mem",
    "constant-velocity+mem",
)

#: The rows a task memory is added to (each gets a ``+mem`` row).
MEMORY_ROWS: tuple[str, ...] = ("sim+ft-fc", "real-only", "constant-velocity")

#: Controllers a :class:`SimRobot` may run.
SIM_CONTROLLERS = ("cgt", "mg")


@dataclass(frozen=True)
class SimRobot:
    """A robot the base dataset is simulated on.

    Attributes:
        name: Label (used in episode seeds' order and in reports).
        controller: ``cgt`` (the paper's game-theoretic controller, with ``r_r``) or ``mg``
            (plain mass-damper, no pull towards the reference).
        r_r: The CGT's robot effort weight R_r (1/N^2) on both axes; the paper's 5e-4 gives
            a pull of 89 N/m + 8.5 N s/m, 5e-5 gives 312 N/m + 27 N s/m (the real robot of
            davide's trials pulled with ~309 N/m). Only read for ``cgt``.
        M: Admittance inertia (kg) on both axes.
        C: Admittance damping (N s/m) on both axes.
        force_lead_s: How far the logged force leads the logged motion (s): the episode's
            force column at t holds the force of t + lead (the last samples are dropped).
            Adriano's logs fit ``u_h(t - 0.12..0.16 s) = 60 xd(t)`` best (R^2 0.6-0.7,
            against 0.55 without a lag), as if his force topic were stamped that much
            late; 0 leaves the episode as simulated.
    """

    name: str
    controller: str = "cgt"
    r_r: float = 5e-4
    M: float = 10.0
    C: float = 100.0
    force_lead_s: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"SimRobot.name must be a non-empty string, got {self.name!r}")
        if self.controller not in SIM_CONTROLLERS:
            raise ValueError(
                f"SimRobot {self.name!r}: controller must be one of {list(SIM_CONTROLLERS)}, "
                f"got {self.controller!r}"
            )
        for attr in ("r_r", "M", "C"):
            v = getattr(self, attr)
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not np.isfinite(v)
                or v <= 0
            ):
                raise ValueError(
                    f"SimRobot {self.name!r}: {attr} must be a positive number, got {v!r}"
                )
        lead = self.force_lead_s
        if isinstance(lead, bool) or not isinstance(lead, int | float) or not 0 <= lead < 1:
            raise ValueError(
                f"SimRobot {self.name!r}: force_lead_s must be in [0, 1) s, got {lead!r}"
            )

    def sim_kwargs(self) -> dict[str, Any]:
        """``controller``, ``controller_config`` and ``impedance`` for :class:`SimConfig`."""
        impedance = ImpedanceParams(M=[self.M, self.M], C=[self.C, self.C])
        config = CGTConfig(R_r=[self.r_r, self.r_r]) if self.controller == "cgt" else None
        return {"controller": self.controller, "controller_config": config, "impedance": impedance}

    def log(self, episode: Episode) -> Episode:
        """The episode as this robot's logs would show it (see ``force_lead_s``)."""
        lead = int(round(self.force_lead_s / float(np.median(np.diff(episode.t)))))
        if lead == 0:
            return episode
        n = len(episode) - lead
        if n < 2:
            raise ValueError(
                f"episode {episode.meta.episode_id!r} ({len(episode)} samples) is shorter than "
                f"the force lead of robot {self.name!r} ({lead} samples)"
            )
        return replace(episode.slice(0, n), u_h=episode.u_h[lead:].copy())


@dataclass(frozen=True)
class RobotRanges:
    """Ranges robots are drawn from for domain randomisation (:func:`random_robots`).

    Every draw is independent: the controller (``mg``, a plain mass-damper, with
    probability ``mg_fraction``, else the CGT), the CGT's effort weight R_r (log-uniform;
    3e-5 pulls with ~405 N/m, 3e-3 with ~26 N/m), the admittance inertia and damping
    (log-uniform), and, with probability ``lead_fraction``, a force logged early by a
    uniform lead (adriano's logs look like that, by 0.12-0.16 s).
    """

    r_r: tuple[float, float] = (3e-5, 3e-3)
    M: tuple[float, float] = (2.0, 12.0)
    C: tuple[float, float] = (40.0, 130.0)
    mg_fraction: float = 1.0 / 3.0
    lead_fraction: float = 0.3
    lead_s: tuple[float, float] = (0.04, 0.16)

    def __post_init__(self) -> None:
        for name in ("r_r", "M", "C", "lead_s"):
            lo, hi = getattr(self, name)
            if not (np.isfinite(lo) and np.isfinite(hi) and 0 <= lo <= hi):
                raise ValueError(
                    f"RobotRanges.{name} must be (low, high) with 0 <= low <= high, "
                    f"got {(lo, hi)!r}"
                )
            if name != "lead_s" and lo <= 0:
                raise ValueError(f"RobotRanges.{name} must be positive, got {(lo, hi)!r}")
        for name in ("mg_fraction", "lead_fraction"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"RobotRanges.{name} must be in [0, 1], got {v!r}")
        if self.lead_s[1] >= 1.0:
            raise ValueError(f"RobotRanges.lead_s must stay below 1 s, got {self.lead_s!r}")


def random_robots(
    n: int, seed: int = 0, ranges: RobotRanges | None = None, *, prefix: str = "rand"
) -> tuple[SimRobot, ...]:
    """``n`` robots drawn from ``ranges`` (domain randomisation), reproducible by ``seed``.

    The values are rounded (M, C to 0.01, the lead to 1 ms) so that the robots print and
    round-trip through JSON cleanly. Names are ``<prefix>-00``, ``<prefix>-01``, ...
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"random_robots: n must be an integer >= 1, got {n!r}")
    r = ranges if ranges is not None else RobotRanges()
    rng = np.random.default_rng(seed)

    def log_uniform(lo_hi: tuple[float, float]) -> float:
        return float(np.exp(rng.uniform(np.log(lo_hi[0]), np.log(lo_hi[1]))))

    out = []
    for i in range(n):
        # fixed order of draws per robot, whatever the controller, so robot i does not
        # depend on the ranges' fractions of robots before it
        u_ctrl, r_r, m, c, u_lead = (
            rng.random(),
            log_uniform(r.r_r),
            log_uniform(r.M),
            log_uniform(r.C),
            rng.random(),
        )
        lead = float(rng.uniform(*r.lead_s))
        out.append(
            SimRobot(
                f"{prefix}-{i:02d}",
                "mg" if u_ctrl < r.mg_fraction else "cgt",
                r_r=float(f"{r_r:.3g}"),
                M=round(m, 2),
                C=round(c, 2),
                force_lead_s=round(lead, 3) if u_lead < r.lead_fraction else 0.0,
            )
        )
    return tuple(out)


#: The robots of the default base dataset: 36 robots drawn from :class:`RobotRanges`
#: (domain randomisation, seed 0). Nothing of the real recordings goes into them but the
#: ranges, which span the paper's robot (M 10 kg, C 100 N s/m, CGT pull 89 N/m), the one
#: fitted to davide's logs (~309 N/m) and adriano's (no pull, C ~ 60 N s/m, force early).
RANDOM_ROBOTS: tuple[SimRobot, ...] = random_robots(36, seed=0)

#: The base dataset's robots before domain randomisation: the paper's CGT, a CGT pulling
#: like the robot fitted to davide's logs (M 10 kg, C 100 N s/m, ~309 N/m,
#: docs/calibration.md), and a light mass-damper with no pull (adriano's robot barely
#: pulled: C ~ 60 N s/m).
MIXED_ROBOTS: tuple[SimRobot, ...] = (
    SimRobot("paper-cgt", "cgt", r_r=5e-4),
    SimRobot("real-pull-cgt", "cgt", r_r=5e-5),
    SimRobot("light-mg", "mg", M=3.0, C=60.0),
)

#: Tried and not kept (worse on validation): davide's pull plus an adriano-like robot whose
#: force is logged 0.13 s early (``SimRobot.force_lead_s``), identified on all real trials.
LAGGED_ROBOTS: tuple[SimRobot, ...] = (
    SimRobot("real-pull-cgt", "cgt", r_r=5e-5),
    SimRobot("lagged-mg", "mg", M=2.0, C=60.0, force_lead_s=0.13),
)

#: The paper's robot only (the base dataset before calibration), for comparison.
PAPER_ROBOTS: tuple[SimRobot, ...] = (SimRobot("paper-cgt", "cgt", r_r=5e-4),)


@dataclass(frozen=True)
class SimToRealConfig:
    """Everything the sim-to-real comparison depends on.

    Attributes:
        trajectories: Trajectories of the base dataset (training ones only, not ``eval``).
        subjects: Simulated subjects (names in :data:`phri_intent.operator.SUBJECTS`).
        robots: Robots the base dataset is simulated on (default: :data:`RANDOM_ROBOTS`).
        scales: Spatial scales the simulated episodes are copied at (see
            :func:`scale_episode`): 1 keeps them as simulated; larger scales give the
            faster, longer motions of adriano's trials (0.2 m/s peaks, where the simulated
            tasks move at ~0.06 m/s).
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
        episodes: Episodes per (trajectory, subject, robot).
        sim_val_fraction: Fraction of the simulated episodes held out to pick the
            pre-training epoch.
        preset: Model / training preset (``quick``, ``paper`` or a TOML file).
        pretrain_epochs: Pre-training epochs (overrides the preset).
        pretrain_stride: Step between pre-training windows (samples).
        finetune_epochs: Fine-tuning epochs, both for the FC head only and for all layers.
        finetune_lr: Fine-tuning learning rate (FC head only).
        finetune_all_lr: Fine-tuning learning rate (all layers).
        scratch_epochs: Epochs of the model trained on the real trials only.
        real_stride: Step between training windows cut from real trials (samples).
        val_fraction: Fraction of each training trial kept for validation (model
            selection), in ``val_blocks`` blocks (:func:`split_validation`).
        val_blocks: Number of validation blocks per training trial: 1 is the middle.
        eval_stride: Step between scored windows of the held-out trial.
        memory_k: Neighbours a task memory averages.
        memory_tau: Seconds that scale velocity in the memory's state key.
        memory_radii: Radii (m) a task memory's weight may fade over; each fold keeps, per
            row, the one with the lowest cross-fitted validation e_RMS at H50 (see
            :func:`fit_task_memory`); the first where a fold has a single training trial.
        memory_stride: Step between the training windows a task memory stores (samples).
        twins: Simulated twins per training trial for the ``sim+twin`` row
            (:func:`simulate_twins`).
        twin_lead_s: Range of how far the twin's intent runs ahead of the recorded path (s).
        twin_force_ratio: A drawn twin is kept only if its mean force is within this
            factor of the trial's (a robot and arm that reproduce the trial at about its
            force); at most ``10 * twins`` are drawn.
        twin_epochs: Epochs of the ``sim+twin`` fine-tuning (every layer; the last is kept:
            the twins cover the validation blocks' paths, so those cannot pick it).
        twin_lr: Its learning rate.
        seed: Seed of the simulation, the weight initialisation and the shuffling.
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
    episodes: int = 1
    sim_val_fraction: float = 0.15
    preset: str = "quick"
    pretrain_epochs: int = 40
    pretrain_stride: int = 24
    finetune_epochs: int = FINETUNE_EPOCHS
    finetune_lr: float = FINETUNE_LR["lstm"]
    finetune_all_lr: float = FINETUNE_LR["none"]
    scratch_epochs: int = 30
    real_stride: int = FINETUNE_STRIDE
    val_fraction: float = FINETUNE_VAL_FRACTION
    val_blocks: int = FINETUNE_VAL_BLOCKS
    eval_stride: int = 1
    memory_k: int = 40
    memory_tau: float = 1.0
    memory_radii: tuple[float, ...] = RADII
    memory_stride: int = 2
    twins: int = 64
    twin_lead_s: tuple[float, float] = (0.0, 0.2)
    twin_force_ratio: float = 2.0
    twin_epochs: int = 8
    twin_lr: float = 1e-3
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "trajectories", tuple(self.trajectories))
        object.__setattr__(self, "subjects", tuple(self.subjects))
        object.__setattr__(self, "robots", tuple(self.robots))
        object.__setattr__(self, "scales", tuple(float(v) for v in self.scales))
        object.__setattr__(self, "intermittency", tuple(self.intermittency))
        object.__setattr__(self, "burst_s", tuple(self.burst_s))
        check_obstacle_size(self.wide_obstacle, "SimToRealConfig.wide_obstacle")
        object.__setattr__(self, "wide_obstacle", tuple(float(v) for v in self.wide_obstacle))
        object.__setattr__(
            self, "memory_radii", check_radii(self.memory_radii, "SimToRealConfig.memory_radii")
        )
        if not (np.isfinite(self.memory_tau) and self.memory_tau > 0):
            raise ValueError(
                f"SimToRealConfig.memory_tau must be a positive number, got {self.memory_tau!r}"
            )
        object.__setattr__(self, "pace", tuple(self.pace))
        object.__setattr__(self, "twin_lead_s", tuple(self.twin_lead_s))
        lead = self.twin_lead_s
        if len(lead) != 2 or not 0.0 <= lead[0] <= lead[1] <= 2.0:
            raise ValueError(
                f"SimToRealConfig.twin_lead_s must be (low, high) s with 0 <= low <= high <= 2, "
                f"got {lead!r}"
            )
        f_c = self.sensor_lowpass_hz
        if isinstance(f_c, bool) or not isinstance(f_c, int | float) or not 0 <= f_c <= 1000:
            raise ValueError(
                f"SimToRealConfig.sensor_lowpass_hz must be in [0, 1000] Hz (0: no filter), "
                f"got {f_c!r}"
            )
        k = self.motor_noise_hz_scale
        if isinstance(k, bool) or not isinstance(k, int | float) or not (np.isfinite(k) and k > 0):
            raise ValueError(
                f"SimToRealConfig.motor_noise_hz_scale must be a positive number, got {k!r}"
            )
        r = self.twin_force_ratio
        if isinstance(r, bool) or not isinstance(r, int | float) or not (np.isfinite(r) and r > 1):
            raise ValueError(f"SimToRealConfig.twin_force_ratio must be a number > 1, got {r!r}")
        for name in (
            "intermittent_fraction",
            "wide_fraction",
            "pace_fraction",
            "round_trip_fraction",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not 0.0 <= v <= 1.0:
                raise ValueError(f"SimToRealConfig.{name} must be in [0, 1], got {v!r}")
        for name, (lo_ok, hi_ok) in (
            ("intermittency", (0.0, 1.0)),
            ("burst_s", (0.1, 5.0)),
            ("pace", (0.2, 3.0)),
        ):
            rng_ = getattr(self, name)
            if len(rng_) != 2 or not lo_ok <= rng_[0] <= rng_[1] <= hi_ok:
                raise ValueError(
                    f"SimToRealConfig.{name} must be (low, high) with {lo_ok:g} <= low <= "
                    f"high <= {hi_ok:g}, got {rng_!r}"
                )
        if not self.scales or not all(np.isfinite(v) and v > 0 for v in self.scales):
            raise ValueError(
                f"SimToRealConfig.scales must be positive numbers, got {list(self.scales)}"
            )
        if not self.trajectories:
            raise ValueError("SimToRealConfig.trajectories must not be empty")
        for t in self.trajectories:
            if t not in TRAJECTORIES or t == "eval":
                allowed = [x for x in TRAJECTORIES if x != "eval"]
                raise ValueError(
                    f"SimToRealConfig.trajectories: {t!r} is not a training trajectory; "
                    f"allowed: {allowed}"
                )
        if not self.subjects:
            raise ValueError("SimToRealConfig.subjects must not be empty")
        for s in self.subjects:
            get_subject(s)  # raises naming the unknown subject
        if not self.robots or not all(isinstance(r, SimRobot) for r in self.robots):
            raise ValueError("SimToRealConfig.robots must be a non-empty tuple of SimRobot")
        names = [r.name for r in self.robots]
        if len(set(names)) != len(names):
            raise ValueError(f"SimToRealConfig.robots: duplicate robot names {names}")
        for name in (
            "episodes",
            "pretrain_epochs",
            "pretrain_stride",
            "finetune_epochs",
            "scratch_epochs",
            "real_stride",
            "val_blocks",
            "eval_stride",
            "memory_k",
            "memory_stride",
            "twins",
            "twin_epochs",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"SimToRealConfig.{name} must be an integer >= 1, got {v!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"SimToRealConfig.seed must be an integer >= 0, got {self.seed!r}")
        for name in ("sim_val_fraction", "val_fraction"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or not 0.0 < v < 0.5:
                raise ValueError(f"SimToRealConfig.{name} must be in (0, 0.5), got {v!r}")
        for name in ("finetune_lr", "finetune_all_lr", "twin_lr"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or not (np.isfinite(v) and v > 0):
                raise ValueError(f"SimToRealConfig.{name} must be a positive number, got {v!r}")
        load_preset(self.preset)  # raises naming a bad preset

    def configs(self) -> tuple[ModelConfig, TrainConfig]:
        """The preset's model config and its training config with this seed."""
        model_config, train_config = load_preset(self.preset)
        return model_config, replace(train_config, seed=self.seed)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON types."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "robots"}
        d["trajectories"] = list(self.trajectories)
        d["subjects"] = list(self.subjects)
        d["robots"] = [vars(r).copy() for r in self.robots]
        d["scales"] = list(self.scales)
        d["intermittency"] = list(self.intermittency)
        d["burst_s"] = list(self.burst_s)
        d["wide_obstacle"] = list(self.wide_obstacle)
        d["pace"] = list(self.pace)
        d["memory_radii"] = list(self.memory_radii)
        d["twin_lead_s"] = list(self.twin_lead_s)
        return d


def simulate_base(config: SimToRealConfig) -> list[Episode]:
    """The simulated base dataset: every (robot, trajectory, subject), no model in the loop.

    Each (robot, trajectory, subject) batch has its own seed (``config.seed`` + its index),
    so episode ids are unique and the dataset does not depend on the order of the loops.

    Returns:
        ``episodes * len(robots) * len(trajectories) * len(subjects) * len(scales)``
        episodes (each simulated one at every scale).
    """
    sims: list[SimConfig] = []
    logs: list[SimRobot] = []
    n = 0
    draws = np.random.default_rng([config.seed, 7])  # the operator randomisation
    wide_draws = np.random.default_rng([config.seed, 8])  # the wide obstacles
    pace_draws = np.random.default_rng([config.seed, 9])  # the subjects' pace
    trip_draws = np.random.default_rng([config.seed, 10])  # the round trips
    for robot in config.robots:
        kw = robot.sim_kwargs()
        for traj in config.trajectories:
            for subject in config.subjects:
                u, amount, burst = (
                    draws.random(),
                    draws.uniform(*config.intermittency),
                    draws.uniform(*config.burst_s),
                )
                person: str | SubjectProfile = subject
                if u < config.intermittent_fraction:
                    person = replace(get_subject(subject), intermittency=amount, burst_s=burst)
                person = _sensed(person, config)
                wide = wide_draws.random() < config.wide_fraction
                v, factor = pace_draws.random(), np.exp(pace_draws.uniform(*np.log(config.pace)))
                if v < config.pace_fraction:
                    profile = person if isinstance(person, SubjectProfile) else get_subject(person)
                    speed = float(np.clip(profile.speed_factor * factor, 0.2, 3.0))
                    person = replace(profile, speed_factor=speed)
                round_trip = bool(trip_draws.random() < config.round_trip_fraction)
                sims.append(
                    SimConfig(
                        trajectory=traj,
                        subject=person,
                        episodes=config.episodes,
                        seed=config.seed * 1000 + n,
                        obstacle_size=config.wide_obstacle if wide else OBSTACLE_SIZE,
                        round_trip=round_trip,
                        **kw,
                    )
                )
                logs.extend([robot] * config.episodes)
                n += 1
    logged = [robot.log(ep) for robot, ep in zip(logs, simulate_many(sims), strict=True)]
    return [scale_episode(ep, s) for s in config.scales for ep in logged]


def _sensed(person: str | SubjectProfile, config: SimToRealConfig) -> str | SubjectProfile:
    """The subject with the config's sensor low-pass and motor-noise corner (as is if 0, 1)."""
    if config.sensor_lowpass_hz == 0 and config.motor_noise_hz_scale == 1:
        return person
    profile = person if isinstance(person, SubjectProfile) else get_subject(person)
    hz = float(np.clip(profile.motor_noise_hz * config.motor_noise_hz_scale, 0.01, 50.0))
    return replace(profile, sensor_lowpass_hz=float(config.sensor_lowpass_hz), motor_noise_hz=hz)


def scale_episode(episode: Episode, scale: float) -> Episode:
    """The episode stretched in space by ``scale`` about its first position, same timing.

    Positions, references, velocities and forces are all multiplied by ``scale``: for the
    linear admittance and CGT (eq. 1-2, 11) a scaled trajectory is again a solution, so
    the copy is physically consistent for the robot (the person's force saturation and
    noise are not rescaled, which only makes the copy's person a stronger one).

    Returns:
        The episode itself for a scale of 1, else a scaled copy with id ``<id>-x<scale>``.
    """
    if scale == 1.0:
        return episode
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive number, got {scale!r}")
    o = episode.x[:1]  # (1, dof)
    return replace(
        episode,
        x=o + scale * (episode.x - o),
        xd=scale * episode.xd,
        u_h=scale * episode.u_h,
        u_r=scale * episode.u_r,
        x_ref_r=o + scale * (episode.x_ref_r - o),
        x_ref_h=o + scale * (episode.x_ref_h - o),
        meta=replace(episode.meta, episode_id=f"{episode.meta.episode_id}-x{scale:g}"),
    )


def pretrain(
    episodes: Sequence[Episode],
    config: SimToRealConfig,
    *,
    progress: bool = False,
) -> TrainResult:
    """Pre-train the window LSTM+FC on simulated episodes (validation: held-out episodes).

    Returns:
        The training result; its predictor is named ``sim``.
    """
    model_config, train_config = config.configs()
    train_config = replace(
        train_config, epochs=config.pretrain_epochs, stride=config.pretrain_stride
    )
    tr, va, _ = split_by_episode(
        len(episodes), val_fraction=config.sim_val_fraction, seed=config.seed
    )
    result = train_model(
        [episodes[i] for i in tr],
        [episodes[i] for i in va],
        model_config=model_config,
        train_config=train_config,
        progress=progress,
    )
    result.predictor.name = "sim"
    return result


@dataclass
class FoldResult:
    """One held-out trial.

    Attributes:
        person: Subject of the trial.
        test: Held-out trial id.
        train: Ids of the trials the fold trained on.
        scores: Per row, the held-out trial's errors (mm).
        val_e_rms_h50_mm: Per row, e_RMS at H50 on the validation blocks (mm): what settings
            may be chosen by.
        best_epoch: Per learned row, the epoch kept.
        wall_s: Per learned row, training wall time (s).
        memory_radius: Per ``+mem`` row, the radius (m) kept by cross-fitting on the
            validation blocks (:func:`fit_task_memory`).
    """

    person: str
    test: str
    train: list[str]
    scores: dict[str, EvalResult]
    val_e_rms_h50_mm: dict[str, float] = field(default_factory=dict)
    best_epoch: dict[str, int] = field(default_factory=dict)
    wall_s: dict[str, float] = field(default_factory=dict)
    memory_radius: dict[str, float] = field(default_factory=dict)


def _mean_force(episode: Episode) -> float:
    """Mean planar human force magnitude (N): what a twin must reproduce of its trial."""
    return float(np.mean(np.linalg.norm(episode.u_h[:, :2], axis=1)))


def simulate_twins(trial: Episode, config: SimToRealConfig) -> list[Episode]:
    """Simulated twins of a real trial: its reference and path, other robots and arms.

    Each twin runs :func:`phri_intent.tasks.task_from_episode` of the trial (its reference;
    the person's intent is their recorded path, ``twin_lead_s`` ahead) with a robot drawn
    from ``config.robots`` (logged as that robot logs) and an arm drawn from
    ``config.subjects`` on the recording's clock (:func:`phri_intent.operator.
    follow_recording`). A twin is kept only if its mean force is within
    ``twin_force_ratio`` of the trial's, so the robot and arm are ones that reproduce the
    trial at about its effort. The draws come from a stream of ``config.seed`` and the
    trial's id, so a trial has the same twins in every fold.

    Returns:
        ``config.twins`` episodes, or fewer if ``10 * twins`` draws did not give as many.

    Raises:
        ValueError: No draw reproduces the trial's force.
    """
    n = config.twins
    trial_id = trial.meta.episode_id
    rng = np.random.default_rng([config.seed, 11, zlib.crc32(trial_id.encode())])
    force = max(_mean_force(trial), 0.1)
    kept: list[Episode] = []
    drawn = 0
    while len(kept) < n and drawn < 10 * n:
        sims: list[SimConfig] = []
        robots: list[SimRobot] = []
        for _ in range(min(n - len(kept), 10 * n - drawn)):
            robot = config.robots[int(rng.integers(len(config.robots)))]
            subject = follow_recording(
                get_subject(config.subjects[int(rng.integers(len(config.subjects)))])
            )
            task = task_from_episode(trial, lead_s=float(rng.uniform(*config.twin_lead_s)))
            seed = int(rng.integers(2**31))
            sims.append(
                SimConfig(
                    trajectory=task.name,
                    subject=subject,
                    episodes=1,
                    seed=seed,
                    task=task,
                    **robot.sim_kwargs(),
                )
            )
            robots.append(robot)
        drawn += len(sims)
        for robot, ep in zip(robots, simulate_many(sims), strict=True):
            ep = robot.log(ep)
            ratio = _mean_force(ep) / force
            if 1.0 / config.twin_force_ratio <= ratio <= config.twin_force_ratio:
                meta = replace(ep.meta, episode_id=f"{trial_id}/twin-{len(kept):03d}")
                kept.append(replace(ep, meta=meta))
    if not kept:
        raise ValueError(
            f"no simulated twin of trial {trial_id!r} in {drawn} draws has a mean force "
            f"within a factor {config.twin_force_ratio} of the trial's {force:.2f} N"
        )
    return kept


def fit_learned_rows(
    base: LSTMPredictor,
    train: Sequence[Episode],
    val: Sequence[Episode],
    config: SimToRealConfig,
    twins: Sequence[Episode] = (),
) -> tuple[dict[str, LSTMPredictor], dict[str, int], dict[str, float]]:
    """The learned rows' recipes: (a) FC head only, (e) all layers, (b) real-only, (f) twins.

    Args:
        base: The sim-pretrained model (not modified).
        train: Episodes to train on.
        val: Episodes that pick the epoch (may be empty: the last epoch is kept).
        config: Settings (epochs, learning rates, window stride).
        twins: Simulated twins of the training trials (:func:`simulate_twins`); with
            any, the ``sim+twin`` row is fine-tuned (every layer) on ``train`` plus them,
            for ``twin_epochs`` (the last is kept: the twins cover ``val``'s paths).

    Returns:
        ``(models, best_epoch, wall_s)``, each keyed ``sim+ft-fc``, ``sim+ft-all``,
        ``real-only`` and, with twins, ``sim+twin``.
    """
    _, train_config = config.configs()
    real_cfg = replace(train_config, stride=config.real_stride, val_stride=config.real_stride)
    models: dict[str, LSTMPredictor] = {}
    best: dict[str, int] = {}
    wall: dict[str, float] = {}

    # (a) the paper's transfer (LSTM frozen) and (e) fine-tuning every layer.
    for row, freeze, lr in (
        ("sim+ft-fc", "lstm", config.finetune_lr),
        ("sim+ft-all", "none", config.finetune_all_lr),
    ):
        t0 = time.perf_counter()
        res = finetune(
            base,
            train,
            val,
            train_config=replace(real_cfg, epochs=config.finetune_epochs, lr=lr),
            freeze=freeze,
        )
        models[row], best[row] = res.predictor, res.best_epoch
        wall[row] = time.perf_counter() - t0

    if twins:
        t0 = time.perf_counter()
        res = finetune(
            base,
            [*train, *twins],
            [],
            train_config=replace(real_cfg, epochs=config.twin_epochs, lr=config.twin_lr),
            freeze="none",
        )
        models["sim+twin"], best["sim+twin"] = res.predictor, res.best_epoch
        wall["sim+twin"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    res = train_model(
        train,
        val,
        model_config=base.config,  # the same architecture as the pre-trained model
        train_config=replace(real_cfg, epochs=config.scratch_epochs),
        layout=base.layout,
    )
    models["real-only"], best["real-only"] = res.predictor, res.best_epoch
    wall["real-only"] = time.perf_counter() - t0
    return models, best, wall


def run_fold(
    base: LSTMPredictor,
    train_trials: Sequence[Episode],
    test_trial: Episode,
    config: SimToRealConfig,
    twins: Mapping[str, Sequence[Episode]] | None = None,
) -> FoldResult:
    """Train every learned row on ``train_trials`` and score all rows on ``test_trial``.

    Args:
        base: The sim-pretrained model (not modified).
        train_trials: The person's other trials; the test trial must not be among them.
        test_trial: The held-out trial.
        config: Settings.
        twins: Simulated twins (:func:`simulate_twins`) by trial id, reused across folds;
            a training trial missing from it gets its twins simulated here. Never read
            for the held-out trial.

    Returns:
        :class:`FoldResult`.

    Raises:
        ValueError: The test trial is also a training trial, or no training trial.
    """
    if not train_trials:
        raise ValueError("run_fold needs at least one training trial")
    test_id = test_trial.meta.episode_id
    if any(e.meta.episode_id == test_id or e is test_trial for e in train_trials):
        raise ValueError(f"held-out trial {test_id!r} is also a training trial")
    layout = base.layout
    pieces, val_blocks = split_validation(
        train_trials, config.val_fraction, layout, config.val_blocks
    )
    t0 = time.perf_counter()
    twins = twins or {}
    fold_twins = [
        ep
        for trial in train_trials
        for ep in (twins.get(trial.meta.episode_id) or simulate_twins(trial, config))
    ]
    twin_s = time.perf_counter() - t0
    learned, best, wall = fit_learned_rows(base, pieces, val_blocks, config, fold_twins)
    wall["twins"] = twin_s
    models: dict[str, Any] = {
        **learned,
        "sim-only": base,
        **{
            name: make_baseline(name, layout)
            for name in ("constant-velocity", "constant-acceleration", "impedance")
        },
    }

    radius: dict[str, float] = {}
    mem_val: dict[str, float] = {}
    for row in MEMORY_ROWS:
        t0 = time.perf_counter()
        mp, r_best, v_best = fit_task_memory(models[row], train_trials, val_blocks, config)
        models[f"{row}+mem"] = mp
        radius[f"{row}+mem"], mem_val[f"{row}+mem"] = r_best, v_best
        wall[f"{row}+mem"] = time.perf_counter() - t0

    scores: dict[str, EvalResult] = {}
    val: dict[str, float] = {}
    for row in ROWS:
        scores[row] = evaluate(models[row], [test_trial], stride=config.eval_stride)
        if row in mem_val:  # the memory holds the validation blocks: the cross-fitted score
            val[row] = mem_val[row]
            continue
        v = evaluate(models[row], val_blocks, horizons=(50,), stride=config.real_stride)
        val[row] = v.e_rms(50)[0]
    return FoldResult(
        person=test_trial.meta.subject,
        test=test_id,
        train=[e.meta.episode_id for e in train_trials],
        scores=scores,
        val_e_rms_h50_mm=val,
        best_epoch=best,
        wall_s=wall,
        memory_radius=radius,
    )


def fit_task_memory(
    model: Any,
    train_trials: Sequence[Episode],
    val_blocks: Sequence[Episode],
    config: SimToRealConfig,
) -> tuple[MemoryPredictor, float, float]:
    """A task memory of ``model`` over the whole training trials, radius cross-fitted.

    The radius is chosen among ``config.memory_radii`` by
    :func:`phri_intent.predict.memory.cross_fit`.

    Returns:
        ``(model + memory, radius (m), cross-fitted validation e_RMS at H50 (mm))``.
    """
    memory, score = cross_fit(
        model,
        train_trials,
        val_blocks,
        radii=config.memory_radii,
        k=config.memory_k,
        tau=config.memory_tau,
        stride=config.memory_stride,
        val_stride=config.real_stride,
    )
    return MemoryPredictor(model, memory), memory.radius, score


def person_folds(real: Sequence[Episode]) -> list[tuple[list[Episode], Episode]]:
    """Leave-one-trial-out inside each person: ``(that person's other trials, held-out)``.

    Persons are taken from ``meta.subject`` in first-appearance order; a person with a single
    trial gives no fold.
    """
    persons: dict[str, list[Episode]] = {}
    for ep in real:
        persons.setdefault(ep.meta.subject, []).append(ep)
    folds = []
    for trials in persons.values():
        if len(trials) < 2:
            continue
        for i, test in enumerate(trials):
            folds.append(([e for j, e in enumerate(trials) if j != i], test))
    return folds


def summarize(folds: Sequence[FoldResult]) -> dict[str, Any]:
    """Mean +- std across held-out trials, per person and pooled, and the H50 gains.

    Returns:
        ``{group: {"n_trials", "rows": {row: {"H": {"e_rms_mm", "e_rms_std_mm", "e_max_mm",
        "e_max_std_mm"}}}, "val_e_rms_h50_mm": {row: mean}, "gain_h50": {"vs_real_only",
        "vs_constant_velocity"}}}`` for each person and ``"pooled"``. A gain is
        ``1 - e(sim+ft-fc) / e(other)`` of the mean e_RMS at H50 across held-out trials.
    """
    groups: dict[str, list[FoldResult]] = {}
    for f in folds:
        groups.setdefault(f.person, []).append(f)
    groups["pooled"] = list(folds)
    out: dict[str, Any] = {}
    for g, members in groups.items():
        rows: dict[str, Any] = {}
        for row in ROWS:
            hz: dict[str, dict[str, float]] = {}
            for h in HORIZONS:
                rm, rs = mean_std([f.scores[row].trials[0].e_rms_mm[h] for f in members])
                xm, xs = mean_std([f.scores[row].trials[0].e_max_mm[h] for f in members])
                hz[str(h)] = {
                    "e_rms_mm": rm,
                    "e_rms_std_mm": rs,
                    "e_max_mm": xm,
                    "e_max_std_mm": xs,
                }
            rows[row] = hz
        a = rows["sim+ft-fc"]["50"]["e_rms_mm"]
        am = rows["sim+ft-fc+mem"]["50"]["e_rms_mm"]
        out[g] = {
            "n_trials": len(members),
            "rows": rows,
            "val_e_rms_h50_mm": {
                row: float(np.mean([f.val_e_rms_h50_mm[row] for f in members])) for row in ROWS
            },
            "gain_h50": {
                "vs_real_only": 1.0 - a / rows["real-only"]["50"]["e_rms_mm"],
                "vs_constant_velocity": 1.0 - a / rows["constant-velocity"]["50"]["e_rms_mm"],
                "ft_all_vs_real_only": 1.0
                - rows["sim+ft-all"]["50"]["e_rms_mm"] / rows["real-only"]["50"]["e_rms_mm"],
                "ft_all_vs_constant_velocity": 1.0
                - rows["sim+ft-all"]["50"]["e_rms_mm"]
                / rows["constant-velocity"]["50"]["e_rms_mm"],
                "twin_vs_real_only": 1.0
                - rows["sim+twin"]["50"]["e_rms_mm"] / rows["real-only"]["50"]["e_rms_mm"],
                "twin_vs_constant_velocity": 1.0
                - rows["sim+twin"]["50"]["e_rms_mm"] / rows["constant-velocity"]["50"]["e_rms_mm"],
                "mem_vs_real_only_mem": 1.0 - am / rows["real-only+mem"]["50"]["e_rms_mm"],
                "mem_vs_real_only": 1.0 - am / rows["real-only"]["50"]["e_rms_mm"],
                "mem_vs_constant_velocity": 1.0 - am / rows["constant-velocity"]["50"]["e_rms_mm"],
                "mem_vs_constant_velocity_mem": 1.0
                - am / rows["constant-velocity+mem"]["50"]["e_rms_mm"],
            },
            "wins_h50": {
                f"{row}_beats_{other}": int(
                    sum(
                        f.scores[row].trials[0].e_rms_mm[50]
                        < f.scores[other].trials[0].e_rms_mm[50]
                        for f in members
                    )
                )
                for row, other in (
                    ("sim+ft-fc", "real-only"),
                    ("sim+ft-fc", "constant-velocity"),
                    ("sim+ft-all", "real-only"),
                    ("sim+ft-all", "constant-velocity"),
                    ("sim+twin", "real-only"),
                    ("sim+twin", "constant-velocity"),
                    ("sim+ft-fc+mem", "real-only+mem"),
                    ("sim+ft-fc+mem", "constant-velocity"),
                )
            },
        }
    return out


def fold_record(f: FoldResult) -> dict[str, Any]:
    """One fold as plain JSON types."""
    return {
        "person": f.person,
        "test": f.test,
        "train": f.train,
        "e_rms_mm": {
            row: {str(h): v for h, v in s.trials[0].e_rms_mm.items()} for row, s in f.scores.items()
        },
        "e_max_mm": {
            row: {str(h): v for h, v in s.trials[0].e_max_mm.items()} for row, s in f.scores.items()
        },
        "val_e_rms_h50_mm": f.val_e_rms_h50_mm,
        "best_epoch": f.best_epoch,
        "wall_s": f.wall_s,
        "memory_radius_m": f.memory_radius,
    }


def run_sim_to_real(
    real: Sequence[Episode],
    config: SimToRealConfig,
    *,
    base: LSTMPredictor | None = None,
    save_base: Path | str | None = None,
    on_fold: Callable[[FoldResult], None] | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """The whole comparison; returns a JSON-able record.

    Args:
        real: The real trials (each with ``meta.subject`` naming the person).
        config: Settings.
        base: A sim-pretrained model to use instead of simulating and pre-training one.
        save_base: Where to save the pre-trained model as a checkpoint (None: not saved).
        on_fold: Called after each fold (e.g. to log progress).
        progress: tqdm bar while pre-training.

    Returns:
        ``{"config", "sim": {...}, "pretrain": {...}, "folds": [...], "summary": {...},
        "wall_s": {...}}``.

    Raises:
        ValueError: No person has two trials (no fold to run).
    """
    folds_in = person_folds(real)
    if not folds_in:
        raise ValueError("no person has at least two real trials: nothing to hold out")
    wall: dict[str, float] = {}
    sim_info: dict[str, Any] = {}
    pre_info: dict[str, Any] = {}
    if base is None:
        t0 = time.perf_counter()
        sim_eps = simulate_base(config)
        wall["simulate"] = time.perf_counter() - t0
        sim_info = {
            "episodes": len(sim_eps),
            "samples": int(sum(len(e) for e in sim_eps)),
            "robot_time_s": float(sum(e.duration for e in sim_eps)),
        }
        t0 = time.perf_counter()
        res = pretrain(sim_eps, config, progress=progress)
        wall["pretrain"] = time.perf_counter() - t0
        base = res.predictor
        pre_info = {
            "best_epoch": res.best_epoch,
            "best_val_e_rms_h50_mm": float(base.provenance.get("best_val_e_rms_mm", np.nan)),
            "n_train_windows": int(base.provenance.get("n_train_windows", 0)),
            "history": [vars(h) for h in res.history],
        }
    if save_base is not None:
        save_checkpoint(save_base, base)
    t0 = time.perf_counter()
    # once per trial that trains some fold (a person's only trial trains none)
    twins: dict[str, list[Episode]] = {}
    for train_trials, _ in folds_in:
        for ep in train_trials:
            if ep.meta.episode_id not in twins:
                twins[ep.meta.episode_id] = simulate_twins(ep, config)
    wall["twins"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    folds: list[FoldResult] = []
    for train_trials, test in folds_in:
        f = run_fold(base, train_trials, test, config, twins)
        folds.append(f)
        if on_fold is not None:
            on_fold(f)
    wall["folds"] = time.perf_counter() - t0
    return {
        "config": config.to_dict(),
        "model_config": base.config.to_dict(),
        "sim": sim_info,
        "pretrain": pre_info,
        "folds": [fold_record(f) for f in folds],
        "summary": summarize(folds),
        "wall_s": wall,
    }


def load_base(path: Path | str) -> LSTMPredictor:
    """A sim-pretrained window model from a checkpoint (see ``save_base``).

    Raises:
        ValueError: The checkpoint holds another kind of predictor.
    """
    pred = load_predictor(path)
    if not isinstance(pred, LSTMPredictor):
        raise ValueError(f"{path}: holds a {type(pred).__name__}, not a window LSTM model")
    return pred
