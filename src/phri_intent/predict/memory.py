"""Task memory: a nearest-neighbour correction learnt from one person's own trials.

A person who repeats a task (the same path around the same obstacle) deviates from the
nominal plan at the same places. A model that sees only the last second of relative motion
cannot know where those places are; a memory of the person's earlier trials can. The
memory stores, for every window of the fitting trials, the state at the window's end
(position ``x_T`` and velocity ``xd_T`` scaled by ``tau`` seconds, so both are in metres)
and the fitted predictor's error over the next N steps there (measured future minus its
forecast). At run time it looks up the ``k`` stored states nearest the current one and adds
their mean error to the predictor's forecast, weighted by ``exp(-(d / radius)^2)``, ``d``
the RMS distance to those neighbours: far from anything it has seen (another path, another
part of the workspace) the correction fades to zero and the predictor is left as it is.

It is fitted in seconds, without gradient steps, on the same few trials as fine-tuning, and
works over any :class:`~phri_intent.predict.base.Predictor` (learned or baseline). It is not
part of the paper.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np
from scipy.spatial import cKDTree

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout
from phri_intent.data.storage.paths import atomic_write
from phri_intent.data.windows import make_windows
from phri_intent.predict.base import Predictor, for_episode, is_streaming
from phri_intent.predict.evaluate import evaluate

#: Format tag of saved memories.
FORMAT = "phri-intent-task-memory/1"


def state_keys(samples: np.ndarray, layout: FeatureLayout, tau: float) -> np.ndarray:
    """(B, 4*dof) current samples -> (B, 2*dof) keys ``[x_T, tau * xd_T]`` (m)."""
    return np.concatenate(
        [samples[:, layout.group("x")], tau * samples[:, layout.group("xd")]], axis=1
    ).astype(np.float64)


@dataclass(frozen=True)
class TaskMemory:
    """Stored states and the predictor's errors there.

    Attributes:
        layout: Window layout of the predictor it was fitted on.
        keys: (M, 2*dof) stored states ``[x_T, tau * xd_T]`` (m).
        errors: (M, N, dof) measured future minus the predictor's forecast (m).
        k: Neighbours averaged per query.
        tau: Seconds that scale velocity into the key (m/s -> m).
        radius: Distance (m) at which the correction's weight falls to 1/e.
        predictor: Name of the predictor it was fitted on.
    """

    layout: FeatureLayout
    keys: np.ndarray
    errors: np.ndarray
    k: int = 20
    tau: float = 1.0
    radius: float = 0.05
    predictor: str = ""

    def __post_init__(self) -> None:
        d, n = self.layout.dof, self.layout.horizon
        if self.keys.ndim != 2 or self.keys.shape[1] != 2 * d:
            raise ValueError(f"memory keys: expected shape (M, {2 * d}), got {self.keys.shape}")
        if self.errors.shape != (len(self.keys), n, d):
            raise ValueError(
                f"memory errors: expected shape ({len(self.keys)}, {n}, {d}), "
                f"got {self.errors.shape}"
            )
        if len(self.keys) == 0:
            raise ValueError("memory holds no state: fit it on at least one window")
        if not (np.isfinite(self.keys).all() and np.isfinite(self.errors).all()):
            raise ValueError("memory keys/errors hold NaN or infinite values")
        if self.k < 1:
            raise ValueError(f"memory k must be >= 1, got {self.k}")
        if not (self.tau > 0 and self.radius > 0):
            raise ValueError(
                f"memory tau and radius must be positive, got {self.tau} and {self.radius}"
            )
        object.__setattr__(self, "_tree", cKDTree(self.keys))

    def __len__(self) -> int:
        return len(self.keys)

    @classmethod
    def fit(
        cls,
        predictor: Predictor,
        episodes: Sequence[Episode],
        *,
        stride: int = 2,
        k: int = 20,
        tau: float = 1.0,
        radius: float = 0.05,
    ) -> TaskMemory:
        """Store the predictor's errors over every ``stride``-th window of ``episodes``.

        Raises:
            ValueError: No episode, or no episode long enough for one window.
        """
        if not episodes:
            raise ValueError("TaskMemory.fit needs at least one episode")
        layout = predictor.layout
        w = make_windows(list(episodes), layout, stride=stride)
        if len(w) == 0:
            raise ValueError(
                f"no episode is long enough for a window of {layout.window} + {layout.horizon}"
                " samples"
            )
        # The errors of the predictor as evaluation runs it: specialised to each episode's
        # robot where it is episode-aware (:func:`~phri_intent.predict.base.for_episode`).
        own = [for_episode(predictor, ep) for ep in episodes]
        if all(p is predictor for p in own):
            pred = predictor.predict(w.features, w.ref_future)
        else:
            pred = np.empty(w.target.shape)
            for i, p in enumerate(own):
                rows = w.episode == i
                pred[rows] = p.predict(w.features[rows], w.ref_future[rows])
        return cls(
            layout=layout,
            keys=state_keys(w.features[:, -1, :], layout, tau),
            errors=np.asarray(w.target, dtype=np.float64) - pred,
            k=k,
            tau=tau,
            radius=radius,
            predictor=predictor.name,
        )

    def with_settings(self, *, k: int | None = None, radius: float | None = None) -> TaskMemory:
        """The same stored states with another ``k`` or ``radius`` (``tau`` is in the keys)."""
        return TaskMemory(
            self.layout,
            self.keys,
            self.errors,
            k=self.k if k is None else k,
            tau=self.tau,
            radius=self.radius if radius is None else radius,
            predictor=self.predictor,
        )

    def correction(self, features: np.ndarray) -> np.ndarray:
        """(B, k, 4*dof) windows -> (B, N, dof) correction to add to the forecast (m)."""
        features = np.asarray(features)
        if features.ndim != 3 or features.shape[2] != self.layout.n_features:
            raise ValueError(
                f"windows: expected shape (B, k, {self.layout.n_features}), got {features.shape}"
            )
        return self.correction_at(features[:, -1, :])

    def correction_at(self, samples: np.ndarray) -> np.ndarray:
        """(B, 4*dof) current samples -> (B, N, dof) correction (m); O(log M) per sample."""
        samples = np.asarray(samples)
        if samples.ndim != 2 or samples.shape[1] != self.layout.n_features:
            raise ValueError(
                f"samples: expected shape (B, {self.layout.n_features}), got {samples.shape}"
            )
        q = state_keys(samples, self.layout, self.tau)
        out = np.zeros((len(q), self.layout.horizon, self.layout.dof))
        ok = np.isfinite(q).all(axis=1)  # a non-finite state gets no correction
        if not ok.any():
            return out
        k = min(self.k, len(self))
        dist, idx = self._tree.query(q[ok], k=k)  # type: ignore[attr-defined]
        dist = dist.reshape(-1, k)
        idx = idx.reshape(-1, k)
        d = np.sqrt(np.mean(dist**2, axis=1))
        weight = np.exp(-((d / self.radius) ** 2))
        out[ok] = weight[:, None, None] * self.errors[idx].mean(axis=1)
        return out

    def save(self, path: Path | str) -> None:
        """Write the memory to ``path`` (``.npz``), atomically."""

        def write(fh: BinaryIO) -> None:
            np.savez(
                fh,
                format=np.array(FORMAT),
                layout=np.array(
                    [self.layout.window, self.layout.horizon, self.layout.dof, self.layout.dt]
                ),
                keys=self.keys,
                errors=self.errors,
                settings=np.array([self.k, self.tau, self.radius]),
                predictor=np.array(self.predictor),
            )

        atomic_write(path, write, what="task memory")

    @classmethod
    def load(cls, path: Path | str) -> TaskMemory:
        """Read a memory written by :meth:`save`.

        Raises:
            ValueError: Not a task memory, or a field is missing or malformed (the message
                names the file and the field).
        """
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {name: z[name] for name in z.files}
        except (OSError, ValueError, EOFError) as exc:
            raise ValueError(f"{path}: not a readable task memory (.npz): {exc}") from exc
        for name in ("format", "layout", "keys", "errors", "settings", "predictor"):
            if name not in data:
                raise ValueError(f"{path}: task memory lacks the field {name!r}")
        if str(data["format"]) != FORMAT:
            raise ValueError(
                f"{path}: field 'format' is {str(data['format'])!r}, expected {FORMAT!r}"
            )
        lay, st = data["layout"], data["settings"]
        if lay.shape != (4,) or st.shape != (3,):
            raise ValueError(
                f"{path}: fields 'layout' and 'settings' must hold 4 and 3 numbers, "
                f"got shapes {lay.shape} and {st.shape}"
            )
        layout = FeatureLayout(
            window=int(lay[0]), horizon=int(lay[1]), dof=int(lay[2]), dt=float(lay[3])
        )
        try:
            return cls(
                layout,
                data["keys"].astype(np.float64),
                data["errors"].astype(np.float64),
                k=int(st[0]),
                tau=float(st[1]),
                radius=float(st[2]),
                predictor=str(data["predictor"]),
            )
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from exc


#: Radii (m) :func:`cross_fit` chooses among by default (the first is the fallback).
RADII: tuple[float, ...] = (0.05, 0.02, 0.1, 0.2, 0.5)


def check_radii(radii: Sequence[float], where: str = "radii") -> tuple[float, ...]:
    """``radii`` as a tuple of floats.

    Raises:
        ValueError: No radius, or one that is not a positive finite number.
    """
    out = tuple(float(r) for r in radii)
    if not out or not all(np.isfinite(r) and r > 0 for r in out):
        raise ValueError(f"{where} must be positive numbers, got {list(out)}")
    return out


def cross_fit(
    predictor: Predictor,
    trials: Sequence[Episode],
    val_blocks: Sequence[Episode],
    *,
    radii: Sequence[float] = RADII,
    k: int = 40,
    tau: float = 1.0,
    stride: int = 2,
    val_stride: int = 8,
) -> tuple[TaskMemory, float]:
    """A memory of ``predictor`` over the whole ``trials``, its radius cross-fitted.

    For each trial, a memory of the *other* trials is scored (e_RMS at H = N) on that
    trial's validation blocks (``val_blocks`` whose id starts with ``<trial id>[``, as
    :func:`phri_intent.data.windows.split_validation` names them), which neither that
    memory nor, if it was trained on the pieces around them, the predictor has seen; the
    radius with the lowest mean score wins. The memory itself holds the whole trials: the
    blocks of repeated trials sit at the same phases of the same path, so a memory of the
    pieces alone would have a hole exactly there. With a single trial nothing can be
    cross-fitted: the first radius, and a NaN score.

    Returns:
        ``(memory, cross-fitted validation e_RMS at H = N (mm))``.

    Raises:
        ValueError: No trial, no radius, or a radius that is not positive.
    """
    radii = check_radii(radii)

    def fit(eps: Sequence[Episode]) -> TaskMemory:
        return TaskMemory.fit(predictor, eps, stride=stride, k=k, tau=tau, radius=radii[0])

    best, score = 0, float("nan")
    if len(trials) >= 2:
        n = predictor.layout.horizon
        per_radius = np.zeros(len(radii))
        for trial in trials:
            tid = trial.meta.episode_id
            blocks = [v for v in val_blocks if v.meta.episode_id.startswith(tid + "[")]
            if not blocks:
                raise ValueError(f"no validation block of trial {tid!r} among val_blocks")
            inner = fit([e for e in trials if e is not trial])
            for i, r in enumerate(radii):
                cand = MemoryPredictor(predictor, inner.with_settings(radius=r))
                res = evaluate(cand, blocks, horizons=(n,), stride=val_stride)
                per_radius[i] += res.e_rms(n)[0] / len(trials)
        best = int(np.argmin(per_radius))
        score = float(per_radius[best])
    return fit(trials).with_settings(radius=radii[best]), score


class MemoryPredictor:
    """A predictor whose forecast is corrected by a :class:`TaskMemory`.

    Attributes:
        name: ``<inner name>+memory``.
        layout: The inner predictor's layout.
        inner: The predictor whose forecast is corrected (was ``base``, a word kept for the
            rollout under a residual).
        memory: The correction.
    """

    def __init__(self, inner: Predictor, memory: TaskMemory) -> None:
        if memory.layout != inner.layout:
            raise ValueError(
                f"memory layout {memory.layout} does not match predictor {inner.name!r}'s "
                f"{inner.layout}"
            )
        self.inner = inner
        self.memory = memory
        self.name = f"{inner.name}+memory"
        self.layout = inner.layout

    @property
    def base(self) -> Predictor:
        """Deprecated name of :attr:`inner`."""
        warnings.warn(
            "MemoryPredictor.base is deprecated; use MemoryPredictor.inner",
            DeprecationWarning,
            stacklevel=2,
        )
        return self.inner

    def for_episode(self, ep: Episode) -> MemoryPredictor:
        """The inner predictor specialised to ``ep`` (its robot), with the same memory.

        Without it, a memory-wrapped impedance rollout would roll every episode out with
        the default robot instead of the one the episode was recorded with.
        """
        inner = for_episode(self.inner, ep)
        if inner is self.inner:
            return self
        out = type(self)(inner, self.memory)
        out.name = self.name
        return out

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        """Inner forecast plus the memory's correction (m)."""
        return self.inner.predict(features, ref_future) + self.memory.correction(features)


