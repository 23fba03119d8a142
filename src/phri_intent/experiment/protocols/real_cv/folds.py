"""The folds of the unseen-trials protocol: new path shape, new person, single trial.

Path shapes are told apart from the nominal reference alone (:func:`path_shapes`), so the
protocol runs on any user's folder of trials.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from phri_intent.data.episode import Episode

#: Fold kinds, in the order they are reported (what new data looks like first).
FOLD_KINDS: tuple[str, ...] = ("new-shape", "new-person", "trial")

#: Fold kinds whose validation scores choose the defaults (and whose figures lead).
HEADLINE_KINDS: tuple[str, ...] = ("new-shape", "new-person")

#: Two references closer than this (RMS over the path, m) are the same path shape.
SHAPE_TOLERANCE_M = 0.03


@dataclass(frozen=True)
class Fold:
    """One split of the real trials.

    Attributes:
        kind: ``new-shape``, ``new-person`` or ``trial``.
        name: Readable name, e.g. ``davide: shape 2 held out``.
        train: Trials a recipe may learn from.
        test: Trials it is scored on (never among ``train``).
    """

    kind: str
    name: str
    train: tuple[Episode, ...]
    test: tuple[Episode, ...]


def _path_points(ep: Episode, n: int = 64) -> np.ndarray:
    """(n, d) the reference path resampled by arc length (where it moves)."""
    ref = ep.x_ref_r
    seg = np.linalg.norm(np.diff(ref, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 1e-9:
        return np.repeat(ref[:1], n, axis=0)
    u = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(u, s, ref[:, i]) for i in range(ref.shape[1])], axis=1)


def path_shapes(trials: Sequence[Episode], tolerance: float = SHAPE_TOLERANCE_M) -> list[int]:
    """A shape label per trial: trials whose nominal paths coincide share one.

    Two paths are the same shape when, resampled by arc length, their RMS distance (either
    direction of travel) is below ``tolerance`` (m). Labels count from 0 in order of first
    appearance.
    """
    points = [_path_points(ep) for ep in trials]
    labels: list[int] = []
    reps: list[np.ndarray] = []
    for p in points:
        for i, r in enumerate(reps):
            d = min(
                float(np.sqrt(np.mean(np.sum((p - r) ** 2, axis=1)))),
                float(np.sqrt(np.mean(np.sum((p[::-1] - r) ** 2, axis=1)))),
            )
            if d < tolerance:
                labels.append(i)
                break
        else:
            labels.append(len(reps))
            reps.append(p)
    return labels


def make_folds(real: Sequence[Episode], kinds: Sequence[str] = FOLD_KINDS) -> list[Fold]:
    """The folds of each kind over real trials (``meta.subject`` names the person).

    Raises:
        ValueError: An unknown kind.
    """
    unknown = sorted(set(kinds) - set(FOLD_KINDS))
    if unknown:
        raise ValueError(f"unknown fold kind(s) {unknown}; allowed: {list(FOLD_KINDS)}")
    people: dict[str, list[Episode]] = {}
    for ep in real:
        people.setdefault(ep.meta.subject, []).append(ep)
    folds: list[Fold] = []
    if "new-shape" in kinds:
        for person, trials in people.items():
            shapes = path_shapes(trials)
            if len(set(shapes)) < 2:
                continue
            for s in sorted(set(shapes)):
                test = tuple(t for t, k in zip(trials, shapes, strict=True) if k == s)
                train = tuple(t for t, k in zip(trials, shapes, strict=True) if k != s)
                ids = ", ".join(t.meta.episode_id.split("/")[-1] for t in test)
                folds.append(Fold("new-shape", f"{person}: shape of {ids} held out", train, test))
    if "new-person" in kinds and len(people) >= 2:
        for person, trials in people.items():
            train = tuple(t for p, ts in people.items() if p != person for t in ts)
            folds.append(Fold("new-person", f"{person} held out", train, tuple(trials)))
    if "trial" in kinds:
        for trials in people.values():
            if len(trials) < 2:
                continue
            for t in trials:
                train = tuple(o for o in trials if o is not t)
                folds.append(Fold("trial", f"{t.meta.episode_id} held out", train, (t,)))
    return folds
