"""Prediction error (eq. 14) and interaction-force (eq. 15) indices, as pure functions.

Reading of eq. 14. The printed equation is garbled (the square sits outside the root and
the sum runs over N + 1 terms). It is read here as the paper's text describes it, "the
average of the Root Mean Square Error": for the window ending at T,

    rms_T(H) = sqrt( (1/H) * sum_{j=1..H} || xhat_{T+j} - x_{T+j} ||^2 ),

the RMS over the first H predicted steps of the Euclidean position error, and

    e_RMS(H) = (1/L) * sum_T rms_T(H),      e_MAX(H) = max_T rms_T(H)

over the L windows of a trial. Tables report, per horizon H in {5, 10, 20, 50}, the mean
and the standard deviation across trials of these per-trial values (in mm).

Reading of eq. 15. ``f_RMS = sqrt((1/L) sum_k f_k^2 dt)`` would have units of N*sqrt(s)
and change with the sample period; it is read as the RMS over time of the force module,
``sqrt((1/t_L) * integral |f|^2 dt)``, which for uniform sampling is
``sqrt(mean_k |f_k|^2)`` (N).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: Horizons (samples) the paper evaluates: 0.04, 0.08, 0.16 and 0.4 s at 8 ms.
HORIZONS: tuple[int, ...] = (5, 10, 20, 50)

#: The longest of them (0.4 s, the paper's N), the one the tables and claims lead with.
H_LONG: int = HORIZONS[-1]


def horizon_key(h: int) -> str:
    """The key of horizon ``h`` (samples) in a JSON record: ``"50"``; the one key form.

    Records key their per-horizon figures by this string (JSON keys are strings); table
    headers write ``f"H{h}"``.
    """
    return str(int(h))


#: The horizons as the keys of a JSON record (``"5"``, ``"10"``, ...).
HORIZON_KEYS: tuple[str, ...] = tuple(horizon_key(h) for h in HORIZONS)

#: The key of :data:`H_LONG` (``"50"``).
H_LONG_KEY: str = horizon_key(H_LONG)

#: Metres to millimetres.
MM = 1000.0


def _check_pair(pred: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(pred, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if pred.ndim != 3 or pred.shape != target.shape:
        raise ValueError(
            f"prediction and target must both have shape (M, N, dof); got {pred.shape} and "
            f"{target.shape}"
        )
    return pred, target


def window_rms(pred: np.ndarray, target: np.ndarray, horizon: int) -> np.ndarray:
    """Per-window RMS of the Euclidean position error over the first ``horizon`` steps.

    Args:
        pred: (M, N, dof) predicted positions.
        target: (M, N, dof) measured (or intended) positions, same unit.
        horizon: H, number of leading steps scored, 1 <= H <= N.

    Returns:
        (M,) ``sqrt(mean_{j<=H} ||pred_j - target_j||^2)``, in the unit of the inputs.
    """
    pred, target = _check_pair(pred, target)
    n = pred.shape[1]
    if not 1 <= horizon <= n:
        raise ValueError(f"horizon must be between 1 and N = {n}, got {horizon}")
    sq = np.sum((pred[:, :horizon] - target[:, :horizon]) ** 2, axis=-1)  # (M, H)
    return np.sqrt(sq.mean(axis=1))


def e_rms(pred: np.ndarray, target: np.ndarray, horizon: int) -> float:
    """e_RMS (eq. 14): mean over windows of :func:`window_rms`; unit of the inputs."""
    r = window_rms(pred, target, horizon)
    if r.size == 0:
        raise ValueError("e_rms of zero windows is undefined")
    return float(r.mean())


def e_max(pred: np.ndarray, target: np.ndarray, horizon: int) -> float:
    """e_MAX: the largest per-window RMS error (:func:`window_rms`); unit of the inputs."""
    r = window_rms(pred, target, horizon)
    if r.size == 0:
        raise ValueError("e_max of zero windows is undefined")
    return float(r.max())


def horizon_errors(
    pred: np.ndarray, target: np.ndarray, horizons: Sequence[int] = HORIZONS
) -> dict[int, tuple[float, float]]:
    """e_RMS and e_MAX of one trial at several horizons.

    Returns:
        ``{H: (e_rms, e_max)}`` in the unit of the inputs.
    """
    out: dict[int, tuple[float, float]] = {}
    for h in horizons:
        r = window_rms(pred, target, int(h))
        if r.size == 0:
            raise ValueError("horizon errors of zero windows are undefined")
        out[int(h)] = (float(r.mean()), float(r.max()))
    return out


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof=1) across trials; std is 0 for one trial."""
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        raise ValueError("mean_std of no values is undefined")
    std = float(a.std(ddof=1)) if a.size > 1 else 0.0
    return float(a.mean()), std


def f_rms(force: np.ndarray, t: np.ndarray | None = None) -> float:
    """RMS of the interaction-force module (eq. 15), in N.

    Args:
        force: (L, dof) measured human force (N).
        t: (L,) sample times (s). If given, the mean is a time integral (trapezoidal rule)
            divided by the duration, so irregular sampling is weighted correctly; if None,
            samples are taken as equally spaced: ``sqrt(mean_k |f_k|^2)``.

    Returns:
        f_RMS (N).
    """
    f = np.asarray(force, dtype=np.float64)
    if f.ndim != 2 or f.shape[0] < 1:
        raise ValueError(f"force must have shape (L, dof) with L >= 1, got {f.shape}")
    sq = np.sum(f**2, axis=1)  # (L,) |f_k|^2
    if t is None:
        return float(np.sqrt(sq.mean()))
    t = np.asarray(t, dtype=np.float64)
    if t.shape != (f.shape[0],):
        raise ValueError(f"t must have shape ({f.shape[0]},), got {t.shape}")
    if f.shape[0] < 2 or not np.all(np.diff(t) > 0):
        raise ValueError("t must hold >= 2 strictly increasing times to weight by time")
    integral = float(np.sum(0.5 * (sq[1:] + sq[:-1]) * np.diff(t)))
    return float(np.sqrt(integral / (t[-1] - t[0])))
