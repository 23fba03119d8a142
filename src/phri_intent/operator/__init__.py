"""The simulated person: hidden intention, arm dynamics (eq. 12), subjects and carried objects.

The person (paper II-B, III-A) watches the nominal reference on the monitor and follows it
with their own timing (a subject may run ahead of it or lag behind, and their pace wanders
slowly), wandering a little around the drawn line. When the obstacle appears, after a
reaction delay, they bend their desired path smoothly around it with their own margin and
then come back to the path. This desired trajectory ``x_ref_h`` is the ground-truth human
intention; the robot never sees it. Gains, delays, margin and speed vary from trial to trial
around the subject's values (``variability``). Calibration against the real recordings:
``docs/calibration.md``.

The arm acts on the robot tip as a spring-damper around the desired motion, eq. 12 with the
physical sign::

    u_h = K_h (x_ref_h - x) + C_h (xd_ref_h - xd)

The paper prints ``-C_h xd - K_h (x_ref_h - x) = u_h``, whose spring pushes *away* from the
desired position (a person could never track with it), so the stiffness sign is flipped.
Damping acts on the velocity error rather than on the absolute velocity: the person tracks
a moving target, and a damper on the absolute velocity would brake every planned motion
(the force would oppose the motion at constant speed), whereas the real recordings show a
force along the motion while davide follows the reference. The commanded force then goes
through a smooth saturation at the subject's ``max_force`` and a first-order muscle
activation lag, and low-pass (coloured) motor noise is added to it. The F/T sensor adds
white noise, and its driver may low-pass what it reports (``sensor_lowpass_hz``; the robot
reads the filtered force). Before the person takes hold of the handle (``grasp_delay`` after
the reference starts) the sensor reads exactly zero, as in the real logs (the driver's dead
band).

With a carried object (Case III: the 106 x 82 cm panel, held by the person at its far edge)
the hand force reaches the sensor through the panel, low-pass filtered by its compliance
(``transmission_tau``), the person holds it less stiffly (``stiffness_scale``), and the
sensor also measures the panel's inertial force ``-m_obj xdd``. That last term is how the
panel's mass loads the admittance-controlled robot; nothing else needs to model it.

The package, by concern: :mod:`~phri_intent.operator.subjects` (profiles, the TOML
registry), :mod:`~phri_intent.operator.objects` (carried objects),
:mod:`~phri_intent.operator.intention` (the hidden desired path and the trial's timing) and
:mod:`~phri_intent.operator.arm` (the arm dynamics of eq. 12, :class:`OperatorBatch`).
:class:`OperatorModel` is what the closed loop (:func:`phri_intent.sim.loop.closed_loop`)
needs from any of them.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from phri_intent.operator.arm import OperatorBatch
from phri_intent.operator.intention import required_duration
from phri_intent.operator.objects import OBJECTS, CarriedObject, get_object
from phri_intent.operator.subjects import (
    DETOUR_STYLES,
    SUBJECTS,
    SubjectProfile,
    follow_recording,
    get_subject,
)

__all__ = [
    "DETOUR_STYLES",
    "OBJECTS",
    "SUBJECTS",
    "CarriedObject",
    "OperatorBatch",
    "OperatorModel",
    "SubjectProfile",
    "follow_recording",
    "get_object",
    "get_subject",
    "required_duration",
]


class OperatorModel(Protocol):
    """What the simulator needs from an operator: the intention and the measured force."""

    x_ref_h: np.ndarray
    xd_ref_h: np.ndarray

    def force(self, i: int, x: np.ndarray, xd: np.ndarray, xdd: np.ndarray) -> np.ndarray:
        """Force the F/T sensor measures at step ``i`` (N), (B, dof)."""
        ...
