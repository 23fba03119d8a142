"""The closed loop of Fig. 1, simulated for a batch of episodes at once.

Each 8 ms step does what the real setup does: the F/T sensor measures the person's force at
the tip (:meth:`phri_intent.operator.OperatorBatch.force`), the predictor (if any) forecasts
the person's next N positions from the last k samples and the controller takes the
``reference_index``-th of them as the human reference (paper III-A: the 20th), the controller
computes its effort, and the impedance law (eq. 1) moves the tip. The measured force drives
the impedance law, as on the robot.

The human reference handed to the CGT is the nominal reference (with its velocity) when
there is no predictor or fewer than k samples exist yet; otherwise it is the forecast's
``reference_index``-th point, with the velocity taken from the forecast's own central
difference around that point (so a forecast of a moving person is not read as a person at
rest).

A co-carried object is modelled by the operator (the sensor measures the object's inertial
force, :mod:`phri_intent.operator`); the robot keeps its impedance, so the simulator does
not add the object's mass to it (:meth:`ImpedanceRobot.with_added_mass` would count it
twice).

Episodes of one batch share the robot and the controller and are stepped together (no Python
loop over episodes); each has its own task, obstacle and operator draws from its own child of
``np.random.SeedSequence(seed)``. Episode b's task and intention therefore do not depend on
the batch size; its noise does not either as long as the operator model draws each noise
signal so that a longer padded episode only appends samples.

The package, by concern: :mod:`~phri_intent.sim.config` (:class:`SimConfig`),
:mod:`~phri_intent.sim.loop` (:func:`closed_loop`, which takes an operator model and a
controller as parts), :mod:`~phri_intent.sim.batch` (:func:`simulate`, :func:`simulate_many`:
configurations -> tasks, people, controller -> loop -> episodes) and
:mod:`~phri_intent.sim.robots` (:class:`SimRobot`, domain randomisation).
"""

from phri_intent.sim.batch import episode_rngs, simulate, simulate_many
from phri_intent.sim.config import TASK_DRAW_FIELDS, SimConfig, check_predictor
from phri_intent.sim.loop import LoopTrace, closed_loop, trajectory_velocity
from phri_intent.sim.robots import SIM_CONTROLLERS, RobotRanges, SimRobot, random_robots

__all__ = [
    "SIM_CONTROLLERS",
    "TASK_DRAW_FIELDS",
    "LoopTrace",
    "RobotRanges",
    "SimConfig",
    "SimRobot",
    "check_predictor",
    "closed_loop",
    "episode_rngs",
    "random_robots",
    "simulate",
    "simulate_many",
    "trajectory_velocity",
]
