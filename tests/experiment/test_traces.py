"""The horizon traces of Fig. 6-7: what is drawn, and their file read back by the report."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from phri_intent.data.layout import FeatureLayout
from phri_intent.data.windows import make_windows
from phri_intent.experiment.paper.traces import horizon_trace, save_trace
from phri_intent.predict.baselines import ConstantVelocity
from phri_intent.report.render import load_trace


def test_a_trace_holds_the_path_and_one_forecast_every_few_steps(make_episode) -> None:
    layout = FeatureLayout(window=20, horizon=10)
    ep = make_episode(200, seed=3)
    cv = ConstantVelocity(layout)
    tr = horizon_trace(cv, ep, every=7)
    np.testing.assert_array_equal(tr["x"], ep.x)
    np.testing.assert_array_equal(tr["x_ref_r"], ep.x_ref_r)
    # window ends every 7 samples, from the first full window to the last with a future
    np.testing.assert_array_equal(tr["steps"], np.arange(19, 200 - 10, 7))
    assert tr["pred"].shape == (len(tr["steps"]), 10, 2)
    # each forecast is the predictor's on the window that ends at its step
    w = make_windows([ep], layout, stride=1)
    i = int(np.flatnonzero(w.step == tr["steps"][3])[0])
    np.testing.assert_allclose(tr["pred"][3], cv.predict(w.features[i : i + 1])[0])
    # constant velocity starts at the executed position of its step
    np.testing.assert_allclose(
        tr["pred"][:, 0], ep.x[tr["steps"]] + ep.xd[tr["steps"]] * layout.dt, rtol=0, atol=1e-6
    )


def test_a_saved_trace_reads_back_in_the_report_and_leaves_no_temporary(
    make_episode, tmp_path: Path
) -> None:
    tr = horizon_trace(ConstantVelocity(FeatureLayout(window=20, horizon=10)), make_episode(150))
    path = tmp_path / "trace_M0.npz"
    save_trace(path, tr)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trace_M0.npz"]
    back = load_trace(path)
    assert back is not None and set(back) == set(tr)
    for k, v in tr.items():
        np.testing.assert_array_equal(back[k], v)
    assert load_trace(tmp_path / "trace_M1.npz") is None  # a run that saved none
