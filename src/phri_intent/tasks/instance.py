"""What a task is: the nominal reference (:class:`TaskInstance`) and its obstacle.

Also the trajectory names, the obstacle sizes, and :func:`pad_task`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

#: Names accepted by :func:`make_task`; the first three are the training trajectories.
TRAJECTORIES: tuple[str, ...] = ("linear", "curved", "sine", "eval")

#: Constant values of the axes beyond x, y: z (m), roll, pitch, yaw (rad). z is the height
#: of the real recordings (0.078 m).
EXTRA_AXES: tuple[float, ...] = (0.078, 0.0, 0.0, 0.0)

#: Name of a task made from a recorded trial whose trajectory is none of :data:`TRAJECTORIES`
#: (:func:`task_from_episode`); :func:`make_task` cannot draw it.
RECORDED = "recorded"

#: Range of an obstacle's half-width across the path (m): davide's small obstacles.
OBSTACLE_SIZE: tuple[float, float] = (0.02, 0.04)
#: A wide obstacle (m): with the person's margin, detours of 0.07-0.5 m. The recordings'
#: people deviate from the nominal path by 35 to 520 mm (shared/data/README.md); adriano's
#: path runs 0.17-0.23 m off the reference in the median; a detour around a small obstacle
#: is at most about 0.15 m.
WIDE_OBSTACLE_SIZE: tuple[float, float] = (0.05, 0.4)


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
