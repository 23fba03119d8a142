"""Scoring any predictor on episodes: e_RMS / e_MAX (eq. 14) per trial and across trials.

Each episode is one trial. For each horizon H the per-trial e_RMS (mean over its windows
of the per-window RMS error over the first H steps) and e_MAX (largest per-window RMS) are
computed, then summarised across trials as the paper's tables do (mean +- std). Errors are
taken against the measured future positions (eq. 14) and, where episodes carry it (the
simulator), also against the ground-truth intention ``x_ref_h``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from phri_intent.data.episode import Episode
from phri_intent.data.windows import make_windows
from phri_intent.metrics import HORIZONS, MM, mean_std, window_rms
from phri_intent.predict.base import Predictor, for_episode


@dataclass(frozen=True)
class TrialErrors:
    """Errors of one trial (episode), in mm.

    Attributes:
        episode_id: The episode's id.
        n_windows: Windows scored.
        e_rms_mm: ``{H: e_RMS}`` against the measured positions.
        e_max_mm: ``{H: e_MAX}`` against the measured positions.
        intent_e_rms_mm: ``{H: e_RMS}`` against the ground-truth intention, or None.
        intent_e_max_mm: ``{H: e_MAX}`` against the ground-truth intention, or None.
    """

    episode_id: str
    n_windows: int
    e_rms_mm: dict[int, float]
    e_max_mm: dict[int, float]
    intent_e_rms_mm: dict[int, float] | None = None
    intent_e_max_mm: dict[int, float] | None = None


@dataclass(frozen=True)
class EvalResult:
    """Scores of one predictor on a set of trials.

    Attributes:
        predictor: The predictor's name.
        horizons: Horizons H scored (samples).
        trials: Per-trial errors, in episode order.
        pooled_e_rms_mm: ``{H: e_RMS}`` over all windows of all trials pooled.
        pooled_e_max_mm: ``{H: e_MAX}`` over all windows of all trials pooled.
    """

    predictor: str
    horizons: tuple[int, ...]
    trials: list[TrialErrors] = field(default_factory=list)
    pooled_e_rms_mm: dict[int, float] = field(default_factory=dict)
    pooled_e_max_mm: dict[int, float] = field(default_factory=dict)

    @property
    def n_trials(self) -> int:
        """Number of trials scored."""
        return len(self.trials)

    @property
    def n_windows(self) -> int:
        """Number of windows scored, all trials together."""
        return sum(t.n_windows for t in self.trials)

    @property
    def has_intention(self) -> bool:
        """True when every trial was also scored against the ground-truth intention."""
        return bool(self.trials) and all(t.intent_e_rms_mm is not None for t in self.trials)

    def e_rms(self, horizon: int) -> tuple[float, float]:
        """(mean, std) across trials of the per-trial e_RMS at ``horizon`` (mm)."""
        return mean_std([t.e_rms_mm[horizon] for t in self.trials])

    def e_max(self, horizon: int) -> tuple[float, float]:
        """(mean, std) across trials of the per-trial e_MAX at ``horizon`` (mm)."""
        return mean_std([t.e_max_mm[horizon] for t in self.trials])

    def to_json_dict(self) -> dict[str, Any]:
        """The summary as plain JSON types.

        ``{"predictor", "n_trials", "n_windows", "horizons": {"5": {"e_rms_mm",
        "e_rms_std_mm", "e_max_mm", "e_max_std_mm"[, "intent_e_rms_mm",
        "intent_e_rms_std_mm", "intent_e_max_mm"]}, ...}}``: means and sample standard
        deviations across trials (mm); the ``intent_*`` keys only when every trial has a
        ground-truth intention.
        """
        hz: dict[str, dict[str, float]] = {}
        for h in self.horizons:
            m, s = self.e_rms(h)
            mx, sx = self.e_max(h)
            entry = {"e_rms_mm": m, "e_rms_std_mm": s, "e_max_mm": mx, "e_max_std_mm": sx}
            if self.has_intention:
                im, istd = mean_std([t.intent_e_rms_mm[h] for t in self.trials])  # type: ignore[index]
                imx, _ = mean_std([t.intent_e_max_mm[h] for t in self.trials])  # type: ignore[index]
                entry.update(
                    {"intent_e_rms_mm": im, "intent_e_rms_std_mm": istd, "intent_e_max_mm": imx}
                )
            hz[str(h)] = entry
        return {
            "predictor": self.predictor,
            "n_trials": self.n_trials,
            "n_windows": self.n_windows,
            "horizons": hz,
        }


def _check(predictor: Predictor, episodes: Sequence[Episode], horizons: Sequence[int]) -> None:
    if not episodes:
        raise ValueError("no episodes to evaluate")
    n = predictor.layout.horizon
    for h in horizons:
        if not 1 <= int(h) <= n:
            raise ValueError(f"horizon {h} outside 1..N = {n} of predictor {predictor.name!r}")


def predict_episodes(
    predictor: Predictor, episodes: Sequence[Episode], *, stride: int = 1
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Forecasts over every window of each episode.

    Args:
        predictor: Any predictor.
        episodes: Episodes with at least k + N samples.
        stride: Step between window ends (samples).

    Returns:
        Per episode ``(step, pred)``: ``step (W,)`` the index T of each window's last
        sample, ``pred (W, N, dof)`` the predicted positions x_{T+1..T+N} (m).
    """
    out = []
    for ep in episodes:
        w = make_windows([ep], predictor.layout, stride=stride)
        out.append((w.step, for_episode(predictor, ep).predict(w.features, w.ref_future)))
    return out


