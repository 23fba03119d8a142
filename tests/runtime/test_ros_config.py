"""The ROS node's parameters checked before the master (issue 22): preflight and cleanup."""

from __future__ import annotations

from pathlib import Path

import pytest

from phri_intent.runtime.ros_config import (
    config_from_parameters,
    forget_after_run,
    forget_private_params,
    preflight,
    private_params,
)


def test_private_params_are_typed_as_rospy_types_them() -> None:
    argv = ["_reference_index:=19", "_alpha:=0.5", "_backend:=onnx", "/pose:=/p", "__ns:=x"]
    argv += ["_wrench/cutoff_hz:=5.0", "not-a-param"]
    assert private_params(argv) == {
        "reference_index": 19,
        "alpha": 0.5,
        "backend": "onnx",
        "wrench": {"cutoff_hz": 5.0},
    }


@pytest.fixture
def model(tmp_path: Path, small_lstm) -> Path:  # noqa: ANN001 - fixture of tests/runtime
    from phri_intent.predict.checkpoint import save_checkpoint

    return save_checkpoint(tmp_path / "m.pt", small_lstm)  # horizon 25


def test_a_bad_private_parameter_is_refused_before_the_master(model: Path) -> None:
    with pytest.raises(ValueError, match="reference_index.*horizon N=25.*999"):
        preflight({"model": str(model)}, ["_reference_index:=999"])
    with pytest.raises(ValueError, match="reference_index"):
        preflight({"model": str(model)}, ["_reference_index:=-1"])
    with pytest.raises(ValueError, match="unknown parameter.*refernce_index"):
        preflight({"model": None}, ["_refernce_index:=3"])
    with pytest.raises(ValueError, match="'model'.*gone.pt"):
        preflight({"model": str(model.with_name("gone.pt"))})
    config = preflight({"model": str(model)}, ["_reference_index:=24"])
    assert config is not None and config.reference_index == 24


def test_a_bad_config_file_is_refused_before_the_master(tmp_path: Path, model: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[ros\n")
    with pytest.raises(ValueError, match="bad.toml: not valid TOML"):
        preflight({"config": str(bad)})
    with pytest.raises(ValueError, match="none.toml: no such file"):
        preflight({"config": str(tmp_path / "none.toml")})
    ok = tmp_path / "ok.toml"
    ok.write_text(f'[ros]\nmodel = "{model}"\nbackend = "tpu"\n')
    with pytest.raises(ValueError, match="backend"):
        preflight({"config": str(ok)})
    ok.write_text('[ros]\nfallback = "hold"\n')  # the model comes from the master
    assert preflight({"config": str(ok)}) is None


def test_forget_removes_what_the_command_line_set() -> None:
    deleted: list[str] = []

    def delete(name: str) -> None:
        if name == "~alpha":
            raise KeyError(name)  # already gone
        deleted.append(name)

    argv = ["_reference_index:=999", "_alpha:=0.3", "/a:=/b"]
    assert forget_private_params(argv, delete) == ["~reference_index"]
    assert deleted == ["~reference_index"]
    assert forget_after_run(argv) == []  # no rospy initialised in this process: nothing set


def test_config_from_parameters_flags_win_over_parameters_over_the_toml(tmp_path: Path) -> None:
    toml = tmp_path / "ros.toml"
    toml.write_text('[ros]\nmodel = "a.pt"\nalpha = 0.5\ngap_factor = 3.0\n')
    params = {"config": str(toml), "alpha": 0.6, "wrench": {"cutoff_hz": 5.0}}
    cfg = config_from_parameters(params, {"alpha": 0.7, "backend": None})
    assert (cfg.model, cfg.alpha, cfg.gap_factor) == ("a.pt", 0.7, 3.0)
    assert cfg.wrench.cutoff_hz == 5.0
    assert "config" in params  # the caller's parameters are left as they were
    plain = config_from_parameters({"model": "b.pt"}, None)
    assert (plain.model, plain.alpha) == ("b.pt", None)
    with pytest.raises(ValueError, match="no_such_key"):
        config_from_parameters({"model": "b.pt", "no_such_key": 1})
