"""Configuration of the paper's experiments (iterations, transfer, controller comparison).

Presets are constructors (:func:`experiment_preset`), not flags spread through the code.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, replace

TRAIN_TRAJECTORIES: tuple[str, ...] = ("linear", "curved", "sine")
EVAL_TRAJECTORY = "eval"
HORIZONS: tuple[int, ...] = (5, 10, 20, 50)


@dataclass(frozen=True)
class ExperimentConfig:
    """Everything one run of the paper's procedure needs.

    Attributes:
        name: Name of the experiment preset this came from (``quick``, ``paper``, ``tiny``).
        preset: Name of the predictor preset (``quick`` or ``paper``, or a TOML path).
        base_subject: Simulated subject that trains the base model.
        transfer_subjects: Subjects of transfer Case II, each gets its own fine-tuned model.
        episodes_per_trajectory: Repetitions of each training trajectory per iteration
            (the paper: 20).
        val_episodes_per_trajectory: Extra repetitions per trajectory kept for validation.
        test_episodes_per_trajectory: Extra repetitions per trajectory, collected with the
            model under test in the loop, on which that model is scored.
        max_iterations: Upper bound on models M_0..M_{max-1} (the paper ran four).
        tol_mm: Stop when |e_RMS^{k+1} - e_RMS^k| at the stop horizon is below this (mm).
        stop_horizon: Horizon (samples) of the e_RMS used by the stop criterion.
        min_iterations: Run at least this many models even if the criterion is met early
            (the paper went on to four "to evaluate if iterating more can produce some
            improvement").
        transfer_episodes_per_trajectory: Size of a transfer dataset D_TL per trajectory.
        transfer_test_episodes_per_trajectory: Held-out repetitions scored before/after TL.
        transfer_epochs: Epochs of FC fine-tuning.
        controller_trials_per_trajectory: Trials per trajectory of the controller comparison.
        epochs: Training epochs per iteration (None: the predictor preset's).
        window_stride: Stride between training windows (samples).
        seed: Master seed; every stage derives its own from it.
        threads: torch threads for training and inference.
    """

    name: str = "quick"
    preset: str = "quick"
    base_subject: str = "base"
    transfer_subjects: tuple[str, ...] = ("cautious", "firm", "gentle", "hasty", "laggard")
    episodes_per_trajectory: int = 10
    val_episodes_per_trajectory: int = 2
    test_episodes_per_trajectory: int = 3
    max_iterations: int = 4
    tol_mm: float = 0.05
    stop_horizon: int = 50
    min_iterations: int = 4
    transfer_episodes_per_trajectory: int = 3
    transfer_test_episodes_per_trajectory: int = 3
    transfer_epochs: int = 8
    controller_trials_per_trajectory: int = 6
    epochs: int | None = None
    window_stride: int = 4
    seed: int = 0
    threads: int = 2
    trajectories: tuple[str, ...] = field(default=TRAIN_TRAJECTORIES)

    def __post_init__(self) -> None:
        positive = (
            "episodes_per_trajectory",
            "val_episodes_per_trajectory",
            "test_episodes_per_trajectory",
            "max_iterations",
            "transfer_episodes_per_trajectory",
            "transfer_test_episodes_per_trajectory",
            "transfer_epochs",
            "controller_trials_per_trajectory",
            "window_stride",
            "threads",
            "min_iterations",
        )
        for name in positive:
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        if self.epochs is not None and self.epochs < 1:
            raise ValueError(f"epochs must be >= 1 or None, got {self.epochs!r}")
        if not self.tol_mm > 0:
            raise ValueError(f"tol_mm (the stop tolerance) must be positive, got {self.tol_mm!r}")
        if self.stop_horizon not in HORIZONS:
            raise ValueError(f"stop_horizon must be one of {HORIZONS}, got {self.stop_horizon!r}")
        if self.min_iterations > self.max_iterations:
            raise ValueError(
                f"min_iterations ({self.min_iterations}) exceeds max_iterations "
                f"({self.max_iterations})"
            )
        if not self.trajectories:
            raise ValueError("trajectories must not be empty")

    def to_dict(self) -> dict[str, object]:
        """Plain JSON-able dict."""
        return asdict(self)

    def fingerprint(self) -> str:
        """Short hash identifying this configuration (stages of two runs never mix)."""
        blob = json.dumps(self.to_dict(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


def experiment_preset(name: str) -> ExperimentConfig:
    """The ``quick`` (about 15 min on 2 cores) or ``paper`` (the paper's sizes) preset.

    Raises:
        ValueError: ``name`` is not a known preset.
    """
    if name == "quick":
        return ExperimentConfig()
    if name == "paper":
        return ExperimentConfig(
            name="paper",
            preset="paper",
            episodes_per_trajectory=20,
            val_episodes_per_trajectory=3,
            test_episodes_per_trajectory=5,
            max_iterations=4,
            transfer_episodes_per_trajectory=4,
            transfer_test_episodes_per_trajectory=4,
            transfer_epochs=15,
            controller_trials_per_trajectory=10,
            epochs=None,
            window_stride=1,
            threads=4,
        )
    if name == "tiny":
        # For tests: the whole procedure in well under a minute.
        return ExperimentConfig(
            name="tiny",
            transfer_subjects=("gentle", "hasty"),
            episodes_per_trajectory=1,
            val_episodes_per_trajectory=1,
            test_episodes_per_trajectory=1,
            max_iterations=2,
            min_iterations=2,
            transfer_episodes_per_trajectory=1,
            transfer_test_episodes_per_trajectory=1,
            transfer_epochs=1,
            controller_trials_per_trajectory=2,
            epochs=1,
            window_stride=25,
            threads=1,
            trajectories=("linear", "sine"),
        )
    raise ValueError(f"unknown experiment preset {name!r}; allowed: 'quick', 'paper', 'tiny'")


def with_overrides(config: ExperimentConfig, **changes: object) -> ExperimentConfig:
    """A copy with the given fields replaced (None values are ignored)."""
    kept = {k: v for k, v in changes.items() if v is not None}
    return replace(config, **kept)  # type: ignore[arg-type]