class StreamingMemoryPredictor(MemoryPredictor):
    """A :class:`MemoryPredictor` over a streaming predictor: ``reset`` / ``step`` too.

    The memory needs only the current sample, so a step stays O(1) in the window length.
    """

    def reset(self, batch: int = 1) -> None:
        """Start ``batch`` new episodes (the inner predictor's recurrent state)."""
        self.inner.reset(batch)  # type: ignore[attr-defined]

    def step(self, features_t: np.ndarray) -> np.ndarray:
        """Inner forecast for the current samples (B, 4*dof) plus the correction (m)."""
        out = self.inner.step(features_t)  # type: ignore[attr-defined]
        return np.asarray(out, dtype=np.float64) + self.memory.correction_at(features_t)


def check_fitted_on(memory: TaskMemory, predictor: Predictor, source: str = "memory") -> None:
    """Refuse a memory fitted on another predictor: its stored errors are that one's.

    Raises:
        ValueError: The names differ (the message names ``source``, e.g. the file).
    """
    if memory.predictor != predictor.name:
        raise ValueError(
            f"{source}: the memory was fitted on predictor {memory.predictor!r}, not on "
            f"{predictor.name!r}: its stored errors are that predictor's"
        )


def with_memory(base: Predictor, memory: TaskMemory) -> MemoryPredictor:
    """``base`` corrected by ``memory``; streaming when ``base`` is (``reset``/``step``)."""
    return (StreamingMemoryPredictor if is_streaming(base) else MemoryPredictor)(base, memory)


