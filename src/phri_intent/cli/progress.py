"""What a long command shows while it runs: stage lines, bars with the time left, heartbeats.

:class:`Reporter` makes the library's :class:`~phri_intent.experiment.paper.progress.Hooks`: on a
terminal every task is a tqdm bar (elapsed and time left); in a log that is not a terminal
each task prints a line with its count, elapsed time and time left whenever
``interval_s`` has passed, and a heartbeat thread prints one at least every ``interval_s``
even while a single step (an epoch, a simulated batch) takes longer, so that a log is never
silent for longer than that.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import IO, Any

from tqdm import tqdm

#: Seconds between two lines in a log that is not a terminal (the issue asks for <= 15).
LOG_INTERVAL_S = 10.0


def _clock() -> str:
    return time.strftime("%H:%M:%S")


def _duration(s: float) -> str:
    s = max(0.0, s)
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


class _LineBar:
    """A task shown as lines in a log: count, elapsed and time left."""

    def __init__(self, reporter: Reporter, desc: str, total: int, unit: str):
        self.reporter, self.desc, self.total, self.unit = reporter, desc, total, unit
        self.done = 0
        self.t0 = time.monotonic()
        self.last = 0.0

    def line(self) -> str:
        el = time.monotonic() - self.t0
        left = ""
        if 0 < self.done < self.total:
            left = f", ~{_duration(el * (self.total - self.done) / self.done)} left"
        return (
            f"[{_clock()}]   {self.desc}: {self.done}/{self.total} {self.unit}(s), "
            f"{_duration(el)} elapsed{left}"
        )

    def update(self, done: int, total: int | None = None) -> None:
        if total is not None and total > 0:
            self.total = int(total)
        self.done = int(done)
        if time.monotonic() - self.last >= self.reporter.interval_s:
            self.reporter.emit(self.line())
            self.last = time.monotonic()

    def close(self) -> None:
        self.reporter.closed(self)
        self.reporter.emit(
            f"[{_clock()}]   {self.desc}: done, {_duration(time.monotonic() - self.t0)}"
        )


class _TqdmBar:
    """A task shown as a tqdm bar on a terminal."""

    def __init__(self, reporter: Reporter, desc: str, total: int, unit: str):
        self.reporter = reporter
        self.bar = tqdm(
            total=total, desc=desc, unit=unit, file=reporter.stream, leave=False, dynamic_ncols=True
        )

    def line(self) -> str:
        return ""

    def update(self, done: int, total: int | None = None) -> None:
        if total is not None and total > 0 and total != self.bar.total:
            self.bar.total = int(total)
        self.bar.update(int(done) - self.bar.n)

    def close(self) -> None:
        self.reporter.closed(self)
        self.bar.close()


class Reporter:
    """Stage lines and task bars on ``stream`` (a terminal: tqdm; a log: timed lines).

    Args:
        stream: Where to write (default stderr).
        tty: Force the terminal mode on or off (default: ``stream.isatty()``).
        interval_s: Longest silence in a log (s).
    """

    def __init__(
        self,
        stream: IO[str] | None = None,
        *,
        tty: bool | None = None,
        interval_s: float = LOG_INTERVAL_S,
    ):
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.interval_s = float(interval_s)
        self._lock = threading.Lock()
        self._open: list[Any] = []
        self._last_emit = time.monotonic()
        self._stage = ""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def emit(self, text: str) -> None:
        """Write one line (through tqdm on a terminal, so bars stay whole)."""
        with self._lock:
            if self.tty:
                tqdm.write(text, file=self.stream)
            else:
                print(text, file=self.stream, flush=True)
            self._last_emit = time.monotonic()

    def on_stage(self, stage: str, message: str) -> None:
        """A stage line (the library's ``on_stage``)."""
        self._stage = f"{stage} {message}"
        self.emit(f"[{_clock()}] {stage:<11} {message}")

    def bar(self, desc: str, total: int, unit: str) -> Any:
        """A task's bar (the library's ``BarFactory``)."""
        b = (_TqdmBar if self.tty else _LineBar)(self, desc, total, unit)
        with self._lock:
            self._open.append(b)
        return b

    def closed(self, bar: Any) -> None:
        """Forget a closed bar."""
        with self._lock:
            if bar in self._open:
                self._open.remove(bar)

    def hooks(self) -> Any:
        """The library's hooks, reporting here."""
        from phri_intent.experiment.paper.progress import Hooks

        return Hooks(on_stage=self.on_stage, bar=self.bar)

    def _beat(self) -> None:
        while not self._stop.wait(min(1.0, self.interval_s / 4)):
            if time.monotonic() - self._last_emit < self.interval_s:
                continue
            with self._lock:
                bar = self._open[-1] if self._open else None
            text = bar.line() if bar is not None else ""
            self.emit(text or f"[{_clock()}]   still working: {self._stage}")
            if bar is not None and hasattr(bar, "last"):
                bar.last = time.monotonic()

    def __enter__(self) -> Reporter:
        if not self.tty:
            self._thread = threading.Thread(target=self._beat, name="heartbeat", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
