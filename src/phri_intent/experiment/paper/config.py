"""Configuration of the paper's experiments (iterations, transfer, controller comparison).

Presets are TOML files (``presets/quick.toml``, ``presets/paper.toml``), the one preset
form of the package (the predictor presets are TOML too); :func:`experiment_preset` reads
a built-in name or a file.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from importlib import resources
from pathlib import Path

from phri_intent.metrics import HORIZONS

TRAIN_TRAJECTORIES: tuple[str, ...] = ("linear", "curved", "sine")
EVAL_TRAJECTORY = "eval"


@dataclass(frozen=True)
class ExperimentConfig:
    """Everything one run of the paper's procedure needs.

    Attributes:
        name: Name of the experiment preset this came from (``quick``, ``paper``, or a file's).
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
        threads: torch threads for training and evaluation (the predictor in the
            simulated loop always runs on one: its batch is too small for two to pay).
        processes: Processes the independent stages run in (1: one after the other; 2:
            Case I beside the other transfer stages). The results do not depend on it, so
            it is not part of :meth:`fingerprint`.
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
    processes: int = 1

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
            "processes",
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
        """Short hash identifying this configuration (stages of two runs never mix).

        ``processes`` is left out: how many processes ran the stages changes no result.
        """
        d = self.to_dict()
        del d["processes"]
        blob = json.dumps(d, sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


#: Built-in experiment presets (``presets/<name>.toml`` inside this package).
PRESETS: tuple[str, ...] = ("smoke", "quick", "paper")

_TUPLE_FIELDS = ("transfer_subjects", "trajectories")
_FLOAT_FIELDS = ("tol_mm",)


def config_from_toml(text: str, where: str) -> ExperimentConfig:
    """An :class:`ExperimentConfig` from TOML text (top-level keys are its fields).

    Fields not given keep their defaults; TOML arrays become tuples and integers given for
    float fields become floats, so a file and the equal constructor call have the same
    :meth:`~ExperimentConfig.fingerprint`.

    Raises:
        ValueError: Invalid TOML, an unknown key (named with ``where``), or a bad value.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{where}: not valid TOML: {exc}") from exc
    known = {f.name for f in fields(ExperimentConfig)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(known)}")
    for name in _TUPLE_FIELDS:
        if name in data:
            v = data[name]
            if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
                raise ValueError(f"{where}: {name} must be an array of strings, got {v!r}")
            data[name] = tuple(v)
    for name in _FLOAT_FIELDS:
        v = data.get(name)
        if isinstance(v, int) and not isinstance(v, bool):
            data[name] = float(v)
    return ExperimentConfig(**data)


def experiment_preset(name_or_path: str | Path) -> ExperimentConfig:
    """A built-in experiment preset, or an experiment TOML file.

    Built-in: ``smoke`` (every stage and the report in about a minute; its figures are not
    the paper's), ``quick`` (a few minutes on 2 cores) and ``paper`` (the paper's sizes).

    Raises:
        ValueError: ``name_or_path`` is neither a known preset nor an existing file, or the
            file is invalid.
    """
    if isinstance(name_or_path, str) and name_or_path in PRESETS:
        res = resources.files("phri_intent.experiment.paper") / "presets" / f"{name_or_path}.toml"
        return config_from_toml(res.read_text(encoding="utf-8"), f"preset {name_or_path!r}")
    path = Path(name_or_path)
    if not path.is_file():
        raise ValueError(
            f"unknown experiment preset {str(name_or_path)!r}; allowed: {list(PRESETS)} or an "
            "existing TOML file"
        )
    return config_from_toml(path.read_text(encoding="utf-8"), str(path))


def with_overrides(config: ExperimentConfig, **changes: object) -> ExperimentConfig:
    """A copy with the given fields replaced; every value given is applied.

    ``None`` is a value, not "keep": it is accepted only for the fields whose default is
    ``None`` (``epochs``: the predictor preset's), and refused for any other field, so a
    caller that means "not given" leaves the field out. An unknown field is refused.

    Raises:
        ValueError: An unknown field, or ``None`` for a field that does not take it.
    """
    by_name = {f.name: f for f in fields(ExperimentConfig)}
    unknown = sorted(set(changes) - set(by_name))
    if unknown:
        raise ValueError(f"with_overrides: unknown field(s) {unknown}; allowed: {sorted(by_name)}")
    refused = sorted(k for k, v in changes.items() if v is None and by_name[k].default is not None)
    if refused:
        raise ValueError(
            f"with_overrides: None given for {refused}, which do not take None; leave a field "
            "out to keep its value"
        )
    return replace(config, **changes)  # type: ignore[arg-type]


def configure(
    preset: str | Path,
    *,
    seed: int | None = None,
    threads: int | None = None,
    max_iterations: int | None = None,
    min_iterations: int | None = None,
    tol_mm: float | None = None,
    processes: int | None = None,
) -> ExperimentConfig:
    """The preset (a name or a TOML file) with the settings that are given (not None).

    ``min_iterations`` not given is capped at ``max_iterations``, so that ``--max-iterations
    1`` alone runs one iteration rather than failing the preset's ``min <= max``.

    Raises:
        ValueError: An unknown preset, or a setting the config refuses.
    """
    given = {
        "seed": seed,
        "threads": threads,
        "max_iterations": max_iterations,
        "min_iterations": min_iterations,
        "tol_mm": tol_mm,
        "processes": processes,
    }
    cfg = experiment_preset(preset)
    changes = {k: v for k, v in given.items() if v is not None}
    if min_iterations is None:
        top = cfg.max_iterations if max_iterations is None else max_iterations
        changes["min_iterations"] = min(cfg.min_iterations, top)
    return with_overrides(cfg, **changes)
