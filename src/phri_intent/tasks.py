"""Nominal tasks: the robot reference shown on the monitor, and the obstacle the robot ignores.

The paper (III-A) defines three training trajectories, linear, curved and sinusoidal
(Fig. 3a-c), and a fourth for evaluation and transfer (Fig. 3d, Case I). The person follows
the reference drawn on a monitor and deforms it to avoid an obstacle that appears at a
random time at a random place on the path; the robot does not know where it is.

Shapes and timing follow the real recordings in ``shared/data`` (davide's trials): the path
starts near (x, y) = (-0.1, -0.61) m and runs about 0.5 m along +x; the reference waits a
random 0.5-2 s, moves for 10-16 s along the arc length with a smoothed trapezoidal speed
profile (minimum-jerk ramps over 30-45 % of the time at each end; davide's references peak at
1.5-1.6 times their mean speed of 0.05-0.06 m/s), and then stays still for 1-3 s.

* ``linear``: a straight line along x.
* ``curved``: a circular arc between the same end points, bulging 0.05-0.15 m in y.
* ``sine``: the S-shape of davide's trials 3-5, y = y0 -+ A sin(2 pi u), A ~ 0.15 m.
* ``eval``: a zig-zag (three straight legs, +-0.06-0.10 m in y) with a full stop at each
  corner; it is used in no training set (Case I).

Any of the training trajectories can also be drawn as a **round trip**
(``make_task(round_trip=True)``), the kind of task adriano's trials are: the path stretched
by 1-1.8 about its start, run out at 0.08-0.2 m/s mean speed (3-12 s), a 3-10 s wait at the
far end (``TaskInstance.holds``), and back along the same path.

For ``dof > 2`` the extra axes (z, roll, pitch, yaw) stay constant.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from phri_intent import DT
from phri_intent.data.episode import Episode

#: Names accepted by :func:`make_task`; the first three are the training trajectories.
TRAJECTORIES: tuple[str, ...] = ("linear", "curved", "sine", "eval")

#: Name of a task made from a recorded trial whose trajectory is none of :data:`TRAJECTORIES`
#: (:func:`task_from_episode`); :func:`make_task` cannot draw it.
RECORDED = "recorded"
#: A task made from a recorded trial: the person's path is their recorded position this far
#: ahead (s), smoothed with a Gaussian of this standard deviation (s) ...
RECORDED_LEAD_S = 0.1
RECORDED_SMOOTH_S = 0.04
#: ... and the task moves while the reference or that path moves faster than this (m/s).
RECORDED_MOVING = 0.005

#: Constant values of the axes beyond x, y: z (m), roll, pitch, yaw (rad). z is the height
#: of the real recordings (0.078 m).
EXTRA_AXES: tuple[float, ...] = (0.078, 0.0, 0.0, 0.0)

#: Range of an obstacle's half-width across the path (m): davide's small obstacles.
OBSTACLE_SIZE: tuple[float, float] = (0.02, 0.04)
#: A wide obstacle (m): with the person's margin, detours of 0.07-0.5 m. The recordings'
#: people deviate from the nominal path by 35 to 520 mm (shared/data/README.md); adriano's
#: path runs 0.17-0.23 m off the reference in the median; a detour around a small obstacle
#: is at most about 0.15 m.
WIDE_OBSTACLE_SIZE: tuple[float, float] = (0.05, 0.4)

#: A round trip (``make_task(round_trip=True)``, adriano's kind of task: a 1.9 m
#: there-and-back path, ~5 s per leg, a ~10 s wait at the far end): the drawn path is
#: stretched by a factor from this range about its start ...
ROUND_TRIP_STRETCH: tuple[float, float] = (1.0, 1.8)
#: ... each leg runs at a mean speed (m/s) from this range ...
ROUND_TRIP_SPEED: tuple[float, float] = (0.08, 0.2)
#: ... and the reference waits this long (s) at the far end before it comes back.
ROUND_TRIP_HOLD: tuple[float, float] = (3.0, 10.0)

#: Dense samples per path leg used to compute arc length and derivatives.
_PATH_SAMPLES = 4001


@dataclass(frozen=True, eq=False)
class Obstacle:
    """An obstacle on the nominal path, visible to the person only.

    Attributes:
        center: Centre of the obstacle (m), shape (dof,).
        half_size: Half of its extent across the path (m); the person must pass at least
            this far from ``center``, plus their own margin.
        t_appear: Time it appears on the monitor (s).
        t_pass: Time at which the nominal reference passes it (s).
        normal: Unit normal of the path at the obstacle, in the x-y plane, shape (dof,).
            ``center`` lies at the path point plus ``offset * normal``.
        offset: Signed distance of ``center`` from the path along ``normal`` (m).
    """

    center: np.ndarray
    half_size: float
    t_appear: float
    t_pass: float
    normal: np.ndarray
    offset: float

    def __post_init__(self) -> None:
        center = np.asarray(self.center, dtype=np.float64)
        normal = np.asarray(self.normal, dtype=np.float64)
        if center.ndim != 1 or normal.shape != center.shape:
            raise ValueError(
                f"Obstacle.center and Obstacle.normal must be (dof,) vectors of equal size, got "
                f"{center.shape} and {normal.shape}"
            )
        if not abs(float(np.linalg.norm(normal)) - 1.0) < 1e-6:
            raise ValueError(f"Obstacle.normal must be a unit vector, got {normal.tolist()}")
        if not self.half_size > 0:
            raise ValueError(f"Obstacle.half_size must be > 0 m, got {self.half_size!r}")
        if not self.t_pass > self.t_appear >= 0:
            raise ValueError(
                f"Obstacle must appear (t_appear={self.t_appear!r} s) at or after 0 and before "
                f"the reference passes it (t_pass={self.t_pass!r} s)"
            )
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "normal", normal)


@dataclass(frozen=True, eq=False)
class TaskInstance:
    """One nominal task: the robot reference over time and the hidden obstacle.

    Attributes:
        name: Trajectory name, one of :data:`TRAJECTORIES`.
        t: Sample times (s), shape (T,), starting at 0 with step ``dt``.
        x_ref_r: Nominal robot reference (m), shape (T, dof).
        xd_ref_r: Its velocity (m/s), shape (T, dof).
        xdd_ref_r: Its acceleration (m/s^2), shape (T, dof).
        obstacle: The obstacle the person avoids, or None.
        start_pause: Time the reference waits before it moves (s).
        motion_end: Time at which the reference stops for good (s).
        holds: Waits of the reference inside the motion, as ``(stop, go)`` times (s): a
            round trip waits at its far end. Empty for a one-way task.
        x_path: The path the person means to follow (m), shape (T, dof), if it is not the
            reference plus the obstacle's detour: a recorded person's own path, for a task
            made from a real trial (:func:`task_from_episode`). None for drawn tasks.
        xd_path: Its velocity (m/s), shape (T, dof); given with ``x_path``.
    """

    name: str
    t: np.ndarray
    x_ref_r: np.ndarray
    xd_ref_r: np.ndarray
    xdd_ref_r: np.ndarray
    obstacle: Obstacle | None
    start_pause: float
    motion_end: float
    holds: tuple[tuple[float, float], ...] = ()
    x_path: np.ndarray | None = None
    xd_path: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.name != RECORDED:
            check_name(self.name)
        holds = tuple((float(stop), float(go)) for stop, go in self.holds)
        last = float(self.start_pause)
        for stop, go in holds:
            if not last <= stop <= go <= float(self.motion_end):
                raise ValueError(
                    f"TaskInstance.holds must be ordered (stop, go) times between start_pause "
                    f"{self.start_pause} and motion_end {self.motion_end}, got {list(holds)}"
                )
            last = go
        object.__setattr__(self, "holds", holds)
        t = np.asarray(self.t, dtype=np.float64)
        if t.ndim != 1 or t.size < 2 or t[0] != 0.0 or np.any(np.diff(t) <= 0):
            raise ValueError(
                f"TaskInstance.t must be 1-D, start at 0 and increase, got shape {t.shape}"
            )
        if (self.x_path is None) != (self.xd_path is None):
            raise ValueError("TaskInstance.x_path and xd_path must be given together")
        paths = ("x_path", "xd_path") if self.x_path is not None else ()
        for field_name in ("x_ref_r", "xd_ref_r", "xdd_ref_r", *paths):
            a = np.asarray(getattr(self, field_name), dtype=np.float64)
            if a.ndim != 2 or a.shape[0] != t.size:
                raise ValueError(
                    f"TaskInstance.{field_name} must have shape ({t.size}, dof), got {a.shape}"
                )
            if not np.all(np.isfinite(a)):
                raise ValueError(f"TaskInstance.{field_name} has non-finite values")
            object.__setattr__(self, field_name, a)
        object.__setattr__(self, "t", t)
        shapes = {self.x_ref_r.shape, self.xd_ref_r.shape, self.xdd_ref_r.shape}
        shapes |= {getattr(self, name).shape for name in paths}
        if len(shapes) != 1:
            raise ValueError(f"TaskInstance reference arrays differ in shape: {sorted(shapes)}")
        if self.obstacle is not None and self.obstacle.center.shape != (self.dof,):
            raise ValueError(
                f"TaskInstance.obstacle.center must have shape ({self.dof},), got "
                f"{self.obstacle.center.shape}"
            )

    @property
    def dof(self) -> int:
        """Number of Cartesian degrees of freedom."""
        return int(self.x_ref_r.shape[1])

    @property
    def dt(self) -> float:
        """Sample period (s)."""
        return float(self.t[1] - self.t[0])

    def __len__(self) -> int:
        return int(self.t.size)

    @property
    def duration(self) -> float:
        """Length of the task (s)."""
        return float(self.t[-1])


def check_obstacle_size(size: tuple[float, float], where: str = "obstacle_size") -> None:
    """Raise ValueError unless ``size`` is a (low, high) range with 0 < low <= high <= 1 m."""
    ok = False
    try:
        lo, hi = (float(v) for v in size)
        ok = bool(np.isfinite(lo) and np.isfinite(hi) and 0.0 < lo <= hi <= 1.0)
    except (TypeError, ValueError):
        pass
    if not ok:
        raise ValueError(f"{where} must be (low, high) m with 0 < low <= high <= 1, got {size!r}")


def check_name(name: str) -> str:
    """Return ``name`` if it is a known trajectory, else raise ValueError listing them."""
    if name not in TRAJECTORIES:
        raise ValueError(f"unknown trajectory {name!r}; allowed: {', '.join(TRAJECTORIES)}")
    return name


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


@dataclass(frozen=True, eq=False)
class _Leg:
    """A smooth path leg resampled uniformly in arc length: p(s), p'(s), p''(s), s in [0, 1]."""

    p: np.ndarray  # (P, 2) m
    dp: np.ndarray  # (P, 2) m per unit s
    ddp: np.ndarray  # (P, 2) m per unit s^2
    length: float  # m

    @classmethod
    def from_curve(cls, curve: np.ndarray) -> _Leg:
        """Resample a dense curve (P, 2) uniformly in arc length."""
        seg = np.linalg.norm(np.diff(curve, axis=0), axis=1)
        arc = np.concatenate([[0.0], np.cumsum(seg)])
        length = float(arc[-1])
        s_grid = np.linspace(0.0, 1.0, _PATH_SAMPLES)
        p = np.stack([np.interp(s_grid * length, arc, curve[:, j]) for j in range(2)], axis=1)
        ds = s_grid[1] - s_grid[0]
        dp = np.gradient(p, ds, axis=0, edge_order=2)
        ddp = np.gradient(dp, ds, axis=0, edge_order=2)
        return cls(p=p, dp=dp, ddp=ddp, length=length)

    def reversed(self) -> _Leg:
        """The same leg run backwards."""
        return _Leg(
            p=self.p[::-1].copy(), dp=-self.dp[::-1], ddp=self.ddp[::-1].copy(), length=self.length
        )

    def stretched(self, factor: float, origin: np.ndarray) -> _Leg:
        """The leg scaled by ``factor`` about ``origin`` (2,)."""
        return _Leg(
            p=origin + factor * (self.p - origin),
            dp=factor * self.dp,
            ddp=factor * self.ddp,
            length=factor * self.length,
        )

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, first and second derivative in s at phases ``s`` (n,): three (n, 2)."""
        grid = np.linspace(0.0, 1.0, _PATH_SAMPLES)

        def lerp(a: np.ndarray) -> np.ndarray:
            return np.stack([np.interp(s, grid, a[:, j]) for j in range(2)], axis=1)

        return lerp(self.p), lerp(self.dp), lerp(self.ddp)


def _legs(name: str, rng: np.random.Generator) -> list[_Leg]:
    """Random path legs of trajectory ``name`` (real-data-like geometry)."""
    x0 = -0.1 + rng.uniform(-0.02, 0.02)
    y0 = -0.613 + rng.uniform(-0.02, 0.02)
    length = rng.uniform(0.45, 0.55)
    u = np.linspace(0.0, 1.0, _PATH_SAMPLES)
    if name == "linear":
        return [_Leg.from_curve(np.stack([x0 + length * u, np.full_like(u, y0)], axis=1))]
    if name == "curved":
        # circular arc through both end points with sagitta ``bulge``
        bulge = rng.uniform(0.05, 0.15) * rng.choice([-1.0, 1.0])
        half = 0.5 * length
        radius = (half**2 + bulge**2) / (2.0 * abs(bulge))
        phi = np.arcsin(half / radius)
        ang = np.linspace(-phi, phi, _PATH_SAMPLES)
        cx = x0 + half
        cy = y0 + bulge - np.sign(bulge) * radius
        curve = np.stack(
            [cx + radius * np.sin(ang), cy + np.sign(bulge) * radius * np.cos(ang)], axis=1
        )
        return [_Leg.from_curve(curve)]
    if name == "sine":
        amp = rng.uniform(0.13, 0.17) * rng.choice([-1.0, 1.0])
        curve = np.stack([x0 + length * u, y0 - amp * np.sin(2.0 * np.pi * u)], axis=1)
        return [_Leg.from_curve(curve)]
    # eval: zig-zag of three straight legs with a full stop at each corner
    amp = rng.uniform(0.06, 0.10) * rng.choice([-1.0, 1.0])
    corners = np.array(
        [
            [x0, y0],
            [x0 + length / 3.0, y0 + amp],
            [x0 + 2.0 * length / 3.0, y0 - amp],
            [x0 + length, y0],
        ]
    )
    return [
        _Leg.from_curve(a + u[:, None] * (b - a))
        for a, b in zip(corners[:-1], corners[1:], strict=True)
    ]


def make_task(
    name: str,
    rng: np.random.Generator,
    *,
    dof: int = 2,
    dt: float = DT,
    obstacle: bool = True,
    obstacle_size: tuple[float, float] = OBSTACLE_SIZE,
    round_trip: bool = False,
) -> TaskInstance:
    """Draw one nominal task of the given trajectory.

    Geometry, timing and the obstacle are random (all from ``rng``): start point jittered by
    +-2 cm, length 0.45-0.55 m along x, mean speed along the path 0.05-0.07 m/s (so
    10-16 s of motion) with ramps over 30-45 % of each leg's time, start pause 0.5-2 s,
    still end 1-3 s. The obstacle sits on the path (+-1 cm across it) at 30-75 % of the
    motion time, is 2-4 cm wide each side (``obstacle_size``), and appears 1.5-3.5 s before
    the reference reaches it.

    Args:
        name: One of :data:`TRAJECTORIES`.
        rng: Source of randomness.
        dof: Cartesian degrees of freedom (>= 2); axes beyond x, y stay constant.
        dt: Sample period (s).
        obstacle: Whether the task has an obstacle.
        obstacle_size: Range (m) its half-width across the path is drawn from, uniformly
            (the draw takes one number from ``rng`` whatever the range). The default is
            davide's small obstacles; :data:`WIDE_OBSTACLE_SIZE` gives detours of the size
            adriano's logs show (his path runs up to 0.5 m off the reference).
        round_trip: There and back, like adriano's trials: the drawn path is stretched by
            :data:`ROUND_TRIP_STRETCH` about its start, each leg runs at a mean speed from
            :data:`ROUND_TRIP_SPEED` (3-12 s), the reference waits
            :data:`ROUND_TRIP_HOLD` at the far end (``TaskInstance.holds``) and comes back
            along the same path. The path, ramps and pauses are the one-way task's draws
            (three more follow for the round trip); the obstacle is on one of the two
            passes, at 30-75 % of the moving time.

    Returns:
        The task.

    Raises:
        ValueError: Unknown name, dof < 2 or > 6, dt not positive, or ``obstacle_size`` not
            a range 0 < low <= high <= 1 m.
    """
    check_name(name)
    check_obstacle_size(obstacle_size)
    if not 2 <= dof <= 6:
        raise ValueError(f"dof must be between 2 and 6 for a planar task, got {dof!r}")
    if not dt > 0:
        raise ValueError(f"dt must be positive (s), got {dt!r}")
    legs = _legs(name, rng)
    total = sum(leg.length for leg in legs)
    motion_time = float(np.clip(total / rng.uniform(0.05, 0.07), 10.0, 16.0))
    ramp = float(rng.uniform(0.3, 0.45))
    start_pause = float(rng.uniform(0.5, 2.0))
    still_end = float(rng.uniform(1.0, 3.0))
    # (leg, start time, duration) of each leg of the reference
    plan: list[tuple[_Leg, float, float]] = []
    holds: tuple[tuple[float, float], ...] = ()
    t_leg = start_pause
    if round_trip:
        stretch = float(rng.uniform(*ROUND_TRIP_STRETCH))
        origin = legs[0].p[0].copy()
        legs = [leg.stretched(stretch, origin) for leg in legs]
        total *= stretch
        leg_time = float(np.clip(total / rng.uniform(*ROUND_TRIP_SPEED), 3.0, 12.0))
        hold = float(rng.uniform(*ROUND_TRIP_HOLD))
        for leg in legs:
            plan.append((leg, t_leg, leg_time * leg.length / total))
            t_leg += plan[-1][2]
        holds = ((t_leg, t_leg + hold),)
        t_leg += hold
        for leg in reversed(legs):
            plan.append((leg.reversed(), t_leg, leg_time * leg.length / total))
            t_leg += plan[-1][2]
        motion_time = t_leg - start_pause
    else:
        for leg in legs:
            plan.append((leg, t_leg, motion_time * leg.length / total))
            t_leg += plan[-1][2]
    n = int(round((start_pause + motion_time + still_end) / dt)) + 1
    t = np.arange(n) * dt

    xy = np.empty((n, 2))
    vxy = np.zeros((n, 2))
    axy = np.zeros((n, 2))
    xy[:] = legs[0].p[0]
    for leg, t0, dur in plan:
        mask = t >= t0
        s, sd, sdd = smooth_trapezoid((t[mask] - t0) / dur, ramp)
        p, dp, ddp = leg.at(s)
        sd = sd / dur
        sdd = sdd / dur**2
        xy[mask] = p
        vxy[mask] = dp * sd[:, None]
        axy[mask] = ddp * sd[:, None] ** 2 + dp * sdd[:, None]
    motion_end = start_pause + motion_time

    x_ref = np.empty((n, dof))
    x_ref[:, :2] = xy
    x_ref[:, 2:] = np.asarray(EXTRA_AXES[: dof - 2])
    xd_ref = np.zeros((n, dof))
    xd_ref[:, :2] = vxy
    xdd_ref = np.zeros((n, dof))
    xdd_ref[:, :2] = axy

    obs = (
        _draw_obstacle(rng, t, x_ref, xd_ref, start_pause, motion_time, obstacle_size, holds)
        if obstacle
        else None
    )
    return TaskInstance(
        name=name,
        t=t,
        x_ref_r=x_ref,
        xd_ref_r=xd_ref,
        xdd_ref_r=xdd_ref,
        obstacle=obs,
        start_pause=start_pause,
        motion_end=motion_end,
        holds=holds,
    )


def _draw_obstacle(
    rng: np.random.Generator,
    t: np.ndarray,
    x_ref: np.ndarray,
    xd_ref: np.ndarray,
    start_pause: float,
    motion_time: float,
    size: tuple[float, float],
    holds: tuple[tuple[float, float], ...] = (),
) -> Obstacle:
    """An obstacle on the path, placed where the reference moves (not at a zig-zag corner).

    It is passed at 30-75 % of the time the reference moves (the waits of ``holds`` not
    counted).
    """
    waits = sum(b - a for a, b in holds)
    t_pass = start_pause + (motion_time - waits) * rng.uniform(0.3, 0.75)
    for a, b in holds:
        if t_pass >= a:
            t_pass += b - a
    i = int(np.searchsorted(t, t_pass))
    speed = np.linalg.norm(xd_ref[:, :2], axis=1)
    # a corner of the zig-zag has no direction: move to the nearest sample that has one
    moving = np.flatnonzero(speed > 0.2 * speed.max())
    i = int(moving[np.argmin(np.abs(moving - i))])
    t_pass = float(t[i])
    tangent = xd_ref[i, :2] / speed[i]
    normal = np.zeros(x_ref.shape[1])
    normal[:2] = (-tangent[1], tangent[0])
    offset = float(rng.uniform(-0.01, 0.01))
    half_size = float(rng.uniform(*size))
    # a wide obstacle is seen earlier, by the time the reference takes to cover twice its
    # width beyond the small ones': the person then has time to bend around it smoothly
    early = 2.0 * max(0.0, half_size - OBSTACLE_SIZE[1]) / float(speed[i])
    t_appear = max(start_pause + 0.5, t_pass - rng.uniform(1.5, 3.5) - early)
    t_appear = min(t_appear, t_pass - 1.0)
    return Obstacle(
        center=x_ref[i] + offset * normal,
        half_size=half_size,
        t_appear=float(max(t_appear, 0.0)),
        t_pass=t_pass,
        normal=normal,
        offset=offset,
    )


def _gaussian_smooth(a: np.ndarray, sigma: float) -> np.ndarray:
    """Zero-phase Gaussian smoothing along axis 0 (``sigma`` in samples), ends held."""
    if sigma <= 0:
        return a.copy()
    r = int(np.ceil(4 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    padded = np.pad(a, ((r, r), (0, 0)), mode="edge")
    return np.stack([np.convolve(padded[:, j], k, mode="valid") for j in range(a.shape[1])], 1)


def task_from_episode(
    episode: Episode,
    *,
    lead_s: float = RECORDED_LEAD_S,
    smooth_s: float = RECORDED_SMOOTH_S,
    dt: float = DT,
) -> TaskInstance:
    """A task made from a recorded trial: its reference, and the person's own path as intent.

    The simulated person of such a task does not follow the reference around an obstacle:
    they mean to go where the recorded person went (``TaskInstance.x_path``), on their own
    clock around the recording's (with :func:`phri_intent.operator.follow_recording`). Run
    on other robots and by other arms, it gives a simulated twin of the trial: the same
    path and reference, other forces, lags and timing.

    Args:
        episode: A recorded (or simulated) trial; only ``t``, ``x`` and ``x_ref_r`` are read.
        lead_s: How far ahead of the recorded position the person's intent runs (s), >= 0:
            a simulated arm lags what it pulls towards.
        smooth_s: Standard deviation (s) of the Gaussian the recorded path is smoothed with,
            >= 0 (the recording's noise is not the person's intent).
        dt: Sample period of the task (s); the trial is resampled onto it.

    Returns:
        The task, named after the trial's trajectory (or :data:`RECORDED`), with no obstacle.

    Raises:
        ValueError: Non-finite positions, a bad ``lead_s`` / ``smooth_s`` / ``dt``, or a
            trial in which neither the reference nor the person moves.
    """
    where = f"episode {episode.meta.episode_id!r}" + (
        f" ({episode.meta.path})" if episode.meta.path else ""
    )
    for name, v in (("lead_s", lead_s), ("smooth_s", smooth_s)):
        if not (isinstance(v, int | float) and np.isfinite(v) and 0.0 <= v <= 5.0):
            raise ValueError(f"task_from_episode: {name} must be in [0, 5] s, got {v!r}")
    if not (isinstance(dt, int | float) and np.isfinite(dt) and dt > 0):
        raise ValueError(f"task_from_episode: dt must be a positive number of seconds, got {dt!r}")
    episode.check_finite(("x", "x_ref_r"))
    t_rec = episode.t - episode.t[0]
    t = np.arange(int(np.floor(t_rec[-1] / dt + 1e-9)) + 1) * dt
    if t.size < 2:
        raise ValueError(f"{where}: too short to make a task of ({episode.duration} s)")

    def resample(a: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(t, t_rec, a[:, j]) for j in range(a.shape[1])], 1)

    ref = resample(episode.x_ref_r)
    smooth = _gaussian_smooth(resample(episode.x), smooth_s / dt)
    path = np.stack([np.interp(t + lead_s, t, smooth[:, j]) for j in range(smooth.shape[1])], 1)
    xd_ref = np.gradient(ref, dt, axis=0)
    xd_path = np.gradient(path, dt, axis=0)
    moving = np.flatnonzero(
        (np.linalg.norm(xd_ref, axis=1) > RECORDED_MOVING)
        | (np.linalg.norm(xd_path, axis=1) > RECORDED_MOVING)
    )
    if moving.size == 0:
        raise ValueError(
            f"{where}: neither the reference nor the person moves faster than "
            f"{RECORDED_MOVING} m/s: no task to make"
        )
    traj = episode.meta.trajectory
    return TaskInstance(
        name=traj if traj in TRAJECTORIES else RECORDED,
        t=t,
        x_ref_r=ref,
        xd_ref_r=xd_ref,
        xdd_ref_r=np.gradient(xd_ref, dt, axis=0),
        obstacle=None,
        start_pause=float(t[moving[0]]),
        motion_end=float(t[moving[-1]]),
        x_path=path,
        xd_path=xd_path,
    )


def pad_task(task: TaskInstance, T: int) -> TaskInstance:
    """Hold the last sample of ``task`` until it has ``T`` samples.

    Args:
        task: The task.
        T: Wanted length (samples), >= ``len(task)``.

    Returns:
        The task itself if it already has ``T`` samples, else a padded copy (velocity and
        acceleration zero in the held part).

    Raises:
        ValueError: ``T`` is shorter than the task.
    """
    n = len(task)
    if T < n:
        raise ValueError(f"cannot pad task {task.name!r} of {n} samples to shorter T={T}")
    if T == n:
        return task
    extra = T - n

    def hold(a: np.ndarray, zero: bool) -> np.ndarray:
        tail = np.zeros((extra, a.shape[1])) if zero else np.repeat(a[-1:], extra, axis=0)
        return np.concatenate([a, tail], axis=0)

    x_path = None if task.x_path is None else hold(task.x_path, zero=False)
    xd_path = None if task.xd_path is None else hold(task.xd_path, zero=True)
    return replace(
        task,
        t=np.arange(T) * task.dt,
        x_ref_r=hold(task.x_ref_r, zero=False),
        xd_ref_r=hold(task.xd_ref_r, zero=True),
        xdd_ref_r=hold(task.xdd_ref_r, zero=True),
        x_path=x_path,
        xd_path=xd_path,
    )
