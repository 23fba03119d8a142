import numpy as np

from phri_intent.experiment.protocols.ros_latency import TOPICS, step_latencies


def test_step_latencies_leave_out_the_warm_up() -> None:
    offline = np.zeros((5, 2, 2))
    offline[3] = 0.001
    index = {(0, i): i for i in range(5)}
    sent = {(0, i): float(i) for i in range(5)}
    recv = {(0, i): (i + 0.002 * (i + 1), np.zeros((2, 2))) for i in range(5)}
    ms, diff = step_latencies(sent, recv, index, offline, window=3)
    np.testing.assert_allclose(ms, [6.0, 8.0, 10.0])  # steps 2, 3, 4
    assert diff == [0.0, 0.001, 0.0]


def test_topics_cover_the_four_input_channels() -> None:
    assert set(TOPICS) == {"x", "xd", "u_h", "x_ref_r"}
