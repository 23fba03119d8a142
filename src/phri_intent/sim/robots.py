"""Robots the simulated datasets run on, and their domain randomisation.

A :class:`SimRobot` names one robot (controller, effort weight, admittance inertia and
damping, force logged early); :func:`random_robots` draws many of them from
:class:`RobotRanges` (domain randomisation), reproducibly by seed.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from phri_intent.control import CGTConfig
from phri_intent.data.episode import Episode
from phri_intent.predict.base import Predictor
from phri_intent.robot import PAPER_DAMPING, PAPER_MASS, ImpedanceParams
from phri_intent.sim.batch import simulate_many
from phri_intent.sim.config import SimConfig

__all__ = ["SIM_CONTROLLERS", "RobotRanges", "SimRobot", "random_robots"]

#: Controllers a :class:`SimRobot` may run.
SIM_CONTROLLERS = ("cgt", "mg")


@dataclass(frozen=True)
class SimRobot:
    """A robot the base dataset is simulated on.

    Attributes:
        name: Label (used in episode seeds' order and in reports).
        controller: ``cgt`` (the paper's game-theoretic controller, with ``r_r``) or ``mg``
            (plain mass-damper, no pull towards the reference).
        r_r: The CGT's robot effort weight R_r (1/N^2) on both axes; the paper's 5e-4 gives
            a pull of 89 N/m + 8.5 N s/m, 5e-5 gives 312 N/m + 27 N s/m (the real robot of
            davide's trials pulled with ~309 N/m). Only read for ``cgt``.
        M: Admittance inertia (kg) on both axes.
        C: Admittance damping (N s/m) on both axes.
        force_lead_s: How far the logged force leads the logged motion (s): the episode's
            force column at t holds the force of t + lead (the last samples are dropped).
            Adriano's logs fit ``u_h(t - 0.12..0.16 s) = 60 xd(t)`` best (R^2 0.6-0.7,
            against 0.55 without a lag), as if his force topic were stamped that much
            late; 0 leaves the episode as simulated.
    """

    name: str
    controller: str = "cgt"
    r_r: float = 5e-4
    M: float = PAPER_MASS
    C: float = PAPER_DAMPING
    force_lead_s: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"SimRobot.name must be a non-empty string, got {self.name!r}")
        if self.controller not in SIM_CONTROLLERS:
            raise ValueError(
                f"SimRobot {self.name!r}: controller must be one of {list(SIM_CONTROLLERS)}, "
                f"got {self.controller!r}"
            )
        for attr in ("r_r", "M", "C"):
            v = getattr(self, attr)
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not np.isfinite(v)
                or v <= 0
            ):
                raise ValueError(
                    f"SimRobot {self.name!r}: {attr} must be a positive number, got {v!r}"
                )
        lead = self.force_lead_s
        if isinstance(lead, bool) or not isinstance(lead, int | float) or not 0 <= lead < 1:
            raise ValueError(
                f"SimRobot {self.name!r}: force_lead_s must be in [0, 1) s, got {lead!r}"
            )

    def sim_kwargs(self) -> dict[str, Any]:
        """``controller``, ``controller_config`` and ``impedance`` for :class:`SimConfig`."""
        impedance = ImpedanceParams(M=[self.M, self.M], C=[self.C, self.C])
        config = CGTConfig(R_r=[self.r_r, self.r_r]) if self.controller == "cgt" else None
        return {"controller": self.controller, "controller_config": config, "impedance": impedance}

    def log(self, episode: Episode) -> Episode:
        """The episode as this robot's logs would show it (see ``force_lead_s``)."""
        lead = int(round(self.force_lead_s / float(np.median(np.diff(episode.t)))))
        if lead == 0:
            return episode
        n = len(episode) - lead
        if n < 2:
            raise ValueError(
                f"episode {episode.meta.episode_id!r} ({len(episode)} samples) is shorter than "
                f"the force lead of robot {self.name!r} ({lead} samples)"
            )
        return replace(episode.slice(0, n), u_h=episode.u_h[lead:].copy())


@dataclass(frozen=True)
class RobotRanges:
    """Ranges robots are drawn from for domain randomisation (:func:`random_robots`).

    Every draw is independent: the controller (``mg``, a plain mass-damper, with
    probability ``mg_fraction``, else the CGT), the CGT's effort weight R_r (log-uniform;
    3e-5 pulls with ~405 N/m, 3e-3 with ~26 N/m), the admittance inertia and damping
    (log-uniform), and, with probability ``lead_fraction``, a force logged early by a
    uniform lead (adriano's logs look like that, by 0.12-0.16 s).
    """

    r_r: tuple[float, float] = (3e-5, 3e-3)
    M: tuple[float, float] = (2.0, 12.0)
    C: tuple[float, float] = (40.0, 130.0)
    mg_fraction: float = 1.0 / 3.0
    lead_fraction: float = 0.3
    lead_s: tuple[float, float] = (0.04, 0.16)

    def __post_init__(self) -> None:
        for name in ("r_r", "M", "C", "lead_s"):
            lo, hi = getattr(self, name)
            if not (np.isfinite(lo) and np.isfinite(hi) and 0 <= lo <= hi):
                raise ValueError(
                    f"RobotRanges.{name} must be (low, high) with 0 <= low <= high, "
                    f"got {(lo, hi)!r}"
                )
            if name != "lead_s" and lo <= 0:
                raise ValueError(f"RobotRanges.{name} must be positive, got {(lo, hi)!r}")
        for name in ("mg_fraction", "lead_fraction"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"RobotRanges.{name} must be in [0, 1], got {v!r}")
        if self.lead_s[1] >= 1.0:
            raise ValueError(f"RobotRanges.lead_s must stay below 1 s, got {self.lead_s!r}")


def random_robots(
    n: int, seed: int = 0, ranges: RobotRanges | None = None, *, prefix: str = "rand"
) -> tuple[SimRobot, ...]:
    """``n`` robots drawn from ``ranges`` (domain randomisation), reproducible by ``seed``.

    The values are rounded (M, C to 0.01, the lead to 1 ms) so that the robots print and
    round-trip through JSON cleanly. Names are ``<prefix>-00``, ``<prefix>-01``, ...
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"random_robots: n must be an integer >= 1, got {n!r}")
    r = ranges if ranges is not None else RobotRanges()
    rng = np.random.default_rng(seed)

    def log_uniform(lo_hi: tuple[float, float]) -> float:
        return float(np.exp(rng.uniform(np.log(lo_hi[0]), np.log(lo_hi[1]))))

    out = []
    for i in range(n):
        # fixed order of draws per robot, whatever the controller, so robot i does not
        # depend on the ranges' fractions of robots before it
        u_ctrl, r_r, m, c, u_lead = (
            rng.random(),
            log_uniform(r.r_r),
            log_uniform(r.M),
            log_uniform(r.C),
            rng.random(),
        )
        lead = float(rng.uniform(*r.lead_s))
        out.append(
            SimRobot(
                f"{prefix}-{i:02d}",
                "mg" if u_ctrl < r.mg_fraction else "cgt",
                r_r=float(f"{r_r:.3g}"),
                M=round(m, 2),
                C=round(c, 2),
                force_lead_s=round(lead, 3) if u_lead < r.lead_fraction else 0.0,
            )
        )
    return tuple(out)


def simulate_on_robots(
    config: SimConfig,
    robots: Sequence[SimRobot],
    predictor: Predictor | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> list[Episode]:
    """Simulate one episode of ``config`` on each robot, as that robot's log would show it.

    Episode i is seeded ``config.seed * 1000 + i``, runs the robot's own impedance model and
    controller (:meth:`SimRobot.sim_kwargs`) and is returned through :meth:`SimRobot.log`.
    """
    configs = [
        replace(config, episodes=1, seed=config.seed * 1000 + i, **r.sim_kwargs())
        for i, r in enumerate(robots)
    ]
    sims = simulate_many(configs, predictor, progress=progress)
    return [r.log(ep) for r, ep in zip(robots, sims, strict=True)]
