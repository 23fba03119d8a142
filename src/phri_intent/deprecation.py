"""Renamed keyword arguments: the old name still works, with a DeprecationWarning.

The one helper behind every renamed argument (``train_eps`` -> ``train_episodes``,
``config`` -> ``model_config``, ...), so that old calls keep working while they are
told the new name, and a call that gives both names is refused rather than one silently
dropped. Listed in docs/extending.md ("Where names moved").
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable
from typing import ParamSpec, TypeVar

P = ParamSpec("P")
R = TypeVar("R")


def renamed_keywords(**renames: str) -> Callable[[Callable[P, R]], Callable[P, R]]:
    """Decorate a function whose keyword arguments ``old=new`` were renamed.

    Args:
        renames: ``old_name="new_name"`` for every renamed argument.

    Returns:
        The decorator: the function takes ``old_name=`` as ``new_name=`` with a
        DeprecationWarning naming both.

    Raises:
        TypeError: (from the decorated function) both the old and the new name given.
    """

    def decorate(func: Callable[P, R]) -> Callable[P, R]:
        where = func.__qualname__

        @functools.wraps(func)
        def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
            for old, new in renames.items():
                if old not in kwargs:
                    continue
                if new in kwargs:
                    raise TypeError(f"{where}() got both {old}= (deprecated) and {new}=")
                warnings.warn(
                    f"{where}({old}=...) is deprecated; use {new}=",
                    DeprecationWarning,
                    stacklevel=2,
                )
                kwargs[new] = kwargs.pop(old)
            return func(*args, **kwargs)

        return wrapper

    return decorate
