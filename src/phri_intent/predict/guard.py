"""The forecast guard: keeps a forecast and the controller from feeding each other (issue 26).

At a high assistance level the controller follows the forecast closely, and a forecast that
extrapolates the robot's own motion (the impedance rollout, whose acceleration term reads
the motion the controller just caused) closes a positive feedback loop: at MPC alpha 0.99
the rollout's trials run away into a 2-3 Hz oscillation of 10 cm and 150 N. A forecast
that ignores the person (the nominal reference, a held target) is no better there: the
robot then holds the person to it with nearly all its weight.

One design: a watchdog between the forecast and the controller
(:func:`phri_intent.sim.closed_loop` calls it every step; a runtime can call it the same
way). It scores, every step, the forecast's own recent error: the point the controller reads
(``check_index``, the 20th) of the forecast made ``check_index + 1`` steps ago against
where the tip now is, smoothed over ``error_tau_s``, and the same error of the constant-
velocity forecast beside it. A forecast whose smoothed error exceeds ``error_on_m`` and
``error_ratio`` times constant velocity's while the person pushes harder than ``force_on_n``
and pulls elsewhere, or whose error and constant velocity's both exceed ``runaway_m`` while
the person does no work on the robot (the loop runs away: the robot moves the person), is
replaced by the fallback (blended over ``ramp_s``, so the robot's force does not jump), and
is handed back only when its error has stayed below ``error_off_m`` (or below the constant
velocity's) for ``hold_s``. A NaN forecast is a fallback too.

The fallback (``fallback``) is by default the intention's physical estimate, eq. 12
inverted, ``x + (u_h + tau_a du_h/dt) / K_h`` moved along the tip's velocity
(:mod:`phri_intent.predict.intention`, K_h 750 N/m): the robot then goes where the person
pulls, a loop that stays stable at every alpha measured, on the built-in subjects and on
people drawn aside (``docs/forecast-value.md``). Constant velocity (``fallback =
"constant-velocity"``, the first design) is not: at alpha 0.99 it gives a stiff, slow
person drawn aside 15 N where the estimate gives 2.9 N. For the intention estimate itself
the guard is the identity.

The guard is measured, not assumed: the forecast-value protocol runs every cell with and
without it (:mod:`phri_intent.experiment.paper.forecast_value`), and :attr:`ForecastGuard.stats`
counts its fallbacks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from phri_intent.data.layout import FeatureLayout
from phri_intent.predict.intention import IntentionParams, intention_forecast

#: What a replaced forecast is replaced by: the intention's physical estimate (eq. 12
#: inverted, :mod:`phri_intent.predict.intention`, with its defaults) or constant velocity.
FALLBACKS: tuple[str, ...] = ("intention", "constant-velocity")
#: The intention estimate the ``intention`` fallback uses (K_h 750 N/m, moved along xd).
INTENTION = IntentionParams()


@dataclass(frozen=True)
class GuardConfig:
    """When the guard replaces a forecast by constant velocity.

    Attributes:
        check_index: The forecast point scored (0-based; 19, the paper's 20th, is the one the
            CGT reads).
        error_tau_s: Time constant of the smoothing of the error (s), > 0.
        error_on_m: Smoothed error above which the forecast is replaced (m), > 0 ...
        error_ratio: ... when it is also this many times constant velocity's (>= 1), and
        force_on_n: ... the person's force, smoothed, exceeds this (N, >= 0): they strain
            against the robot. (A forecast of the intention is far from where the tip goes
            at a low alpha, and rightly so; the person's force then stays low.)
        force_tau_s: Time constant of the smoothing of the force (s), > 0.
        runaway_m: Smoothed error above which a forecast is replaced when constant
            velocity's is above it too (m), > 0: the tip's own motion has stopped being
            smooth, the signature of a loop that runs away (it drags every forecast's error
            up, so the ratio test alone misses it) ...
        runaway_ratio: ... the forecast's error is at least this share of constant
            velocity's (> 0: a forecast clearly better than its fallback is not replaced
            by it) ...
        runaway_power_w: ... and the person's power into the robot, u_h . xd smoothed, is
            below this (W): a person who leads does positive work; in a loop that runs
            away the robot moves the person, whose arm only absorbs (the rollout's
            runaways start at -0.05 to 0.35 W, a hasty person's lead is 0.8-1.3 W).
        power_tau_s: Time constant of the smoothing of the power (s), > 0.
        error_off_m: Smoothed error below which a replaced forecast may come back (m),
            in (0, error_on_m].
        hold_s: How long the error must stay low before it comes back (s), >= 0; doubled at
            each further trip of the same episode (a loop that ran away once is trusted
            back more slowly).
        ramp_s: Time over which the controller's reference moves between the forecast and
            the fallback (s), > 0.
        fallback: What replaces a forecast: ``intention`` (the inverted eq. 12, the
            default) or ``constant-velocity`` (:data:`FALLBACKS`).
        agree_cos: The forecast agrees with the person (and the error test above does not
            replace it) where its point lies within this cosine of the direction they pull
            in, in (-1, 1) ...
        agree_stiffness: ... and at least ``|u_h| / agree_stiffness`` ahead of the tip along
            it (N/m, > 0): as far as the stiffest plausible arm of eq. 12 would put the
            intention (the built-in subjects' K_h are 500-1400 N/m). The authors' held
            target x + K F, K = 1e-4 m/N, is 1.7 times closer and does not agree. Neither
            the error test nor the runaway test replaces a forecast that agrees.
    """

    check_index: int = 19
    error_tau_s: float = 0.05
    error_on_m: float = 0.01
    error_ratio: float = 3.0
    runaway_m: float = 0.008
    force_on_n: float = 9.0
    force_tau_s: float = 0.2
    error_off_m: float = 0.005
    hold_s: float = 1.0
    ramp_s: float = 0.1
    fallback: str = "intention"
    agree_cos: float = 0.25
    agree_stiffness: float = 6000.0
    runaway_power_w: float = 0.5
    runaway_ratio: float = 0.75
    power_tau_s: float = 0.3

    def __post_init__(self) -> None:
        if isinstance(self.check_index, bool) or not isinstance(self.check_index, int):
            raise ValueError(
                f"GuardConfig.check_index must be an integer, got {self.check_index!r}"
            )
        if self.check_index < 0:
            raise ValueError(f"GuardConfig.check_index must be >= 0, got {self.check_index}")
        for name, lo, strict in (
            ("error_tau_s", 0.0, True),
            ("error_on_m", 0.0, True),
            ("error_ratio", 1.0, False),
            ("runaway_m", 0.0, True),
            ("force_on_n", 0.0, False),
            ("force_tau_s", 0.0, True),
            ("error_off_m", 0.0, True),
            ("hold_s", 0.0, False),
            ("ramp_s", 0.0, True),
            ("agree_stiffness", 0.0, True),
            ("power_tau_s", 0.0, True),
            ("runaway_ratio", 0.0, True),
        ):
            v = getattr(self, name)
            ok = isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v)
            if not ok or v < lo or (strict and v == lo):
                rel = ">" if strict else ">="
                raise ValueError(
                    f"GuardConfig.{name} must be a finite number {rel} {lo}, got {v!r}"
                )
            object.__setattr__(self, name, float(v))
        p = self.runaway_power_w
        if isinstance(p, bool) or not isinstance(p, int | float) or not np.isfinite(p):
            raise ValueError(f"GuardConfig.runaway_power_w must be a finite number, got {p!r}")
        object.__setattr__(self, "runaway_power_w", float(p))
        if self.fallback not in FALLBACKS:
            raise ValueError(
                f"GuardConfig.fallback must be one of {list(FALLBACKS)}, got {self.fallback!r}"
            )
        c = self.agree_cos
        if isinstance(c, bool) or not isinstance(c, int | float) or not -1.0 < c < 1.0:
            raise ValueError(f"GuardConfig.agree_cos must be a number in (-1, 1), got {c!r}")
        object.__setattr__(self, "agree_cos", float(c))
        if self.error_off_m > self.error_on_m:
            raise ValueError(
                f"GuardConfig.error_off_m ({self.error_off_m} m) must not exceed error_on_m "
                f"({self.error_on_m} m): the forecast would come back while still tripping"
            )


class ForecastGuard:
    """The watchdog of the module docstring, stepped once per control period for B episodes.

    Args:
        config: Its thresholds.
        layout: The loop's layout (horizon N, dof, dt); ``config.check_index`` must be < N.

    Attributes:
        stats: Counters since :meth:`reset`: ``steps`` (episode-steps seen), ``fallback_steps``
            (episode-steps whose reference was, wholly or partly, the fallback), ``trips``
            (times a forecast was replaced), ``nan`` (episode-steps with a non-finite
            forecast), ``episodes_tripped`` (episodes replaced at least once) and
            ``max_error_m`` (the largest smoothed error scored).
    """

    def __init__(self, config: GuardConfig, layout: FeatureLayout) -> None:
        if config.check_index >= layout.horizon:
            raise ValueError(
                f"GuardConfig.check_index {config.check_index} is outside the forecast of "
                f"{layout.horizon} points"
            )
        self.config = config
        self.layout = layout
        self.name = "guard"
        self.reset(1)

    def reset(self, batch: int) -> None:
        """Start ``batch`` new episodes: forget the forecasts and zero the counters."""
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        d, lag = self.layout.dof, self.config.check_index + 1
        self._b = batch
        self._past = np.full((lag, batch, 2, d), np.nan)  # (lag, B, {raw, cv}, d) ring
        self._pos = 0
        self._err = np.zeros((batch, 2))  # smoothed error of (raw, cv), m
        self._force = np.zeros(batch)  # smoothed |u_h|, N
        self._power = np.zeros(batch)  # smoothed u_h . xd, the person's power, W
        self._tripped = np.zeros(batch, dtype=bool)
        self._calm_s = np.zeros(batch)  # how long the error has been low while tripped
        self._w = np.zeros(batch)  # weight of the fallback in the reference, 0..1
        self._ever = np.zeros(batch, dtype=bool)
        self._n_trips = np.zeros(batch)
        self._u_past = np.zeros((INTENTION.diff_samples + 1, batch, d))  # last u_h, oldest first
        self._u_seen = 0
        self.stats: dict[str, float] = {
            k: 0 for k in ("steps", "fallback_steps", "trips", "nan", "episodes_tripped")
        }
        self.stats["max_error_m"] = 0.0
        self.stats["max_cv_error_m"] = 0.0

    @property
    def weight(self) -> np.ndarray:
        """(B,) weight of the fallback in the last reference handed on (0: the forecast)."""
        return self._w.copy()

    def __call__(
        self, forecast: np.ndarray, x: np.ndarray, xd: np.ndarray, u_h: np.ndarray
    ) -> np.ndarray:
        """The reference to hand the controller this step.

        Args:
            forecast: (B, N, d) the forecast of T+1..T+N (m).
            x: (B, d) tip position now (m).
            xd: (B, d) tip velocity now (m/s).
            u_h: (B, d) the person's force the sensor measures now (N).

        Returns:
            (B, N, d) the forecast, or constant velocity blended in where it fell back.
        """
        cfg, lay = self.config, self.layout
        b, n, d = self._b, lay.horizon, lay.dof
        forecast = np.asarray(forecast, dtype=np.float64)
        for nm, a, shape in (
            ("forecast", forecast, (b, n, d)),
            ("x", x, (b, d)),
            ("xd", xd, (b, d)),
            ("u_h", u_h, (b, d)),
        ):
            if np.shape(a) != shape:
                raise ValueError(
                    f"guard: {nm} must have shape {shape} after reset({b}), got {np.shape(a)}"
                )
        dt = lay.dt
        t = np.arange(1, n + 1)[None, :, None] * dt  # (1, N, 1) s
        cv = x[:, None, :] + xd[:, None, :] * t  # (B, N, d) the smooth-motion reference
        self._u_past = np.roll(self._u_past, -1, axis=0)
        self._u_past[-1] = u_h
        self._u_seen += 1
        bad = ~np.all(np.isfinite(forecast), axis=(1, 2))
        # Score the forecasts made check_index + 1 steps ago at the point meant for now.
        old = self._past[self._pos]  # (B, 2, d)
        e = np.linalg.norm(old - x[:, None, :], axis=2)  # (B, 2) m
        have = np.isfinite(e)
        k_e = dt / (cfg.error_tau_s + dt)  # first-order smoothing gains per step
        k_f = dt / (cfg.force_tau_s + dt)
        self._err = np.where(have, self._err + k_e * (np.nan_to_num(e) - self._err), self._err)
        j = cfg.check_index
        self._past[self._pos, :, 0] = np.where(bad[:, None], np.nan, forecast[:, j])
        self._past[self._pos, :, 1] = cv[:, j]
        self._pos = (self._pos + 1) % (j + 1)
        e_raw, e_cv = self._err[:, 0], self._err[:, 1]
        self.stats["max_error_m"] = max(self.stats["max_error_m"], float(e_raw.max()))
        self.stats["max_cv_error_m"] = max(self.stats["max_cv_error_m"], float(e_cv.max()))
        self._force += k_f * (np.linalg.norm(u_h, axis=1) - self._force)
        k_p = dt / (cfg.power_tau_s + dt)
        self._power += k_p * (np.einsum("bd,bd->b", u_h, xd) - self._power)
        # The person pulls towards their intention (eq. 12: x_ref_h - x = u_h / K_h): a
        # forecast whose point lies where they pull, at least as far ahead as the stiffest
        # arm would put it, is one they agree with, however far the tip lags behind it.
        f_norm = np.linalg.norm(u_h, axis=1)

        def agrees(lead: np.ndarray) -> np.ndarray:
            along = np.einsum("bd,bd->b", lead, u_h) / np.maximum(f_norm, 1e-9)  # m
            return (along > cfg.agree_cos * np.linalg.norm(lead, axis=1)) & (
                along > f_norm / cfg.agree_stiffness
            )

        agree = agrees(np.nan_to_num(forecast[:, j] - x))
        # The intention moves on while the tip follows: ahead of constant velocity's point,
        # a forecast of a moving intention also lies where the person pulls.
        agree_moving = agree | agrees(np.nan_to_num(forecast[:, j] - cv[:, j]))
        worse = (
            (e_raw > cfg.error_on_m)
            & (e_raw > cfg.error_ratio * e_cv)
            & (self._force > cfg.force_on_n)
            & ~agree_moving
        )
        # A loop that runs away drags every forecast's error up: constant velocity's and
        # the forecast's own (a jerky person alone raises only constant velocity's).
        # The person who leads does positive work on the robot; in a loop that runs away the
        # robot moves the person, whose arm only absorbs: the test waits for that.
        runaway = (
            (e_cv > cfg.runaway_m)
            & (e_raw > cfg.runaway_m)
            & (e_raw > cfg.runaway_ratio * e_cv)
            & (self._power < cfg.runaway_power_w)
            & ~agree
        )
        trip = bad | worse | runaway
        calm = ~bad & ((e_raw < cfg.error_off_m) | (e_raw <= e_cv))
        self._calm_s = np.where(self._tripped & calm, self._calm_s + dt, 0.0)
        new = trip & ~self._tripped
        self._n_trips += new
        hold = cfg.hold_s * 2.0 ** np.maximum(self._n_trips - 1, 0)
        self._tripped = (self._tripped | trip) & ~(self._calm_s >= hold)
        self._calm_s = np.where(self._tripped, self._calm_s, 0.0)
        step = dt / cfg.ramp_s
        self._w = np.clip(self._w + np.where(self._tripped, step, -step), 0.0, 1.0)
        self._w[bad] = 1.0  # a NaN forecast is never blended in
        self._ever |= new
        self.stats["steps"] += b
        self.stats["fallback_steps"] += int(np.sum(self._w > 0))
        self.stats["trips"] += int(new.sum())
        self.stats["nan"] += int(bad.sum())
        self.stats["episodes_tripped"] = int(self._ever.sum())
        if not np.any(self._w > 0):
            return forecast.copy()  # nobody on the fallback: it need not be computed
        w = self._w[:, None, None]
        fallback = self._fallback(x, xd, cv, t)
        return np.where(w > 0, (1.0 - w) * np.nan_to_num(forecast) + w * fallback, forecast)

    def _fallback(self, x: np.ndarray, xd: np.ndarray, cv: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(B, N, d) the reference a replaced forecast gets.

        The intention estimate from the last forces (constant velocity until they span the
        estimate's backward difference), or constant velocity.
        """
        lay, lag = self.layout, INTENTION.diff_samples
        if self.config.fallback != "intention" or self._u_seen <= lag:
            return cv
        feats = np.zeros((self._b, lag + 1, 4 * lay.dof))
        feats[:, :, lay.group("x")] = x[:, None, :]
        feats[:, :, lay.group("xd")] = xd[:, None, :]
        feats[:, :, lay.group("u_h")] = self._u_past.transpose(1, 0, 2)
        return intention_forecast(feats, lay, INTENTION, t)
