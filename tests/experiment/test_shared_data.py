from pathlib import Path

import pytest

from phri_intent.experiment.protocols.shared_data import person_means, real_data_dir


def test_real_data_dir_prefers_the_argument_then_the_environment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("PHRI_SHARED_DATA", raising=False)
    assert real_data_dir("some/where", tmp_path) == Path("some/where")
    assert real_data_dir(None, tmp_path) == tmp_path / "real"
    monkeypatch.setenv("PHRI_SHARED_DATA", "/data/shared")
    assert real_data_dir(None, tmp_path) == Path("/data/shared/real")


def test_person_means_in_the_given_order() -> None:
    recs = [
        {"person": "b", "e_rms_h50_mm": {"x": 1.0, "y": 4.0}},
        {"person": "a", "e_rms_h50_mm": {"x": 2.0, "y": 6.0}},
        {"person": "b", "e_rms_h50_mm": {"x": 3.0, "y": 8.0}},
    ]
    out = person_means(recs, ["x"])
    assert list(out) == ["a", "b"] and out["b"] == {"x": 2.0}
    assert list(person_means(recs, ["x", "y"], ["b", "a"])) == ["b", "a"]
