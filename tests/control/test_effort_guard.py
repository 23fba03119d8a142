"""The effort guard: finite, bounded, rate-bounded; bit for bit where it does not bite."""

from __future__ import annotations

import numpy as np
import pytest

from phri_intent.control import CONTROLLERS, make_controller
from phri_intent.control.guard import (
    DEFAULT_GUARD,
    EffortGuard,
    EffortGuardConfig,
    guard_defaults,
)

F, S = DEFAULT_GUARD.max_force_n, DEFAULT_GUARD.max_force_step_n


@pytest.mark.parametrize(
    "kw", [{"max_force_n": 0.0}, {"max_force_n": float("inf")}, {"max_force_step_n": -1.0}]
)
def test_bad_bounds_are_refused(kw: dict[str, float]) -> None:
    with pytest.raises(ValueError, match=next(iter(kw))):
        EffortGuardConfig(**kw)  # type: ignore[arg-type]


def test_untouched_efforts_are_returned_bit_for_bit() -> None:
    g = EffortGuard()
    rng = np.random.default_rng(0)
    u = rng.normal(scale=3.0, size=(4, 2))
    for _ in range(5):
        out = g.apply(u)
        assert out.tobytes() == u.tobytes()
        u = u + rng.normal(scale=0.5, size=u.shape)
    assert (g.steps, g.limited, g.replaced) == (20, 0, 0)


def test_magnitude_is_saturated_keeping_the_direction() -> None:
    g = EffortGuard()
    u = np.array([[300.0, -150.0], [1e300, 1e300], [10.0, 0.0]])
    out = g.apply(u)
    np.testing.assert_allclose(out[0], [F, -F / 2])
    np.testing.assert_allclose(out[1], [F, F])
    assert out[2].tolist() == [10.0, 0.0]
    assert g.limited == 2 and g.last_limited.tolist() == [True, True, False]


def test_non_finite_is_replaced_by_zero_and_counted() -> None:
    g = EffortGuard()
    out = g.apply(np.array([[np.nan, 1.0], [np.inf, -np.inf], [1.0, 2.0]]))
    assert out[:2].tolist() == [[0.0, 0.0], [0.0, 0.0]] and out[2].tolist() == [1.0, 2.0]
    assert g.replaced == 2 and g.last_replaced.tolist() == [True, True, False]


def test_rate_bound_and_ramp_to_the_safe_effort() -> None:
    g = EffortGuard()
    g.start_at_rest(1, 2)
    out = g.apply(np.array([[40.0, 20.0]]))  # from rest: S on the larger axis, same direction
    np.testing.assert_allclose(out, [[S, S / 2]])
    prev = out
    for _ in range(20):
        out = g.apply(np.array([[40.0, 20.0]]))
        assert np.abs(out - prev).max() <= S * (1 + 1e-12)
        prev = out
    np.testing.assert_allclose(out, [[40.0, 20.0]])
    steps = 0
    while np.any(out != 0.0):  # a rejected input: zero, reached at the rate bound
        nxt = g.safe(1, 2)
        assert np.abs(nxt - out).max() <= S * (1 + 1e-12)
        out, steps = nxt, steps + 1
    assert steps == int(np.ceil(40.0 / S)) and g.replaced == steps


def test_reset_and_a_new_batch_forget_the_previous_effort() -> None:
    g = EffortGuard(EffortGuardConfig(max_force_n=50.0, max_force_step_n=1.0))
    g.apply(np.zeros((2, 2)))
    assert g.apply(np.full((2, 2), 30.0)).max() == 1.0  # rate-bounded
    assert g.apply(np.full((3, 2), 30.0)).max() == 30.0  # another batch: magnitude only
    g.reset()
    assert g.previous is None and (g.steps, g.limited, g.replaced) == (0, 0, 0)
    assert g.apply(np.full((3, 2), 80.0)).max() == 50.0


@pytest.mark.parametrize("dof", [2, 6])
@pytest.mark.parametrize("name", CONTROLLERS)
def test_every_controller_effort_passes_the_guard(name: str, dof: int) -> None:
    c = make_controller(name, dof=dof)
    b = 3
    z = np.zeros((b, 2 * dof))
    ref = np.zeros((b, dof))
    far = np.full((b, dof), 1e39)  # a human reference far away: an absurd law output
    nan = np.full((b, dof), np.nan)
    n = c.reference_horizon
    outs = []
    for x_h in (ref, far, nan, far, ref):
        if n:
            traj = np.broadcast_to(x_h[:, None], (b, n, dof))
            zero = np.zeros((b, n, dof))
            u = c.effort_trajectory(z, zero, zero, traj, zero)
        else:
            u = c.effort(z, ref, ref, x_h, ref)
        assert u.shape == (b, dof) and np.all(np.isfinite(u)) and np.abs(u).max() <= F
        outs.append(u)
    steps = np.abs(np.diff(np.stack(outs), axis=0)).max()
    assert steps <= S * (1 + 1e-12)
    assert c.guard.steps == 5 * b
    c.reset()
    assert (c.guard.steps, c.guard.limited, c.guard.replaced) == (0, 0, 0)


def test_a_controller_inside_a_controller_is_guarded_once() -> None:
    # The MPC serves a NaN forecast with its CGT fallback: only the MPC's guard counts it.
    c = make_controller("mpc")
    n = c.reference_horizon
    z = np.zeros((1, 4))
    zero = np.zeros((1, n, 2))
    bad = np.full((1, n, 2), np.nan)
    u = c.effort_trajectory(z, zero, zero, bad, zero)
    assert np.all(np.isfinite(u)) and c.guard.steps == 1
    assert c.fallback.guard.steps == 0  # type: ignore[attr-defined]


def test_guard_defaults_apply_to_controllers_first_used_in_the_block() -> None:
    tight = EffortGuardConfig(max_force_n=1.0, max_force_step_n=0.5)
    z = np.zeros((1, 4))
    far = np.full((1, 2), 0.5)  # a human reference 0.5 m away: about 20 N of CGT effort
    with guard_defaults(tight):
        inside = make_controller("cgt")
        u = inside.effort(z, np.zeros((1, 2)), np.zeros((1, 2)), far)
    assert inside.guard.config is tight and np.abs(u).max() == 1.0
    outside = make_controller("cgt")
    assert outside.guard.config is DEFAULT_GUARD
    assert np.abs(outside.effort(z, np.zeros((1, 2)), np.zeros((1, 2)), far)).max() > 1.0


@pytest.mark.parametrize("controller", ["cgt", "mpc"])
def test_the_default_guard_never_bites_in_a_seeded_simulation(controller: str) -> None:
    from phri_intent.experiment.protocols.guard_headroom import LOOSE
    from phri_intent.metrics import f_rms
    from phri_intent.predict.baselines import make_baseline
    from phri_intent.sim import SimConfig, simulate

    cfg = SimConfig("curved", "hasty", controller, episodes=2, seed=9, obj="panel")
    cv = make_baseline("constant-velocity", cfg.layout)
    guarded = simulate(cfg, cv)
    with guard_defaults(LOOSE):
        free = simulate(cfg, cv)
    for a, b in zip(guarded, free, strict=True):
        assert a.u_r.tobytes() == b.u_r.tobytes() and a.x.tobytes() == b.x.tobytes()
        assert f_rms(a.u_h, a.t) == f_rms(b.u_h, b.t)
        assert np.abs(b.u_r).max() < F / 2 and np.abs(np.diff(b.u_r, axis=0)).max() < S / 2
