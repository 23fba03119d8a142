"""Sim-to-real transfer: pre-train on simulated operators, fine-tune to a real person.

The procedure (issue "Experiments", item 2), one module per step:

1. :mod:`.base`: simulate a base dataset (:func:`simulate_base`): the training
   trajectories (linear, curved, sine), several simulated subjects, and many robots
   (:class:`~phri_intent.sim.robots.SimRobot`) drawn at random (domain randomisation,
   :func:`~phri_intent.sim.robots.random_robots`): CGT or plain mass-damper, inertia,
   damping, pull and a force logged early, over ranges that span the paper's robot and both
   real ones (davide's pulled with ~310 N/m, adriano's barely pulled and logged his force
   ~0.13 s early; ``docs/calibration.md``). Half of the batches' subjects move
   intermittently, in stop-and-go bursts, as adriano does, and three quarters of the
   batches have a wide obstacle (0.05-0.4 m half-width), whose detours take the person as
   far off the reference as adriano goes (operator randomisation). Then pre-train the
   window LSTM+FC on it (:func:`pretrain`).
2. :mod:`.folds`: for each real person and each of their trials held out in turn
   (leave-one-trial-out inside the person, :func:`run_fold`), compare on the held-out
   trial the rows of :mod:`.recipes`: the pre-trained model fine-tuned on the person's
   other trials (LSTM frozen, FC only; the paper's transfer learning), the same model
   with every layer fine-tuned, the same architecture trained on those real trials only,
   the pre-trained model as is, and constant velocity.
3. Beyond the paper: a task memory (:mod:`phri_intent.predict.memory`) of the person's
   training trials added to the fine-tuned model, to the real-only model and to constant
   velocity (``+mem`` rows), so that the memory is compared on equal terms.
4. Beyond the paper: simulated twins of the person's training trials (:mod:`.twins`,
   :func:`simulate_twins`; the ``sim+twin`` row), fine-tuned on with every layer.
5. :mod:`.summary` and :mod:`.protocol`: the summaries and the protocols the benches run
   (:func:`run_sim_to_real`, :func:`run_twin_pairs`); :mod:`.config` holds the settings,
   one frozen config per concern.

Model selection never sees the held-out trial: every learned row keeps the epoch with the
lowest e_RMS on a validation split *inside the training trials*, and the normaliser is the
base model's (fine-tuning) or is fitted on the training split (from scratch).
"""

from phri_intent.experiment.protocols.sim_to_real.base import (
    load_base,
    pretrain,
    scale_episode,
    simulate_base,
)
from phri_intent.experiment.protocols.sim_to_real.config import (
    FLAT_KEYS,
    FoldConfig,
    MemoryConfig,
    PretrainConfig,
    ScheduleConfig,
    SimDataConfig,
    SimToRealConfig,
    TwinConfig,
)
from phri_intent.experiment.protocols.sim_to_real.folds import (
    FoldResult,
    fold_record,
    person_folds,
    run_fold,
)
from phri_intent.experiment.protocols.sim_to_real.protocol import (
    TWIN_PAIR_ROWS,
    run_sim_to_real,
    run_twin_pairs,
)
from phri_intent.experiment.protocols.sim_to_real.recipes import (
    BASELINE_ROWS,
    MEMORY_ROWS,
    ROWS,
    Recipe,
    fit_learned_rows,
    fit_recipe,
    fit_task_memory,
    recipes,
)
from phri_intent.experiment.protocols.sim_to_real.robot_sets import (
    LAGGED_ROBOTS,
    MIXED_ROBOTS,
    PAPER_ROBOTS,
    RANDOM_ROBOTS,
    ROBOT_SETS,
)
from phri_intent.experiment.protocols.sim_to_real.summary import GAINS, WINS, summarize
from phri_intent.experiment.protocols.sim_to_real.twins import mean_force, simulate_twins
from phri_intent.sim.robots import SIM_CONTROLLERS, RobotRanges, SimRobot, random_robots

__all__ = [
    "BASELINE_ROWS",
    "FLAT_KEYS",
    "GAINS",
    "LAGGED_ROBOTS",
    "MEMORY_ROWS",
    "MIXED_ROBOTS",
    "PAPER_ROBOTS",
    "RANDOM_ROBOTS",
    "ROBOT_SETS",
    "ROWS",
    "SIM_CONTROLLERS",
    "TWIN_PAIR_ROWS",
    "WINS",
    "ScheduleConfig",
    "FoldConfig",
    "FoldResult",
    "MemoryConfig",
    "PretrainConfig",
    "Recipe",
    "RobotRanges",
    "SimDataConfig",
    "SimRobot",
    "SimToRealConfig",
    "TwinConfig",
    "fit_learned_rows",
    "fit_recipe",
    "fit_task_memory",
    "fold_record",
    "load_base",
    "mean_force",
    "person_folds",
    "pretrain",
    "random_robots",
    "recipes",
    "run_fold",
    "run_sim_to_real",
    "run_twin_pairs",
    "scale_episode",
    "simulate_base",
    "simulate_twins",
    "summarize",
]
