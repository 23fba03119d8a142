from phri_intent.experiment.protocols.sim_speed import measure


def test_measure_reports_simulated_time_per_wall_time() -> None:
    rec = measure(1, 2, "linear", "imp", 0)
    assert rec["episodes"] == 1 and rec["repeats"] == 2 and len(rec["wall_s"]) == 2
    assert rec["simulated_s"] > 0 and rec["batch_steps"] > 0
    assert rec["realtime_factor_median"] == rec["simulated_s"] / rec["wall_s_median"]
    assert rec["per_step_us_median"] == 1e6 * rec["wall_s_median"] / rec["batch_steps"]
