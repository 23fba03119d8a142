import numpy as np
import pytest

from phri_intent.data.layout import FeatureLayout
from phri_intent.experiment.protocols.controller_latency import (
    QP_SCENARIO,
    WARM,
    latency_row,
    qp_config,
    time_controller,
)
from phri_intent.experiment.protocols.latency import (
    add_speedups,
    memory_of,
    predictor_rows,
    roundtrip_record,
    sample_stream,
    time_online,
)
from phri_intent.predict.baselines import make_baseline


def test_latency_row_statistics_are_in_ms() -> None:
    lat = np.array([1.0, 2.0, 3.0, 4.0, 100.0]) * 1e-3  # s
    row = latency_row("m", "desc", lat)
    assert row["mode"] == "m" and row["model"] == "desc" and row["steps"] == 5
    assert row["p50_ms"] == pytest.approx(3.0)
    assert row["p99_ms"] == pytest.approx(np.percentile([1, 2, 3, 4, 100], 99))
    assert row["max_ms"] == pytest.approx(100.0)


def test_speedups_are_relative_to_the_first_row() -> None:
    rows = [{"p50_ms": 2.0}, {"p50_ms": 0.5}, {"p50_ms": 4.0}]
    add_speedups(rows)
    assert [r["speedup_vs_window_eager"] for r in rows] == [1.0, 4.0, 0.5]


def test_roundtrip_record() -> None:
    rec = roundtrip_record(np.arange(1.0, 102.0))
    assert rec == {"p50_ms": 51.0, "p99_ms": 100.0}


def test_sample_stream_is_seeded_and_shaped() -> None:
    layout = FeatureLayout()
    a = sample_stream(40, layout, seed=3)
    assert a.shape == (40, 4 * layout.dof)
    np.testing.assert_array_equal(a, sample_stream(40, layout, seed=3))
    assert not np.array_equal(a, sample_stream(40, layout, seed=4))
    # the reference column is the position plus 2 cm
    np.testing.assert_allclose(a[:, 3 * layout.dof :], a[:, : layout.dof] + 0.02)


def test_time_online_times_only_model_forecasts_after_the_warm_up() -> None:
    layout = FeatureLayout()
    lat = time_online(make_baseline("constant-velocity", layout), layout, 4)
    assert lat.shape == (4,)
    assert np.all(lat > 0) and np.all(lat < 1.0)


def test_time_controller_cgt_and_constrained_mpc() -> None:
    lat, cpu, extra = time_controller("cgt", 2, 3)
    assert lat.shape == cpu.shape == (3,) and extra == {}
    lat, cpu, extra = time_controller("mpc", 2, 3, constrained=True)
    assert lat.shape == (3,)
    assert set(extra) == {"active_share", "mean_osqp_iter", "fallbacks"}
    assert 0.0 <= extra["active_share"] <= 1.0 and extra["mean_osqp_iter"] >= 1


def test_qp_config_follows_the_scenario() -> None:
    cfg = qp_config(6)
    assert np.all(np.asarray(cfg.force_limit) == QP_SCENARIO["force_limit"])
    np.testing.assert_array_equal(cfg.workspace_hi, [QP_SCENARIO["workspace"]] * 6)
    assert WARM == 50


def test_memory_of_is_the_documented_size() -> None:
    memory = memory_of(FeatureLayout())
    assert len(memory) == 8000 and memory.k == 40


@pytest.mark.slow
def test_predictor_rows_without_onnx() -> None:
    import torch

    torch.manual_seed(0)
    small = FeatureLayout(dof=2, window=16, horizon=20, dt=0.008)  # paper-size nets, short window
    rows, streaming = predictor_rows(2, onnx=False, layout=small)
    assert [r["mode"] for r in rows] == ["window-eager", "streaming", "streaming+memory"]
    assert all(r["steps"] == 2 for r in rows)
    assert streaming.layout == small


def test_strict_qp_config_keeps_the_bounds_at_the_library_solver_settings() -> None:
    from phri_intent.control import MPCConfig

    relaxed, strict = qp_config(2), qp_config(2, strict=True)
    assert strict.force_limit == relaxed.force_limit
    assert strict.workspace_hi == relaxed.workspace_hi
    lib = MPCConfig()
    assert (strict.qp_eps, strict.state_every, strict.qp_polish) == (
        lib.qp_eps,
        lib.state_every,
        lib.qp_polish,
    )
    assert relaxed.qp_eps > strict.qp_eps and relaxed.state_every > strict.state_every
    lat, _, extra = time_controller("mpc", 2, 3, constrained=True, strict=True)
    assert lat.shape == (3,) and extra["mean_osqp_iter"] >= 1
