"""The named robot sets of the base dataset (the bench's ``--robots``)."""

from __future__ import annotations

from phri_intent.sim.robots import SimRobot, random_robots

#: The robots of the default base dataset: 36 robots drawn from
#: :class:`~phri_intent.sim.robots.RobotRanges` (domain randomisation, seed 0). Nothing of
#: the real recordings goes into them but the ranges, which span the paper's robot (M 10 kg,
#: C 100 N s/m, CGT pull 89 N/m), the one fitted to davide's logs (~309 N/m) and adriano's
#: (no pull, C ~ 60 N s/m, force early).
RANDOM_ROBOTS: tuple[SimRobot, ...] = random_robots(36, seed=0)

#: The base dataset's robots before domain randomisation: the paper's CGT, a CGT pulling
#: like the robot fitted to davide's logs (M 10 kg, C 100 N s/m, ~309 N/m,
#: docs/calibration.md), and a light mass-damper with no pull (adriano's robot barely
#: pulled: C ~ 60 N s/m).
MIXED_ROBOTS: tuple[SimRobot, ...] = (
    SimRobot("paper-cgt", "cgt", r_r=5e-4),
    SimRobot("real-pull-cgt", "cgt", r_r=5e-5),
    SimRobot("light-mg", "mg", M=3.0, C=60.0),
)

#: Tried and not kept (worse on validation): davide's pull plus an adriano-like robot whose
#: force is logged 0.13 s early (``SimRobot.force_lead_s``), identified on all real trials.
LAGGED_ROBOTS: tuple[SimRobot, ...] = (
    SimRobot("real-pull-cgt", "cgt", r_r=5e-5),
    SimRobot("lagged-mg", "mg", M=2.0, C=60.0, force_lead_s=0.13),
)

#: The paper's robot only (the base dataset before calibration), for comparison.
PAPER_ROBOTS: tuple[SimRobot, ...] = (SimRobot("paper-cgt", "cgt", r_r=5e-4),)

#: Named robot sets besides a fresh random draw (the bench's ``--robots``).
ROBOT_SETS: dict[str, tuple[SimRobot, ...]] = {
    "mixed": MIXED_ROBOTS,
    "lagged": LAGGED_ROBOTS,
    "paper": PAPER_ROBOTS,
}
