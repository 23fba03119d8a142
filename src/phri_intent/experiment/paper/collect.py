"""Data collection in the simulated closed loop: the 'record dataset D_k' step of Algorithm 1."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from phri_intent.data.episode import Episode
from phri_intent.predict.base import Predictor
from phri_intent.sim import SimConfig, simulate_many


@dataclass(frozen=True)
class Collection:
    """Episodes collected for one stage, split by role.

    Attributes:
        train: Episodes to train (or fine-tune) on.
        val: Episodes to pick the best epoch on.
        test: Episodes the model in the loop is scored on.
    """

    train: list[Episode]
    val: list[Episode]
    test: list[Episode]

    @property
    def robot_time_s(self) -> float:
        """Time a person spends recording the train and validation episodes (s)."""
        return float(sum(ep.duration for ep in self.train + self.val))

    def all(self) -> list[Episode]:
        """Every episode, train then val then test."""
        return self.train + self.val + self.test


def collect(
    *,
    trajectories: Sequence[str],
    subject: str | Sequence[str],
    controller: str,
    n_train: int,
    n_val: int,
    n_test: int,
    seed: int,
    predictor: Predictor | None,
    obj: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Collection:
    """Simulate ``n_train + n_val + n_test`` repetitions of each trajectory.

    Train, validation and test episodes get disjoint seeds, so they are different
    repetitions (new obstacle, new noise), never windows of one trial.

    Args:
        trajectories: Nominal trajectory names.
        subject: Simulated subject name, or several (their episodes are pooled; use
            :func:`collect_subjects` to keep them apart).
        controller: ``cgt``, ``imp`` or ``mg``.
        n_train: Training repetitions per trajectory.
        n_val: Validation repetitions per trajectory.
        n_test: Test repetitions per trajectory (0 allowed).
        seed: Base seed of this collection.
        predictor: The model in the loop (None: the CGT takes the nominal reference).
        obj: Co-carried object name, or None.
        progress: Called with (done, total) simulated steps, summed over trajectories.

    Returns:
        The collection.
    """
    subjects = [subject] if isinstance(subject, str) else list(subject)
    configs: list[SimConfig] = []
    roles: list[str] = []
    for si, subj in enumerate(subjects):
        for j, traj in enumerate(trajectories):
            for role, n, offset in (("train", n_train, 0), ("val", n_val, 1), ("test", n_test, 2)):
                if n == 0:
                    continue
                configs.append(
                    SimConfig(
                        trajectory=traj,
                        subject=subj,
                        controller=controller,
                        obj=obj,
                        episodes=n,
                        seed=seed * 1000 + si * 100 + j * 10 + offset,
                    )
                )
                roles.extend([role] * n)
    # One vectorised loop for every trajectory and role: one predictor call per step.
    episodes = simulate_many(configs, predictor, progress=progress)
    out: dict[str, list[Episode]] = {"train": [], "val": [], "test": []}
    for role, ep in zip(roles, episodes, strict=True):
        out[role].append(ep.with_meta(episode_id=f"{role}-{ep.meta.episode_id}"))
    return Collection(train=out["train"], val=out["val"], test=out["test"])


def split_by_subject(pooled: Collection, subjects: Sequence[str]) -> dict[str, Collection]:
    """Split a collection recorded for several subjects into one collection per subject."""
    return {
        s: Collection(
            train=[ep for ep in pooled.train if ep.meta.subject == s],
            val=[ep for ep in pooled.val if ep.meta.subject == s],
            test=[ep for ep in pooled.test if ep.meta.subject == s],
        )
        for s in subjects
    }
