"""Transfer learning and the controller comparison on the tiny preset, with small models."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.paper.config import experiment_preset
from phri_intent.experiment.paper.iterate import score
from phri_intent.experiment.paper.transfer_cases import (
    compare_controllers,
    record_transfer_data,
    transfer,
)
from phri_intent.metrics import f_rms
from phri_intent.predict.baselines import ConstantVelocity
from phri_intent.predict.config import ModelConfig
from phri_intent.predict.normalizer import Normalizer
from phri_intent.predict.window import LSTMPredictor

TINY = experiment_preset(Path(__file__).with_name("tiny.toml"))
LAYOUT = FeatureLayout()


def test_the_controllers_run_the_same_trials_and_are_tested_in_pairs() -> None:
    cmp = compare_controllers(ConstantVelocity(LAYOUT), TINY, subject="base", seed=5)
    n = TINY.controller_trials_per_trajectory * len(TINY.trajectories)
    assert set(cmp.episodes) == {"mg", "imp", "cgt_tl"}
    assert all(len(v) == n for v in cmp.episodes.values())
    for mg, imp, cgt in zip(*cmp.episodes.values(), strict=True):
        m = min(len(mg), len(imp), len(cgt))
        np.testing.assert_array_equal(mg.x_ref_r[:m], cgt.x_ref_r[:m])  # same task
        np.testing.assert_array_equal(imp.x_ref_h[:m], cgt.x_ref_h[:m])  # same person
    for k, eps in cmp.episodes.items():
        assert cmp.f_rms_n[k] == pytest.approx([f_rms(e.u_h, e.t) for e in eps])
    pairs = {"cgt_tl_vs_mg", "cgt_tl_vs_imp", "mg_vs_imp"}
    assert set(cmp.p_values) == set(cmp.p_values_paired) == pairs
    assert all(0.0 <= p <= 1.0 for p in (*cmp.p_values.values(), *cmp.p_values_paired.values()))
    assert cmp.f_rms_n["mg"] != cmp.f_rms_n["imp"]  # different controllers, different forces


def test_transfer_data_is_recorded_per_subject_and_m_tl_is_scored_on_m_ks_trials() -> None:
    torch.manual_seed(0)
    base = LSTMPredictor(
        ModelConfig(hidden=8, layers=1, fc=(8,)), LAYOUT, Normalizer.identity(2), name="M_K"
    )
    before = [p.detach().clone() for p in base.module.parameters()]
    data = record_transfer_data(
        base, TINY, subjects=["gentle", "hasty"], trajectories=["eval"], obj=None, seed=2
    )
    assert set(data) == {"gentle", "hasty"}
    for subject, d in data.items():
        assert (len(d.train), len(d.val), len(d.test)) == (1, 1, 1)
        assert {e.meta.subject for e in d.all()} == {subject}
    gentle = data["gentle"]
    rec = transfer(base, gentle, TINY, case="case_II", label="gentle")
    assert rec.test is gentle.test and rec.case == "case_II" and rec.label == "gentle"
    assert rec.before == score(base, gentle.test)  # M_K on the very trials M_TL is scored on
    assert rec.after == score(rec.predictor, gentle.test)
    assert rec.epochs == TINY.transfer_epochs and 0 <= rec.best_epoch <= rec.epochs
    assert rec.collect_robot_s == pytest.approx(sum(e.duration for e in gentle.train + gentle.val))
    for p, q in zip(base.module.parameters(), before, strict=True):
        assert torch.equal(p, q)  # fine-tuning leaves M_K as it was
