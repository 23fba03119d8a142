"""The checks of a config's numeric fields, written once (and so worded once).

Every frozen config validates its fields in ``__post_init__`` with an error that quotes the
bad value and says what is allowed; the two checks most of them need live here, so that a
positive number or a bounded integer is refused in the same words everywhere.
"""

from __future__ import annotations

import math


def positive_number(where: str, value: object, unit: str = "") -> float:
    """``value`` as a float, if it is a finite number > 0 (a bool is not a number here).

    Args:
        where: How the error names the field (``ridge.alpha``, ``EffortGuardConfig.max_force_n``).
        value: The field's value.
        unit: Its unit, quoted in the error (``N``, ``Ns/m``; empty: none).

    Raises:
        ValueError: ``{where} must be positive (a finite number[, unit]), got {value!r}``.
    """
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not math.isfinite(value)
        or value <= 0
    ):
        of = f", {unit}" if unit else ""
        raise ValueError(f"{where} must be positive (a finite number{of}), got {value!r}")
    return float(value)


def integer_in(where: str, value: object, low: int, high: int | None = None) -> int:
    """``value``, if it is an integer in ``[low, high]`` (``high`` None: no upper bound).

    Raises:
        ValueError: ``{where} must be an integer >= {low}`` (or ``from {low} to {high}``),
            quoting ``value``; a bool is not an integer here.
    """
    if (
        isinstance(value, bool)
        or not isinstance(value, int)
        or value < low
        or (high is not None and value > high)
    ):
        span = f">= {low}" if high is None else f"from {low} to {high:,}"
        raise ValueError(f"{where} must be an integer {span}, got {value!r}")
    return value
