"""Alignment of a topic onto the pose times: interpolation, held ends, gap counting."""

from __future__ import annotations

import numpy as np
import pytest

from phri_intent.data.alignment import align_onto


def test_align_onto_hand_made_case() -> None:
    t_pose = np.array([0.0, 0.01, 0.02, 0.03])
    t_src = np.array([0.005, 0.015, 0.035])
    values = np.array([[1.0], [3.0], [7.0]])
    out, rep = align_onto(t_pose, t_src, values, nominal_dt=0.01, field_name="u_h")
    # t=0 is before the topic's range -> its first value; 0.01 halfway 1..3; 0.02 and 0.03
    # a quarter and three quarters of the way 3..7.
    np.testing.assert_allclose(out[:, 0], [1.0, 2.0, 4.0, 6.0])
    assert rep.n_outside == 1
    assert rep.n_samples == 3
    assert rep.max_dt_s == pytest.approx(0.02)
    assert rep.n_gaps == 0  # 0.02 s is not above 2.5 * 0.01 s
    assert rep.max_offset_s == pytest.approx(0.005)
    _, rep2 = align_onto(t_pose, t_src, values, nominal_dt=0.005)
    assert rep2.n_gaps == 1  # of the gaps 0.01 and 0.02 s, only 0.02 s exceeds 2.5 * 0.005 s
