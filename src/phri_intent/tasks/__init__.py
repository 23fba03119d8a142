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

The package, by concern: :mod:`~phri_intent.tasks.instance` (:class:`TaskInstance`,
:class:`Obstacle`, names and sizes, :func:`pad_task`), :mod:`~phri_intent.tasks.profiles`
(minimum jerk, smoothed trapezoid), :mod:`~phri_intent.tasks.draw` (:func:`make_task`) and
:mod:`~phri_intent.tasks.recorded` (:func:`task_from_episode`).
"""

from phri_intent.tasks.draw import (
    ROUND_TRIP_HOLD,
    ROUND_TRIP_SPEED,
    ROUND_TRIP_STRETCH,
    make_task,
)
from phri_intent.tasks.instance import (
    EXTRA_AXES,
    OBSTACLE_SIZE,
    RECORDED,
    TRAJECTORIES,
    WIDE_OBSTACLE_SIZE,
    Obstacle,
    TaskInstance,
    check_name,
    check_obstacle_size,
    pad_task,
)
from phri_intent.tasks.profiles import minimum_jerk, smooth_trapezoid
from phri_intent.tasks.recorded import (
    RECORDED_LEAD_S,
    RECORDED_MOVING,
    RECORDED_SMOOTH_S,
    task_from_episode,
)

__all__ = [
    "EXTRA_AXES",
    "OBSTACLE_SIZE",
    "RECORDED",
    "RECORDED_LEAD_S",
    "RECORDED_MOVING",
    "RECORDED_SMOOTH_S",
    "ROUND_TRIP_HOLD",
    "ROUND_TRIP_SPEED",
    "ROUND_TRIP_STRETCH",
    "TRAJECTORIES",
    "WIDE_OBSTACLE_SIZE",
    "Obstacle",
    "TaskInstance",
    "check_name",
    "check_obstacle_size",
    "make_task",
    "minimum_jerk",
    "pad_task",
    "smooth_trapezoid",
    "task_from_episode",
]
