"""People kept aside: drawn from the built-in subjects' box, named by their seed."""

from __future__ import annotations

from dataclasses import fields

import pytest

from phri_intent.experiment.paper.forecast_value import ForecastValueConfig
from phri_intent.operator import SUBJECTS
from phri_intent.operator.population import draw_people, is_drawn, person
from phri_intent.sim import SimConfig, simulate


def test_drawn_people_lie_in_the_box_and_differ_from_every_built_in() -> None:
    people = draw_people(8, 3)
    assert [p.name for p in people] == [f"aside-3-{i}" for i in range(8)]
    built = list(SUBJECTS.values())
    varied = 0
    for f in fields(people[0]):
        vs = [getattr(b, f.name) for b in built]
        if f.name in ("name", "description"):
            continue
        for p in people:
            v = getattr(p, f.name)
            if isinstance(v, float):
                assert min(vs) <= v <= max(vs), f.name
            else:
                assert v in vs, f.name
        varied += len({getattr(p, f.name) for p in people}) > 1
    assert varied >= 14  # every parameter the built-ins vary is drawn, not copied
    for p in people:  # nobody is a built-in subject under another name
        assert all(p.K_h != b.K_h or p.speed_factor != b.speed_factor for b in built)


def test_a_seed_names_its_people() -> None:
    assert draw_people(3, 5) == draw_people(3, 5)
    assert draw_people(3, 5)[0] != draw_people(3, 6)[0]
    assert person("aside-5-2") == draw_people(3, 5)[2]
    assert is_drawn("aside-5-2") and not is_drawn("hasty") and not is_drawn("aside-x-1")
    with pytest.raises(ValueError, match="not a drawn person"):
        person("hasty")
    with pytest.raises(ValueError, match="n must be an integer >= 1"):
        draw_people(0, 1)


def test_a_drawn_person_runs_in_the_simulator_and_the_forecast_value_grid() -> None:
    p = draw_people(1, 2)[0]
    (ep,) = simulate(
        SimConfig(trajectory="linear", subject=p, controller="cgt", episodes=1, seed=4)
    )
    assert ep.x.shape[0] > 100
    cfg = ForecastValueConfig(subjects=(p.name, "cautious"), trials=2)
    assert cfg.subjects[0] == "aside-2-0"
    with pytest.raises(ValueError, match="or a drawn person"):
        ForecastValueConfig(subjects=("nobody",))
