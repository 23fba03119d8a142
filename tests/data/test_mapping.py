"""Topic mappings: presets, TOML files and their validation."""

from __future__ import annotations

from pathlib import Path

import pytest

from phri_intent.data.mapping import ChannelSpec, TopicMapping


def test_mapping_from_toml_and_validation(tmp_path: Path) -> None:
    toml = tmp_path / "map.toml"
    toml.write_text(
        'preset = "6dof"\ntime_source = "receive"\n'
        '[u_h]\ntopic = "/ft"\nfile = "ft.csv"\n'
        'fields = ["f.x", "f.y", "f.z", "t.x", "t.y", "t.z"]\n'
    )
    m = TopicMapping.from_toml(toml)
    assert m.dof == 6 and m.time_source == "receive"
    assert m.u_h == ChannelSpec("/ft", "ft.csv", ("f.x", "f.y", "f.z", "t.x", "t.y", "t.z"))
    assert m.x == TopicMapping.six_dof().x
    assert TopicMapping.from_dict(m.to_dict()) == m
    assert TopicMapping.from_dict({}) == TopicMapping()
    with pytest.raises(ValueError, match="unknown keys.*'colour'"):
        TopicMapping.from_dict({"colour": "red"})
    with pytest.raises(ValueError, match="same number of axes"):
        TopicMapping.from_dict({"u_h": {"topic": "/w", "file": "w.csv", "fields": ["a"]}})
    with pytest.raises(ValueError, match="time_source"):
        TopicMapping(time_source="wall")
    bad = tmp_path / "bad.toml"
    bad.write_text("preset = ")
    with pytest.raises(ValueError, match="bad.toml"):
        TopicMapping.from_toml(bad)
