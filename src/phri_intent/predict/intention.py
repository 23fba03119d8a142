"""The person's intention from the force they apply: eq. 12 inverted, forecast ahead.

Paper II-B models the arm on the handle as a spring and damper towards the place the
person wants to be, ``-C_h xd - K_h (x_ref_h - x) = u_h`` (eq. 12, with the force the arm
feels; the F/T sensor reads the opposite sign). Solved for the intention, with the force
the sensor measures,

    x_ref_h = x + (u_h + C_h xd) / K_h,

so the measured force tells where the person is pulling to *now*, without any learned
parameter. The muscles build that force up with a lag (a first-order activation of time
constant tau_a, 30-60 ms in the operator profiles), so the sensor reads the spring of a
moment ago; the estimate leads the force by tau_a, ``u_h + tau_a du_h/dt`` in place of
``u_h``, with ``du_h/dt`` a backward difference over ``diff_samples`` samples:

    x_ref_h = x + (u_h + tau_a du_h/dt + C_h xd) / K_h.

The lead is what makes the estimate good enough to trust at alpha = 0.99 in the closed
loop (docs/intention.md); ``lag_s = 0`` gives the plain inverse.

This is the intention's physical baseline (:class:`IntentionBaseline`), as the impedance
rollout is the measured path's: the learned intention model (``target = "intention"``,
``base = "intention"`` in :class:`~phri_intent.predict.config.ModelConfig`) is a residual
over it.

Over the horizon the estimate is carried forward by ``advance``:

- ``hold``: ``x_hat_T`` at every step;
- ``velocity``: ``x_hat_T + xd_T t_j`` (the tip's current velocity);
- ``nominal``: ``x_hat_T + v_r t_j``, ``v_r = (x_ref_r[T] - x_ref_r[T-1]) / dt`` the
  plan's current velocity (from the window alone, so the window model's base and this
  baseline are one function).

``K_h`` differs from person to person. Where the intention is known (simulated people)
:func:`fit_stiffness` estimates it by least squares; otherwise
:data:`DEFAULT_STIFFNESS` (the median of the built-in operator profiles) stands in.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout
from phri_intent.predict.base import check_windows

#: How the current intention estimate is carried over the horizon.
ADVANCES: tuple[str, ...] = ("hold", "velocity", "nominal")

#: K_h (N/m) where it cannot be fitted: the median of the six built-in operator profiles
#: (``operator/profiles/*.toml``: 450, 600, 700, 800, 900, 1400 N/m).
DEFAULT_STIFFNESS = 750.0

#: C_h (N s/m) of the estimate by default: 0. Where the person wants to move with the tip,
#: eq. 12's ``C_h xd`` term (which takes the intended velocity to be zero) adds the
#: damping force of a motion the person wants; the fitted value is kept small by the data.
DEFAULT_DAMPING = 0.0

#: The advance measured best on simulated test trials (docs/intention.md).
DEFAULT_ADVANCE = "velocity"

#: tau_a (s) of the estimate by default: the median activation time constant of the six
#: built-in operator profiles (30, 40, 40, 50, 50, 60 ms), not tuned on any trial.
DEFAULT_LAG_S = 0.045

#: Samples L of the force's backward difference ``(u_T - u_{T-L}) / (L dt)``.
DEFAULT_DIFF_SAMPLES = 3

#: Smallest |u_h| (N) of a sample :func:`fit_stiffness` uses (below it the hand may not
#: yet hold the handle: the force is the sensor's noise alone).
_CONTACT_N = 0.3


@dataclass(frozen=True)
class IntentionParams:
    """The constants of the inverted eq. 12.

    Attributes:
        stiffness: K_h (N/m), > 0.
        damping: C_h (N s/m), >= 0.
        advance: One of :data:`ADVANCES`.
        lag_s: tau_a (s), >= 0: the muscles' lag the estimate undoes (0: none).
        diff_samples: Samples L of the force's backward difference, >= 1 (the window must
            hold more than L samples).
    """

    stiffness: float = DEFAULT_STIFFNESS
    damping: float = DEFAULT_DAMPING
    advance: str = DEFAULT_ADVANCE
    lag_s: float = DEFAULT_LAG_S
    diff_samples: int = DEFAULT_DIFF_SAMPLES

    def __post_init__(self) -> None:
        k, c = self.stiffness, self.damping
        tau = self.lag_s
        for name, v, low_ok in (
            ("stiffness", k, False),
            ("damping", c, True),
            ("lag_s", tau, True),
        ):
            if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
                raise ValueError(f"intention.{name} must be a finite number, got {v!r}")
            if v < 0 or (v == 0 and not low_ok):
                rule = ">= 0" if low_ok else "> 0"
                raise ValueError(f"intention.{name} must be {rule}, got {v!r}")
        object.__setattr__(self, "stiffness", float(k))
        object.__setattr__(self, "damping", float(c))
        object.__setattr__(self, "lag_s", float(tau))
        n = self.diff_samples
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"intention.diff_samples must be an integer >= 1, got {n!r}")
        if self.advance not in ADVANCES:
            raise ValueError(
                f"intention.advance must be one of {list(ADVANCES)}, got {self.advance!r}"
            )


def advance_steps(layout: FeatureLayout) -> np.ndarray:
    """(1, N, 1) times t_j = j dt (s), j = 1..N, of the horizon."""
    return (np.arange(1, layout.horizon + 1, dtype=np.float64) * layout.dt)[None, :, None]


def intention_forecast(
    features: Any, layout: FeatureLayout, params: IntentionParams, steps: Any
) -> Any:
    """The inverted eq. 12 carried over the horizon, for numpy arrays or torch tensors.

    Only indexing and arithmetic, so the window model's base (torch) and
    :class:`IntentionBaseline` (numpy) are one formula.

    Args:
        features: (B, k, 4*dof) windows, columns ``[x, xd, u_h, x_ref_r]`` (SI).
        layout: Feature layout.
        params: K_h, C_h and the advance.
        steps: (1, N, 1) :func:`advance_steps`, of the array type of ``features``.

    Returns:
        (B, N, dof) the forecast intention (m).
    """
    lag = params.diff_samples
    if features.shape[1] <= lag:
        raise ValueError(
            f"the intention estimate needs windows of more than diff_samples = {lag} samples, "
            f"got {features.shape[1]}"
        )
    x = features[:, -1:, layout.group("x")]  # (B, 1, d)
    xd = features[:, -1:, layout.group("xd")]
    u_all = features[:, :, layout.group("u_h")]
    u = u_all[:, -1:]
    du = (u - u_all[:, -1 - lag : -lag]) / (lag * layout.dt)  # (B, 1, d) N/s
    drive = u + params.lag_s * du + params.damping * xd  # the spring's force now
    now = x + drive / params.stiffness  # eq. 12 solved for x_ref_h
    if params.advance == "hold":
        v = xd * 0.0
    elif params.advance == "velocity":
        v = xd
    else:
        ref = features[:, :, layout.group("x_ref_r")]
        v = (ref[:, -1:] - ref[:, -2:-1]) / layout.dt
    return now + v * steps  # (B, N, d)


class IntentionBaseline:
    """The intention's physical baseline (a :class:`~phri_intent.predict.base.Predictor`).

    ``x_T + (u_h_T + C_h xd_T) / K_h``, carried over the horizon by ``params.advance``
    (see the module docstring). No learned parameter beyond K_h (and C_h).

    Attributes:
        name: ``intention`` unless given.
        layout: Feature layout.
        params: K_h, C_h and the advance.
    """

    def __init__(
        self,
        layout: FeatureLayout,
        params: IntentionParams | None = None,
        *,
        name: str = "intention",
    ) -> None:
        self.name = name
        self.layout = layout
        self.params = params or IntentionParams()
        self._steps = advance_steps(layout)

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        """(B, k, 4*dof) windows -> (B, N, dof) forecast intention (m), float64."""
        del ref_future  # the advance reads the plan from the window (as the model's base)
        f = np.asarray(check_windows(self.name, self.layout, features), dtype=np.float64)
        return np.asarray(intention_forecast(f, self.layout, self.params, self._steps))


@dataclass(frozen=True)
class StiffnessFit:
    """Least squares of eq. 12 on samples whose intention is known.

    Attributes:
        stiffness: K_h (N/m).
        damping: C_h (N s/m), clipped at 0 (0 when not fitted).
        n_samples: Samples (times axes) fitted.
        residual_rms_n: RMS of the force the fit leaves unexplained (N).
    """

    stiffness: float
    damping: float
    n_samples: int
    residual_rms_n: float


def fit_stiffness(
    episodes: Sequence[Episode], *, damping: bool = False, where: str = "fit_stiffness"
) -> StiffnessFit:
    """K_h (and C_h) of eq. 12 by least squares on samples whose intention is known.

    ``u_h = K_h (x_ref_h - x)`` (with ``damping``: ``u_h = K_h (x_ref_h - x) - C_h xd``),
    pooled over every axis and every sample in contact (|u_h| above 0.3 N). Without the
    damping term by default: the person wants to move, so eq. 12's ``C_h xd`` (intended
    velocity zero) leaves out a force ``C_h xd_ref_h`` that follows xd, and the two-term fit
    biases K_h low (firm, K_h = 1400 N/m: 995 N/m with the term, 1310 without;
    docs/intention.md). The lag tau_a is not fitted: the force rate it multiplies also
    carries the person's damping (``C_h d/dt (x_ref_h - x)``), so a fit returns
    ``tau_a - C_h / K_h`` (negative for every built-in profile), not the lead that helps the
    controller.

    Args:
        episodes: Episodes with a finite ``x_ref_h`` (simulated people).
        damping: Also fit C_h.
        where: How errors name the caller.

    Raises:
        ValueError: No episode, an episode without the intention (named, with its file),
            or a fit that is not a positive stiffness.
    """
    if not episodes:
        raise ValueError(f"{where}: no episodes to fit K_h on")
    rows, ys = [], []
    for ep in episodes:
        if not ep.has_intention:
            raise ValueError(
                f"{where}: episode {ep.meta.episode_id!r}"
                + (f" ({ep.meta.path})" if ep.meta.path else "")
                + " holds no intention x_ref_h (NaN: a real recording), so K_h cannot be "
                f"fitted on it; use the default K_h = {DEFAULT_STIFFNESS:g} N/m"
            )
        contact = np.linalg.norm(ep.u_h, axis=1) > _CONTACT_N
        e = (ep.x_ref_h - ep.x)[contact].ravel()
        cols = [e, -ep.xd[contact].ravel()] if damping else [e]
        rows.append(np.stack(cols, axis=1))
        ys.append(ep.u_h[contact].ravel())
    a = np.concatenate(rows)
    y = np.concatenate(ys)
    if a.shape[0] < 2:
        raise ValueError(f"{where}: fewer than two samples in contact to fit K_h on")
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    k = float(coef[0])
    c = max(float(coef[1]), 0.0) if damping else 0.0
    if not (np.isfinite(k) and k > 0):
        raise ValueError(f"{where}: the least-squares K_h is {k!r} N/m, not a positive stiffness")
    resid = y - a @ np.array([k, c][: a.shape[1]])
    return StiffnessFit(
        stiffness=k,
        damping=c,
        n_samples=int(a.shape[0]),
        residual_rms_n=float(np.sqrt(np.mean(resid**2))),
    )


def fit_people(episodes: Sequence[Episode], *, where: str = "fit_people") -> float:
    """K_h for a model of several people: the median of each subject's own fit (N/m).

    One pooled fit over people of different stiffness lands below most of them (six
    built-in subjects pooled: 554 N/m, where 750 N/m forecasts them best); the median of
    the per-subject fits (:func:`fit_stiffness`, subjects from ``meta.subject``) does not.
    One subject: their own fit.
    """
    by: dict[str, list[Episode]] = {}
    for ep in episodes:
        by.setdefault(ep.meta.subject or "", []).append(ep)
    fits = [fit_stiffness(eps, where=where).stiffness for eps in by.values()]
    return float(np.median(fits))
