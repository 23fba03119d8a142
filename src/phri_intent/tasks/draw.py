"""Drawing a nominal task: the path legs of each trajectory, the timing, the obstacle.

:func:`make_task` draws one :class:`~phri_intent.tasks.instance.TaskInstance` of a named
trajectory (optionally as a round trip) from a generator, in a fixed order of draws.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from phri_intent import DT
from phri_intent.tasks.instance import (
    EXTRA_AXES,
    OBSTACLE_SIZE,
    Obstacle,
    TaskInstance,
    check_name,
    check_obstacle_size,
)
from phri_intent.tasks.profiles import smooth_trapezoid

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
