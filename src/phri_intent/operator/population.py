"""Simulated people kept aside: drawn, not hand-written, so no threshold is set on them.

The built-in subjects (:data:`phri_intent.operator.SUBJECTS`) are the people every default
of the project was chosen on. A protocol that claims to generalise runs, beside them,
people drawn at random from the box the built-in subjects span: each numeric parameter
uniform between its smallest and largest built-in value, the detour style one of theirs.
A seed names the draw, so a record can say which people it ran and anyone can draw them
again; a different seed is a different, equally plausible population.
"""

from __future__ import annotations

from dataclasses import fields, replace
from typing import Any

import numpy as np

from phri_intent.operator.subjects import SUBJECTS, SubjectProfile

#: Prefix of a drawn person's name: ``aside-<seed>-<index>``.
PREFIX = "aside"


def draw_people(n: int, seed: int) -> list[SubjectProfile]:
    """``n`` people drawn from the box of the built-in subjects' parameters.

    Args:
        n: How many, >= 1.
        seed: The draw's seed (>= 0); the same seed gives the same people.

    Returns:
        Profiles named ``aside-<seed>-<i>``, i = 0..n-1.

    Raises:
        ValueError: ``n`` < 1 or ``seed`` < 0, or not integers.
    """
    for nm, v, lo in (("n", n, 1), ("seed", seed, 0)):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ValueError(f"draw_people: {nm} must be an integer >= {lo}, got {v!r}")
    built = list(SUBJECTS.values())
    rng = np.random.default_rng([seed, 0x5EED])
    numeric = [
        f.name
        for f in fields(SubjectProfile)
        if all(isinstance(getattr(p, f.name), float) for p in built)
    ]
    styles = sorted({p.detour_style for p in built})
    people = []
    for i in range(n):
        values: dict[str, Any] = {}
        for name in numeric:
            vs = [float(getattr(p, name)) for p in built]
            values[name] = float(rng.uniform(min(vs), max(vs)))
        values["detour_style"] = styles[int(rng.integers(len(styles)))]
        people.append(
            replace(
                built[0],
                name=f"{PREFIX}-{seed}-{i}",
                description=f"drawn from the built-in subjects' box (seed {seed}, #{i})",
                **values,
            )
        )
    return people


def is_drawn(name: str) -> bool:
    """Whether ``name`` is a drawn person's (``aside-<seed>-<index>``)."""
    parts = name.split("-")
    return len(parts) == 3 and parts[0] == PREFIX and all(p.isdigit() for p in parts[1:])


def person(name: str) -> SubjectProfile:
    """The drawn person of a name ``aside-<seed>-<index>`` (drawn again from its seed)."""
    if not is_drawn(name):
        raise ValueError(f"{name!r} is not a drawn person's name (aside-<seed>-<index>)")
    _, seed, i = name.split("-")
    return draw_people(int(i) + 1, int(seed))[int(i)]