def fit_memory(
    predictor: Predictor,
    episodes: Sequence[Episode],
    *,
    blocks: Sequence[Episode] | None = None,
    radius: float | None = None,
    k: int,
    tau: float,
    stride: int,
) -> tuple[TaskMemory, float | None]:
    """Fit a task memory, choosing its radius where validation blocks are given.

    Args:
        predictor: The predictor whose errors are stored.
        episodes: The person's own trials.
        blocks: Validation blocks to cross-fit the radius on among :data:`RADII`; None: use
            ``radius``.
        radius: Radius (m) without ``blocks``; None: ``RADII[0]``.
        k: Neighbours averaged (as :meth:`TaskMemory.fit`).
        tau: Time scale of the state key (s, as :meth:`TaskMemory.fit`).
        stride: Step between the stored windows (samples).

    Returns:
        ``(memory, score)``: ``score`` is the cross-fitted e_RMS (mm) at the last horizon,
        None without ``blocks``.
    """
    if blocks is not None:
        memory, score = cross_fit(
            predictor, episodes, blocks, radii=RADII, k=k, tau=tau, stride=stride
        )
        return memory, score
    r = RADII[0] if radius is None else radius
    return TaskMemory.fit(predictor, episodes, stride=stride, k=k, tau=tau, radius=r), None
