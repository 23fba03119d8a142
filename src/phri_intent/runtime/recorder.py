"""The server's recorder: every accepted sample and the forecast sent back, kept as a dataset.

Each episode (ended by a RESET request or by the server stopping) is written as a project
dataset (:func:`phri_intent.data.storage.save_dataset`, atomic) so a session on the real
robot becomes the next iteration's D_k; the layout on disk is described in
:mod:`phri_intent.runtime.server`. With ``flush_every`` > 0 the episode in progress is also
written every that many samples (by a background thread, so the control loop does not wait
on the disk).
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from phri_intent.data import storage
from phri_intent.data.episode import Episode, EpisodeMeta
from phri_intent.runtime.online import Forecast
from phri_intent.runtime.protocol import ServeError

log = logging.getLogger(__name__)


def check_record_dir(record_dir: str | Path) -> Path:
    """Refuse a record folder that is a file or already holds a session's data.

    Hidden entries do not count: the temporaries a killed earlier server left in it (see
    :func:`phri_intent.data.storage.clean_stale`) are removed here.

    Raises:
        ServeError: ``record_dir`` is a file, or holds visible entries.
    """
    root = Path(record_dir)
    if root.is_dir():
        storage.clean_stale(root / "dataset")
    if root.exists() and not root.is_dir():
        raise ServeError(f"record folder {root}: is a file; expected a new folder")
    if root.is_dir():
        visible = sorted(p.name for p in root.iterdir() if not p.name.startswith("."))
        if visible:
            raise ServeError(
                f"record folder {root}: already holds {visible}; choose a new folder for "
                "this session (recordings are never overwritten)"
            )
    return root


@dataclass
class _EpisodeLog:
    t: list[float]
    samples: list[np.ndarray]  # (4*dof,) each
    horizon: list[np.ndarray]  # (N, dof) each
    fallback: list[bool]
    dropped: int = 0


class Recorder:
    """Keeps what the server received and sent, and writes it as a dataset.

    Args:
        record_dir: Session folder; ``record_dir/dataset`` must not hold a dataset yet.
        dof: Degrees of freedom of the samples.
        reference_index: Index of the reference point in the horizon (stored alongside).
        session: Prefix of the episode ids (default: the UTC start time).
        extra_meta: JSON data stored in the dataset's metadata ``extra``.
        flush_every: Also write the episode in progress every this many samples
            (0: only on reset and close).

    Raises:
        ServeError: ``record_dir`` is a file or already holds a session's data (never
            overwritten); see :func:`check_record_dir`.
    """

    def __init__(
        self,
        record_dir: str | Path,
        *,
        dof: int,
        reference_index: int,
        session: str | None = None,
        extra_meta: dict[str, Any] | None = None,
        flush_every: int = 0,
    ) -> None:
        self._storage = storage
        self.root = Path(record_dir)
        self.dataset_dir = self.root / "dataset"
        self.forecast_dir = self.dataset_dir / "forecasts"
        check_record_dir(self.root)
        if flush_every < 0:
            raise ValueError(f"flush_every must be >= 0 samples, got {flush_every}")
        self.dof = dof
        self.reference_index = reference_index
        self.session = session or time.strftime("session-%Y%m%dT%H%M%SZ", time.gmtime())
        self.extra_meta = dict(extra_meta or {})
        self.flush_every = flush_every
        self.finished: list[Episode] = []
        self._finished_fc: dict[str, dict[str, np.ndarray]] = {}  # episode id -> forecasts
        self._cur = self._new_log()
        self._frozen = self._new_log()  # what the background writer writes
        self._lock = threading.Lock()  # one writer at a time
        self._bg: threading.Thread | None = None
        self.write_errors: list[str] = []

    @staticmethod
    def _new_log() -> _EpisodeLog:
        return _EpisodeLog([], [], [], [])

    def _episode_id(self, index: int) -> str:
        return f"{self.session}-e{index:04d}"

    def add(self, t: float, sample: np.ndarray, forecast: Forecast) -> None:
        """Keep one accepted sample ``[x, xd, u_h, x_ref_r]`` and the forecast sent back."""
        c = self._cur
        c.t.append(float(t))
        c.samples.append(np.asarray(sample, dtype=np.float64).copy())
        c.horizon.append(forecast.horizon.copy())
        c.fallback.append(forecast.source == "fallback")
        if self.flush_every and len(c.t) % self.flush_every == 0:
            self._flush_background()

    def dropped(self) -> None:
        """Count a received sample that was not kept (non-finite)."""
        self._cur.dropped += 1

    def _snapshot(self) -> tuple[list[Episode], list[tuple[str, dict[str, np.ndarray]]]]:
        """The finished episodes plus the frozen copy of the one in progress.

        Built from shallow list copies, so it may run in the writer thread while the
        control loop appends.
        """
        eps = list(self.finished)
        extra: list[tuple[str, dict[str, np.ndarray]]] = []
        cur = self._build(self._frozen, len(eps))
        if cur is not None:
            eps.append(cur[0])
            extra.append((cur[0].meta.episode_id, cur[1]))
        return eps, extra

    def _build(self, c: _EpisodeLog, index: int) -> tuple[Episode, dict[str, np.ndarray]] | None:
        if len(c.t) < 2:
            return None  # an Episode needs >= 2 samples
        d = self.dof
        s = np.stack(c.samples)  # (T, 4d)
        nan = np.full((len(c.t), d), np.nan)
        eid = self._episode_id(index)
        ep = Episode(
            t=np.asarray(c.t),
            x=s[:, :d],
            xd=s[:, d : 2 * d],
            u_h=s[:, 2 * d : 3 * d],
            u_r=nan,
            x_ref_r=s[:, 3 * d :],
            x_ref_h=nan.copy(),
            meta=EpisodeMeta(
                eid,
                source="online",
                predictor=str(self.extra_meta.get("predictor", "unknown")),
                controller=str(self.extra_meta.get("controller", "unknown")),
            ),
        )
        hz = np.stack(c.horizon)
        fc = {
            "t": np.asarray(c.t),
            "horizon": hz,
            "reference": hz[:, self.reference_index],
            "fallback": np.asarray(c.fallback, dtype=bool),
            "dropped": np.asarray(c.dropped),
        }
        return ep, fc

    def _write(
        self, eps: list[Episode], forecasts: list[tuple[str, dict[str, np.ndarray]]]
    ) -> None:
        with self._lock:
            if not eps:
                return
            fc = {**self._finished_fc, **dict(forecasts)}
            attachments = {
                f"forecasts/{ep.meta.episode_id}.npz": fc[ep.meta.episode_id]
                for ep in eps
                if ep.meta.episode_id in fc
            }
            meta = {**self.extra_meta, "recorded_by": "phri-intent serve"}
            self._storage.save_dataset(
                eps, self.dataset_dir, overwrite=True, extra_meta=meta, attachments=attachments
            )

    def _flush_background(self) -> None:
        if self._bg is not None and self._bg.is_alive():
            return  # a write is still running; the next chunk will carry these samples
        c = self._cur
        # O(1)-ish on the control thread: copy list pointers only; stacking the arrays and
        # writing happen in the writer thread.
        self._frozen = _EpisodeLog(list(c.t), list(c.samples), list(c.horizon), list(c.fallback))
        self._frozen.dropped = c.dropped

        def run() -> None:
            try:
                self._write(*self._snapshot())
            except Exception as exc:  # keep serving; report on close
                self.write_errors.append(f"{type(exc).__name__}: {exc}")
                log.error("recording chunk write failed: %s", exc)

        self._bg = threading.Thread(target=run, name="phri-recorder", daemon=True)
        self._bg.start()

    def end_episode(self) -> Episode | None:
        """Close the episode in progress and write everything (synchronously).

        Returns:
            The episode written, or None when it had fewer than 2 samples (not kept).
        """
        if self._bg is not None:
            self._bg.join()
        built = self._build(self._cur, len(self.finished))
        self._cur = self._new_log()
        if built is None:
            return None
        ep, fc = built
        self.finished.append(ep)
        self._finished_fc[ep.meta.episode_id] = fc
        self._write(list(self.finished), [(ep.meta.episode_id, fc)])
        return ep

    def close(self) -> None:
        """End the episode in progress (written if it has >= 2 samples)."""
        self.end_episode()
