"""Time-scaling profiles of the references: minimum jerk and the smoothed trapezoid."""

from __future__ import annotations

import numpy as np


def minimum_jerk(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk phase s = 10 tau^3 - 15 tau^4 + 6 tau^5 and its derivatives in tau.

    Args:
        tau: Normalised time, any shape; clipped to [0, 1].

    Returns:
        (s, ds/dtau, d2s/dtau2), each the shape of ``tau``.
    """
    u = np.clip(tau, 0.0, 1.0)
    s = u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
    sd = 30.0 * u**2 * (1.0 - u) ** 2
    sdd = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    return s, sd, sdd


def smooth_trapezoid(tau: np.ndarray, ramp: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phase with a smoothed trapezoidal speed profile, and its derivatives in tau.

    The speed rises as the minimum-jerk polynomial over the first ``ramp`` of the time,
    cruises, and falls symmetrically over the last ``ramp``; acceleration and jerk are
    continuous. ``ramp = 0.5`` has no cruise (peak / mean speed 2, close to minimum jerk's
    1.875); davide's references have peak / mean ~ 1.5-1.6, ``ramp`` ~ 0.35-0.4.

    Args:
        tau: Normalised time, any shape; clipped to [0, 1].
        ramp: Fraction of the time spent speeding up (and again slowing down), in (0, 0.5].

    Returns:
        (s, ds/dtau, d2s/dtau2), each the shape of ``tau``; s goes from 0 to 1.
    """
    if not 0.0 < ramp <= 0.5:
        raise ValueError(f"ramp must be in (0, 0.5], got {ramp!r}")
    u = np.clip(tau, 0.0, 1.0)
    v_max = 1.0 / (1.0 - ramp)
    a = np.clip(u / ramp, 0.0, 1.0)  # progress through the first ramp
    b = np.clip((1.0 - u) / ramp, 0.0, 1.0)  # and through the last, backwards

    def integral(w: np.ndarray) -> np.ndarray:  # int_0^w of 10 x^3 - 15 x^4 + 6 x^5
        return w**4 * (2.5 - 3.0 * w + w**2)

    s_up, sd_up, sdd_up = minimum_jerk(a)
    s_dn, sd_dn, sdd_dn = minimum_jerk(b)
    cruise = np.clip(u, ramp, 1.0 - ramp) - ramp
    s = v_max * (ramp * integral(a) + cruise + ramp * (0.5 - integral(b)))
    sd = v_max * np.minimum(s_up, s_dn)
    sdd = v_max * np.where(u < 0.5, sd_up, -sd_dn) / ramp
    return s, sd, sdd
