"""simulate_many's progress: summed over its vectorised loops, ending at done == total."""

from __future__ import annotations

from phri_intent.sim import SimConfig, simulate_many


def test_progress_sums_over_loops_and_ends_at_the_total() -> None:
    configs = [
        SimConfig(trajectory="linear", subject="base", controller="imp", episodes=1, seed=1),
        SimConfig(trajectory="linear", subject="base", controller="mg", episodes=1, seed=2),
    ]
    calls: list[tuple[int, int]] = []
    eps = simulate_many(configs, progress=lambda d, t: calls.append((d, t)))
    done = [d for d, _ in calls]
    assert done == sorted(done)  # one count across both loops, never back to zero
    assert calls[-1][0] == calls[-1][1] == sum(len(e) for e in eps)
    assert all(d <= t for d, t in calls)
