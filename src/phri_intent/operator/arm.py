"""The person's arm on the handle (eq. 12): :class:`OperatorBatch`, B people stepped together."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from phri_intent.operator.intention import Trial, draw_trial
from phri_intent.operator.objects import CarriedObject
from phri_intent.operator.sensor import fresh_samples
from phri_intent.operator.subjects import SubjectProfile
from phri_intent.tasks.instance import TaskInstance


def _decay(tau: float, dt: float) -> float:
    """Pole of the exact first-order lag with time constant ``tau`` (0 for no lag)."""
    return float(np.exp(-dt / tau)) if tau > 0 else 0.0


class OperatorBatch:
    """B simulated people, one per episode, stepped together by the simulator.

    Everything that does not depend on the robot state is drawn in :meth:`create`;
    :meth:`force` then costs a few numpy operations on (B, dof) arrays per step.

    Attributes:
        subjects: The B subject profiles.
        obj: The carried object, or None.
        dt: Sample period (s).
        x_ref_h: (B, T, dof) desired position of each person, the ground-truth intention (m).
        xd_ref_h: (B, T, dof) its velocity (m/s).
        K_h: (B,) stiffness of each trial (N/m), after the per-trial spread and the object.
        C_h: (B,) damping of each trial (N s/m).
        grasp_time: (B,) time the hand takes hold (s); the force is zero before.
        detour_start: (B,) time the person starts bending around the obstacle (s); NaN if no
            detour.
        detour_end: (B,) time they are back on their path (s); NaN if no detour.
        detour: (B, dof) full displacement of the detour (m); zero if none.
    """

    def __init__(
        self,
        subjects: Sequence[SubjectProfile],
        trials: Sequence[Trial],
        obj: CarriedObject | None,
        dt: float,
    ) -> None:
        """Use :meth:`create`."""
        self.subjects = tuple(subjects)
        self.obj = obj
        self.dt = float(dt)
        self.x_ref_h = np.stack([tr.x_ref_h for tr in trials])
        self.xd_ref_h = np.stack([tr.xd_ref_h for tr in trials])
        self.K_h = np.array([tr.K_h for tr in trials])
        self.C_h = np.array([tr.C_h for tr in trials])
        self.grasp_time = np.array([tr.grasp_time for tr in trials])
        self.detour_start = np.array([tr.detour_start for tr in trials])
        self.detour_end = np.array([tr.detour_end for tr in trials])
        self.detour = np.stack([tr.detour for tr in trials])
        b, n, dof = self.x_ref_h.shape
        t = np.arange(n) * self.dt
        contact = (t[None, :] >= self.grasp_time[:, None] - 1e-9).astype(np.float64)  # (B, T)
        # Step-major (T, B, ...) copies so that force() slices contiguous rows.
        k = self.K_h[:, None, None]
        c = self.C_h[:, None, None]
        motor = np.stack([tr.motor for tr in trials])
        drive = k * self.x_ref_h + c * self.xd_ref_h + motor
        self._drive = np.ascontiguousarray(np.transpose(drive, (1, 0, 2)))
        self._contact = np.ascontiguousarray(contact.T[:, :, None])  # (T, B, 1)
        sensor = np.stack([tr.sensor for tr in trials]) * contact[:, :, None]
        self._sensor = np.ascontiguousarray(np.transpose(sensor, (1, 0, 2)))
        self._k = self.K_h[:, None]
        self._c = self.C_h[:, None]
        self._inv_fmax2 = 1.0 / np.array([s.max_force for s in self.subjects])[:, None] ** 2
        self._a_act = np.array([_decay(s.activation_tau, self.dt) for s in self.subjects])[:, None]
        self._a_obj = _decay(obj.transmission_tau, self.dt) if obj is not None else 0.0
        self._mass = obj.mass if obj is not None else 0.0
        # the sensor driver's low-pass, per episode (pole 0: none)
        self._a_sens = np.array(
            [
                _decay(1.0 / (2.0 * np.pi * s.sensor_lowpass_hz), self.dt)
                if s.sensor_lowpass_hz > 0
                else 0.0
                for s in self.subjects
            ]
        )[:, None]
        self._filter_sensor = bool(np.any(self._a_sens > 0.0))
        # the sensor at its own rate, held into the loop: (T, B, 1) True on a new sample
        fresh = np.stack([fresh_samples(n, self.dt, s.sensor_rate_hz) for s in self.subjects])
        self._fresh = np.ascontiguousarray(fresh.T[:, :, None])
        self._hold = not bool(fresh.all())
        self._held = np.zeros((b, dof))
        self._y_sens = np.zeros((b, dof))
        self._shape = (b, dof)
        self._n = n
        self._y_act = np.zeros((b, dof))
        self._y_obj = np.zeros((b, dof))
        self._next = 0

    @classmethod
    def create(
        cls,
        subjects: Sequence[SubjectProfile],
        tasks: Sequence[TaskInstance],
        rngs: Sequence[np.random.Generator],
        obj: CarriedObject | None = None,
    ) -> OperatorBatch:
        """Draw B people, one per (subject, task, rng).

        Args:
            subjects: B subject profiles (may repeat).
            tasks: B tasks with equal length T, dof and dt (pad with
                :func:`phri_intent.tasks.pad_task`).
            rngs: B generators; episode b draws only from ``rngs[b]``, so an episode does not
                depend on the others in the batch.
            obj: Object co-carried by everyone in the batch, or None.

        Returns:
            The batch.

        Raises:
            ValueError: Lengths differ, the batch is empty, or the tasks differ in T, dof or dt.
        """
        n_b = len(subjects)
        if n_b == 0:
            raise ValueError("OperatorBatch.create needs at least one episode, got none")
        if len(tasks) != n_b or len(rngs) != n_b:
            raise ValueError(
                f"OperatorBatch.create needs one task and one rng per subject: got "
                f"{n_b} subjects, {len(tasks)} tasks, {len(rngs)} rngs"
            )
        first = tasks[0]
        for b, task in enumerate(tasks):
            if len(task) != len(first):
                lengths = sorted({len(tk) for tk in tasks})
                raise ValueError(
                    f"OperatorBatch.create needs tasks of equal length T; task {b} "
                    f"({task.name!r}) has {len(task)} samples, task 0 has {len(first)} "
                    f"(lengths {lengths}); pad them with phri_intent.tasks.pad_task"
                )
            if task.dof != first.dof:
                raise ValueError(
                    f"task {b} has dof {task.dof}, task 0 has {first.dof}; they must match"
                )
            if not np.isclose(task.dt, first.dt):
                raise ValueError(f"task {b} has dt {task.dt} s, task 0 has {first.dt} s")
        for b, s in enumerate(subjects):
            if not isinstance(s, SubjectProfile):
                raise ValueError(f"subjects[{b}] must be a SubjectProfile, got {type(s).__name__}")
        trials = [draw_trial(s, tk, r, obj) for s, tk, r in zip(subjects, tasks, rngs, strict=True)]
        return cls(subjects, trials, obj, first.dt)

    @property
    def batch_size(self) -> int:
        """Number of episodes B."""
        return self._shape[0]

    def force(self, i: int, x: np.ndarray, xd: np.ndarray, xdd: np.ndarray) -> np.ndarray:
        """The force the robot's F/T sensor measures at step ``i`` (N).

        The muscle and object lags are filters with state, so call this once per step in
        order, ``i = 0, 1, ..., T - 1``; calling with ``i = 0`` starts over.

        Args:
            i: Step index.
            x: (B, dof) tip position at step i (m).
            xd: (B, dof) tip velocity at step i (m/s).
            xdd: (B, dof) tip acceleration of the last step (m/s^2).

        Returns:
            (B, dof) measured human force (N).

        Raises:
            ValueError: A step out of order or beyond T, or arrays of the wrong shape.
        """
        if not 0 <= i < self._n:
            raise ValueError(f"step {i} is outside the episodes: 0 <= i < T = {self._n}")
        if i == 0:
            self._y_act[:] = 0.0
            self._y_obj[:] = 0.0
            self._y_sens[:] = 0.0
        elif i != self._next:
            raise ValueError(
                f"OperatorBatch.force must be called for steps 0, 1, 2, ... in order; expected "
                f"step {self._next} (or 0 to start over), got {i}"
            )
        if x.shape != self._shape or xd.shape != self._shape or xdd.shape != self._shape:
            raise ValueError(
                f"x, xd, xdd must have shape (B, dof) = {self._shape}, got {x.shape}, "
                f"{xd.shape}, {xdd.shape}"
            )
        self._next = i + 1
        # eq. 12 with the physical sign: K_h (x_ref_h - x) + C_h (xd_ref_h - xd) + noise
        u = (self._drive[i] - self._k * x - self._c * xd) * self._contact[i]
        # smooth saturation of the magnitude at max_force: |u| -> |u| / sqrt(1 + |u|^2/fmax^2)
        # (sqrt and division are correctly rounded, so the result does not depend on B)
        u /= np.sqrt(1.0 + np.sum(u * u, axis=1, keepdims=True) * self._inv_fmax2)
        y = self._y_act
        y *= self._a_act
        y += (1.0 - self._a_act) * u
        if self._a_obj > 0.0 or self._mass > 0.0:
            y2 = self._y_obj
            y2 *= self._a_obj
            y2 += (1.0 - self._a_obj) * y
            measured = y2 - self._mass * xdd + self._sensor[i]
        else:
            measured = y + self._sensor[i]
        if self._filter_sensor:
            # the sensor driver's first-order low-pass, from rest at step 0
            ys = self._y_sens
            ys *= self._a_sens
            ys += (1.0 - self._a_sens) * measured
            measured = ys.copy()
        if self._hold:  # no new sensor sample at this step: the loop reads the last one
            measured = np.where(self._fresh[i], measured, self._held)
            self._held[:] = measured
        return measured