def evaluate(
    predictor: Predictor,
    episodes: Sequence[Episode],
    *,
    horizons: Sequence[int] = HORIZONS,
    stride: int = 1,
) -> EvalResult:
    """Score a predictor per trial (episode) at several horizons.

    Args:
        predictor: Any predictor (learned or baseline).
        episodes: Trials to score, each with at least k + N samples.
        horizons: Horizons H (samples), each in 1..N.
        stride: Step between scored window ends (samples); 1 scores every window.

    Returns:
        :class:`EvalResult`, errors in mm.
    """
    horizons = tuple(int(h) for h in horizons)
    _check(predictor, episodes, horizons)
    trials: list[TrialErrors] = []
    pooled: dict[int, list[np.ndarray]] = {h: [] for h in horizons}
    for ep in episodes:
        w = make_windows([ep], predictor.layout, stride=stride)
        if len(w) == 0:
            raise ValueError(f"episode {ep.meta.episode_id!r}: no window to score")
        # (W, N, d) m; an episode-aware predictor (the impedance rollout) takes its robot
        pred = for_episode(predictor, ep).predict(w.features, w.ref_future)
        if not np.all(np.isfinite(pred)):
            raise ValueError(
                f"predictor {predictor.name!r} made {int((~np.isfinite(pred)).sum())} "
                f"non-finite forecast values on episode {ep.meta.episode_id!r}"
                + (f" ({ep.meta.path})" if ep.meta.path else "")
                + "; refusing to score it"
            )
        e_rms: dict[int, float] = {}
        e_max: dict[int, float] = {}
        i_rms: dict[int, float] | None = {} if ep.has_intention else None
        i_max: dict[int, float] | None = {} if ep.has_intention else None
        for h in horizons:
            r = window_rms(pred, w.target, h) * MM  # (W,) mm
            pooled[h].append(r)
            e_rms[h], e_max[h] = float(r.mean()), float(r.max())
            if i_rms is not None and i_max is not None:
                ri = window_rms(pred, w.intent_future, h) * MM
                i_rms[h], i_max[h] = float(ri.mean()), float(ri.max())
        trials.append(TrialErrors(ep.meta.episode_id, len(w), e_rms, e_max, i_rms, i_max))
    all_r = {h: np.concatenate(v) for h, v in pooled.items()}
    return EvalResult(
        predictor=predictor.name,
        horizons=horizons,
        trials=trials,
        pooled_e_rms_mm={h: float(r.mean()) for h, r in all_r.items()},
        pooled_e_max_mm={h: float(r.max()) for h, r in all_r.items()},
    )
