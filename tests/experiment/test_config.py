"""Experiment configs: validation, the TOML presets, and overrides that drop nothing."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from phri_intent.experiment.paper.config import ExperimentConfig, experiment_preset, with_overrides

TINY = Path(__file__).with_name("tiny.toml")


@pytest.mark.parametrize(
    "field,value",
    [("max_iterations", 0), ("tol_mm", 0.0), ("tol_mm", -1.0), ("episodes_per_trajectory", 0)],
)
def test_bad_config_values(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        replace(ExperimentConfig(min_iterations=1), **{field: value})


def test_unknown_preset() -> None:
    with pytest.raises(ValueError, match="allowed"):
        experiment_preset("huge")


def test_toml_presets_equal_the_former_constructors() -> None:
    # The fingerprints of the if-chain presets before they became TOML files: a stage
    # cached by an earlier run of the same preset is still recognised.
    # Issue 23: quick runs Case I in a second process, which is not part of the
    # fingerprint (no result depends on it), and trains 6 epochs per model (was the
    # predictor preset's 12), which is: its stages are new.
    quick = experiment_preset("quick")
    assert quick == replace(ExperimentConfig(), processes=2, epochs=6)
    assert replace(quick, epochs=None).fingerprint() == "ca5336b016b084c5"
    paper = experiment_preset("paper")
    assert paper.fingerprint() == "faeaf9a6b78bcedc"
    assert paper == ExperimentConfig(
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
        processes=2,
    )
    tiny = experiment_preset(TINY)
    assert tiny.fingerprint() == "eda72d7c0f6de5af"
    assert tiny.trajectories == ("linear", "sine") and isinstance(tiny.transfer_subjects, tuple)


def test_preset_file_errors_name_the_file_and_key(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nepisodes = 3\n')
    with pytest.raises(ValueError, match=r"bad\.toml.*'episodes'"):
        experiment_preset(bad)
    bad.write_text("trajectories = 'linear'\n")
    with pytest.raises(ValueError, match="array of strings"):
        experiment_preset(bad)
    bad.write_text("window_stride = 0\n")
    with pytest.raises(ValueError, match="window_stride"):
        experiment_preset(bad)


def test_with_overrides_applies_every_value_and_refuses_none() -> None:
    cfg = experiment_preset("quick")
    assert with_overrides(cfg, seed=3, tol_mm=0.1) == replace(cfg, seed=3, tol_mm=0.1)
    assert with_overrides(cfg) == cfg
    # None is a value: taken where the field's default is None, refused elsewhere.
    assert with_overrides(replace(cfg, epochs=5), epochs=None).epochs is None
    with pytest.raises(ValueError, match=r"\['max_iterations', 'seed'\]"):
        with_overrides(cfg, seed=None, max_iterations=None, threads=1)
    with pytest.raises(ValueError, match="unknown field"):
        with_overrides(cfg, sead=1)


def test_configure_applies_what_is_given_and_caps_min_iterations() -> None:
    from phri_intent.experiment.paper.config import configure, experiment_preset

    quick = experiment_preset("quick")
    assert configure("quick") == quick
    one = configure("quick", max_iterations=1, seed=3)
    assert (one.max_iterations, one.min_iterations, one.seed) == (1, 1, 3)
    assert one.threads == quick.threads and one.tol_mm == quick.tol_mm
    with pytest.raises(ValueError, match="min_iterations"):
        configure("quick", max_iterations=1, min_iterations=3)


def test_smoke_preset_is_small_and_processes_change_no_fingerprint() -> None:
    smoke = experiment_preset("smoke")
    quick = experiment_preset("quick")
    assert smoke.name == "smoke" and smoke.max_iterations == 2 and smoke.epochs == 1
    assert smoke.episodes_per_trajectory < quick.episodes_per_trajectory
    assert replace(smoke, processes=1).fingerprint() == smoke.fingerprint()
    assert replace(smoke, threads=1).fingerprint() != smoke.fingerprint()
    with pytest.raises(ValueError, match="processes"):
        replace(smoke, processes=0)
