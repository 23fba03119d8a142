"""Progress and the time profile of a long run: what a stage does, how far, and what it cost.

Computing never prints: the library reports through a :class:`Hooks` object, which holds

- ``on_stage(stage, message)``: one line of what is being done (the CLI prints it);
- ``bar(desc, total, unit)``: a :class:`Bar` for a measurable task (simulated steps of a
  collection, epochs of a training), updated with the absolute count done; the CLI shows it
  as a tqdm bar with the time left, or as a line every few seconds in a log;
- a :class:`PartTimer` that adds up wall and process CPU time per part (``simulate``,
  ``train``, ``evaluate``, ...), so that ``results.json`` says where the time went and how
  many cores each part used (CPU time / wall time).

:meth:`Hooks.part` does all three for one task: ``with hooks.part("train", "training M0",
12, "epoch") as tick: ... tick(epoch)``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Protocol

#: Callback for progress: (stage, message). Library code never prints.
StageCallback = Callable[[str, str], None]

#: The parts a run's time is split into (``results.json``'s ``profile.parts``).
PARTS: tuple[str, ...] = ("simulate", "train", "evaluate", "controllers", "report")


def _noop(stage: str, message: str) -> None:
    del stage, message


class Bar(Protocol):
    """One task's progress: ``update(done)`` with the absolute count, ``close()`` at the end."""

    def update(self, done: int, total: int | None = None) -> None:
        """``done`` units are finished (of ``total``, if it is now known better)."""

    def close(self) -> None:
        """The task is over (finished or abandoned)."""


#: ``tick(done, total=None)``: a bar's update.
Tick = Callable[..., None]

#: Makes a :class:`Bar`: (description, total units, unit name).
BarFactory = Callable[[str, int, str], Bar]


class NullBar:
    """A bar that shows nothing."""

    def update(self, done: int, total: int | None = None) -> None:
        """Ignored."""
        del done, total

    def close(self) -> None:
        """Ignored."""


def null_bar(desc: str, total: int, unit: str) -> Bar:
    """A :class:`BarFactory` that shows nothing."""
    del desc, total, unit
    return NullBar()


def _cpu_s() -> float:
    """CPU time of this process, every thread (s)."""
    return time.process_time()


@dataclass
class PartTimer:
    """Wall and CPU seconds added up per part.

    Attributes:
        wall_s: Part name -> wall seconds.
        cpu_s: Part name -> process CPU seconds (every thread of this process).
    """

    wall_s: dict[str, float] = field(default_factory=dict)
    cpu_s: dict[str, float] = field(default_factory=dict)

    @contextmanager
    def time(self, part: str) -> Iterator[None]:
        """Add the wall and CPU time of the ``with`` block to ``part``."""
        w0, c0 = time.perf_counter(), _cpu_s()
        try:
            yield
        finally:
            self.add(part, time.perf_counter() - w0, _cpu_s() - c0)

    def add(self, part: str, wall_s: float, cpu_s: float) -> None:
        """Add seconds to ``part``."""
        self.wall_s[part] = self.wall_s.get(part, 0.0) + float(wall_s)
        self.cpu_s[part] = self.cpu_s.get(part, 0.0) + float(cpu_s)

    def merge(self, other: dict[str, Any]) -> None:
        """Add a :meth:`to_dict` of another timer (e.g. a stage run in another process)."""
        for part, v in other.items():
            self.add(part, v["wall_s"], v["cpu_s"])

    def to_dict(self) -> dict[str, dict[str, float]]:
        """Part -> ``{"wall_s", "cpu_s", "cores"}`` (cores = CPU / wall)."""
        return {
            p: {
                "wall_s": self.wall_s[p],
                "cpu_s": self.cpu_s[p],
                "cores": self.cpu_s[p] / self.wall_s[p] if self.wall_s[p] > 0 else 0.0,
            }
            for p in self.wall_s
        }


@dataclass
class Hooks:
    """What a long computation reports through (see the module docstring).

    Attributes:
        on_stage: (stage, message) lines.
        bar: Makes a progress bar.
        timer: Wall and CPU time per part.
    """

    on_stage: StageCallback = _noop
    bar: BarFactory = null_bar
    timer: PartTimer = field(default_factory=PartTimer)

    @contextmanager
    def part(self, part: str, desc: str, total: int, unit: str) -> Iterator[Tick]:
        """Time the block as ``part`` and show a bar; yields ``tick(done, total=None)``.

        ``tick`` fits a collection's ``progress(done, total)`` callback and a training's
        epoch count alike.

        The bar is closed at the end of the block, also when it raises.
        """
        bar = self.bar(desc, max(int(total), 1), unit)
        try:
            with self.timer.time(part):
                yield bar.update
        finally:
            bar.close()


def hooks_from(on_stage: StageCallback | None = None, hooks: Hooks | None = None) -> Hooks:
    """``hooks`` as given, or new hooks printing through ``on_stage`` (or nothing)."""
    if hooks is not None:
        return hooks
    return Hooks(on_stage=on_stage or _noop)
