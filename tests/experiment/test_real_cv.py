"""The unseen-trials protocol: path shapes, the three fold kinds, recipes and the choice."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.protocols.real_cv import (
    BaselineRecipe,
    CVConfig,
    RidgeRecipe,
    choose_on_validation,
    fold_record,
    make_folds,
    path_shapes,
    run_fold,
    run_protocol,
    summarize,
)
from phri_intent.predict.ridge import RidgeConfig
from phri_intent.report.cv import render_unseen

torch.set_num_threads(1)

LAY = FeatureLayout(dof=2, window=16, horizon=50, dt=0.008)


def _trial(name: str, person: str, shape: str, seed: int, n: int = 420) -> Episode:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.008
    s = t / t[-1]
    if shape == "line":
        ref = np.stack([-0.3 + 0.6 * s, np.full_like(s, -0.6)], axis=1)
    else:
        ref = np.stack([-0.3 + 0.6 * s, -0.6 + 0.15 * np.sin(2 * np.pi * s)], axis=1)
    wobble = 0.01 * np.sin(5 * t + rng.uniform(0, 6))[:, None]
    x = ref + wobble
    xd = np.gradient(x, t, axis=0)
    return Episode(
        t=t,
        x=x,
        xd=xd,
        u_h=100.0 * xd + 10.0 * np.gradient(xd, t, axis=0),
        u_r=np.full_like(x, np.nan),
        x_ref_r=ref,
        x_ref_h=np.full_like(x, np.nan),
        meta=EpisodeMeta(episode_id=f"{person}/{name}", subject=person, source="csv"),
    )


def _trials() -> list[Episode]:
    return [
        _trial("trial_1", "a", "line", 0),
        _trial("trial_2", "a", "line", 1),
        _trial("trial_3", "a", "s", 2),
        _trial("trial_4", "a", "s", 3),
        _trial("trial_1", "b", "s", 4),
        _trial("trial_2", "b", "s", 5),
    ]


def test_path_shapes_tell_lines_from_s_shapes_and_ignore_direction() -> None:
    eps = _trials()
    assert path_shapes(eps) == [0, 0, 1, 1, 1, 1]
    back = eps[0]
    reversed_line = Episode(
        t=back.t,
        x=back.x[::-1].copy(),
        xd=-back.xd[::-1],
        u_h=back.u_h,
        u_r=back.u_r,
        x_ref_r=back.x_ref_r[::-1].copy(),
        x_ref_h=back.x_ref_h,
        meta=EpisodeMeta("a/rev", subject="a"),
    )
    assert path_shapes([back, reversed_line]) == [0, 0]


def test_folds_never_test_on_a_training_trial() -> None:
    folds = make_folds(_trials())
    kinds = [f.kind for f in folds]
    assert kinds.count("new-shape") == 2  # only person a has two shapes
    assert kinds.count("new-person") == 2
    assert kinds.count("trial") == 6
    for f in folds:
        train_ids = {e.meta.episode_id for e in f.train}
        assert train_ids.isdisjoint(e.meta.episode_id for e in f.test)
        if f.kind == "new-person":
            assert {e.meta.subject for e in f.train}.isdisjoint(e.meta.subject for e in f.test)
        if f.kind == "new-shape":
            shapes = path_shapes([*f.train, *f.test])
            assert set(shapes[: len(f.train)]).isdisjoint(shapes[len(f.train) :])
    with pytest.raises(ValueError, match="unknown fold kind"):
        make_folds(_trials(), kinds=("new-robot",))


def test_protocol_scores_validation_apart_and_chooses_on_it_only(tmp_path: Path) -> None:
    cfg = CVConfig(eval_stride=4, val_fraction=0.3, val_blocks=1)
    recipes = [
        BaselineRecipe("constant-velocity"),
        BaselineRecipe("impedance"),
        RidgeRecipe(config=RidgeConfig(history=12, every=3), alphas=(1e-2, 10.0), stride=4),
    ]
    results = [
        run_fold(f, recipes, cfg, LAY) for f in make_folds(_trials(), ("new-shape", "new-person"))
    ]
    for r in results:
        assert set(r.rows) == {"constant-velocity", "impedance", "ridge"}
        for s in r.rows.values():
            assert set(s.e_rms_mm) == {5, 10, 20, 50} and all(v >= 0 for v in s.e_rms_mm.values())
            assert s.val_e_rms_mm != s.e_rms_mm  # validation blocks are not the test trials
    summary = summarize(results)
    assert set(summary) == {"new-shape", "new-person"}
    imp = summary["new-shape"]["rows"]["impedance"]
    assert imp["vs_impedance"] == {h: 0.0 for h in (5, 10, 20, 50)}
    row, scores = choose_on_validation(results, ["constant-velocity", "ridge"])
    assert row == min(scores, key=lambda n: scores[n])
    # Changing only the test scores never changes the choice.
    for r in results:
        for s in r.rows.values():
            s.e_rms_mm.update({h: 1e9 for h in s.e_rms_mm})
    assert choose_on_validation(results, ["constant-velocity", "ridge"])[0] == row
    record = json.loads(
        json.dumps(
            {
                "command": "test",
                "date": "today",
                "wall_min": 0.1,
                "folds": [fold_record(r) for r in results],
                "summary": summary,
                "chosen": {"row": row, "scores": scores},
            }
        )
    )
    page = render_unseen(record)
    assert "## New path shape" in page and "## New person" in page and f"`{row}`" in page
    assert page.index("New path shape") < page.index("New person")


def test_real_recordings_make_the_documented_folds(real_data_dir: Path) -> None:
    from phri_intent.data.io import load_episodes

    real = load_episodes(real_data_dir)
    folds = make_folds(real)
    shape = [f for f in folds if f.kind == "new-shape"]
    assert [sorted(e.meta.episode_id for e in f.test) for f in shape] == [
        ["davide/trial_1", "davide/trial_2"],
        ["davide/trial_3", "davide/trial_4", "davide/trial_5"],
    ]
    assert len([f for f in folds if f.kind == "new-person"]) == 2
    results = run_protocol(
        real, [BaselineRecipe("impedance")], CVConfig(eval_stride=8), kinds=("new-shape",)
    )
    # The rollout at H50 on davide's held-out shapes (the protocol's reference row).
    assert 1.0 < results[0].rows["impedance"].e_rms_mm[50] < 3.0
