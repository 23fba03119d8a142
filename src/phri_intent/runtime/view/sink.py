"""The view's sink: :class:`ForecastView` stores each step and sends batches to rerun.

See :mod:`phri_intent.runtime.view` for the entities and timelines.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

import numpy as np

from phri_intent.data.episode import Episode, axis_names

log = logging.getLogger(__name__)

#: Steps stored before they are sent to rerun (about 0.1 s at 125 Hz).
FLUSH_EVERY = 12
#: Samples each trail covers (10 s at 125 Hz).
TRAIL = 1250
#: A trail keeps one position in this many (every 32 ms at 125 Hz: a few mm apart at hand
#: speeds), and the newest: a quarter of the data each flush re-sends.
TRAIL_EVERY = 4
#: The entity paths the view logs, with what each holds (see :mod:`phri_intent.runtime.view`).
ENTITIES: dict[str, str] = {
    "world/tip": "tip position x (m), a point per step",
    "world/forecast": "forecast x_{T+1..T+N} (m), a line strip per step",
    "world/nominal": "nominal reference x_ref_r (m), a point per step",
    "world/intention": "intended position x_ref_h (m), a point per step (simulation)",
    "world/trail/tip": "the tip's last positions (m), a line strip per flush",
    "world/trail/nominal": "the nominal reference's last positions (m), per flush",
    "world/trail/intention": "the intention's last positions (m), per flush",
    "plots/force/human": "human force u_h (N), a series per axis",
    "plots/force/robot": "robot effort u_r (N), a series per axis",
    "plots/alpha": "assistance level alpha",
    "episode": "the name of each episode, at its first step",
}
#: Longest wait for the sink to take the last rows on close (s): a viewer that was closed
#: must not hang the command.
_CLOSE_TIMEOUT_S = 10.0
#: Height of a planar task's eye above the tip (m): about 0.4 m of the plane in view.
EYE_HEIGHT = 0.45
#: Colours (RGB) of the drawn entities.
_HUMAN = [(31, 119, 180), (23, 190, 207), (148, 103, 189)]  # u_h per axis
_ROBOT = [(214, 39, 40), (255, 127, 14), (227, 119, 194)]  # u_r per axis
_COLORS = {
    "tip": (31, 119, 180),
    "forecast": (255, 127, 14),
    "nominal": (140, 140, 140),
    "intention": (44, 160, 44),
}


def _cycle(colors: list[tuple[int, int, int]], n: int) -> list[tuple[int, int, int]]:
    return [colors[i % len(colors)] for i in range(n)]


def controller_alpha(controller: Any) -> float | None:
    """The assistance level a controller runs at now, or None when it has none.

    An online alpha (:class:`phri_intent.control.arbitration.ArbitratedController`) has
    ``alpha`` (B,), the last step's; a CGT or MPC has a fixed ``config.alpha``; IMP and
    MG have none.
    """
    live = getattr(controller, "alpha", None)
    if live is not None:
        a = np.asarray(live, dtype=np.float64).ravel()
        return float(a[0]) if a.size else None
    fixed = getattr(getattr(controller, "config", None), "alpha", None)
    return None if fixed is None else float(fixed)


def episode_alphas(
    episodes: Sequence[Episode],
    fixed: float | None,
    controller_log: Sequence[dict[str, Any]] | None = None,
) -> list[float | np.ndarray | None]:
    """Each simulated episode's alpha, for :meth:`ForecastView.log_episode`.

    Args:
        episodes: The episodes of :func:`phri_intent.sim.simulate`.
        fixed: The controller's fixed alpha (:func:`controller_alpha`), or None.
        controller_log: The ``controller_log`` that ``simulate`` filled: an online alpha's
            ``alpha`` (T, B) per loop, by ``episode_ids``; None: none kept.

    Returns:
        Per episode: its (T,) alpha per sample where the log has it, else ``fixed``.
    """
    per_step: dict[str, np.ndarray] = {}
    for entry in controller_log or []:
        if entry.get("alpha") is not None:
            for b, eid in enumerate(entry["episode_ids"]):
                per_step[eid] = np.asarray(entry["alpha"])[:, b]
    out: list[float | np.ndarray | None] = []
    for ep in episodes:
        a = per_step.get(ep.meta.episode_id)
        out.append(fixed if a is None else a[: len(ep)])
    return out


class _Trail:
    """One position in ``every`` of the last ``span`` samples, and the newest, in order."""

    def __init__(self, span: int, every: int) -> None:
        self.buf = np.zeros((-(-span // every), 3))
        self.every = every
        self.reset()

    def reset(self) -> None:
        self.seen = 0  # samples added
        self.kept = 0  # positions stored
        self.last = np.zeros(3)

    def add(self, p: np.ndarray) -> None:
        if self.seen % self.every == 0:
            self.buf[self.kept % len(self.buf)] = p
            self.kept += 1
        self.last[:] = p
        self.seen += 1

    def points(self) -> np.ndarray:
        """(n, 3) the kept positions, oldest first, ending at the newest sample."""
        n = len(self.buf)
        if self.kept <= n:
            kept = self.buf[: self.kept]
        else:
            i = self.kept % n
            kept = np.concatenate([self.buf[i:], self.buf[:i]])
        if self.seen == 0 or (self.seen - 1) % self.every == 0:  # newest kept (or none)
            return kept.copy()
        return np.concatenate([kept, self.last[None]])


class ForecastView:
    """Stores each step's data and sends it to rerun in batches (see the module).

    Built by :func:`open_view`; tests may hand in any ``RecordingStream``.

    Args:
        stream: The rerun ``RecordingStream`` (its sink set).
        rr: The ``rerun`` module.
        flush_every: Steps stored before they are sent (>= 1).
        trail: Samples each trail covers (>= 2).
        trail_every: A trail keeps one position in this many samples (>= 1), and the
            newest.

    Not thread-safe: an adapter whose callbacks run in several threads calls it under
    its lock (the ROS nodes do).
    """

    def __init__(
        self,
        stream: Any,
        rr: Any,
        *,
        flush_every: int = FLUSH_EVERY,
        trail: int = TRAIL,
        trail_every: int = TRAIL_EVERY,
    ) -> None:
        if isinstance(flush_every, bool) or not isinstance(flush_every, int) or flush_every < 1:
            raise ValueError(f"flush_every must be an integer >= 1, got {flush_every!r}")
        if isinstance(trail, bool) or not isinstance(trail, int) or trail < 2:
            raise ValueError(f"trail must be an integer >= 2, got {trail!r}")
        if isinstance(trail_every, bool) or not isinstance(trail_every, int) or trail_every < 1:
            raise ValueError(f"trail_every must be an integer >= 1, got {trail_every!r}")
        self.stream = stream
        self.rr = rr
        self.flush_every = flush_every
        self.trail = trail
        self.trail_every = trail_every
        self.dof: int | None = None
        self.horizon: int | None = None
        self.steps = 0  # rows logged, the ``step`` timeline
        self.episodes = 0
        self._n = 0
        self._last_t: float | None = None
        self._episode_name: str | None = None
        self._closed = False
        self._style()

    def _style(self) -> None:
        """Log the static colours and sizes; also loads what rerun imports on first use.

        Done when the view opens, so that the first step of a control loop does not pay
        rerun's lazy imports (about a second).
        """
        rr = self.rr
        pt, ln = rr.Points3D.from_fields, rr.LineStrips3D.from_fields
        c = _COLORS
        static = [  # radii < 0: in UI points, whatever the scene's scale
            ("world/tip", pt(colors=[c["tip"]], radii=[-6.0])),
            ("world/nominal", pt(colors=[c["nominal"]], radii=[-5.0])),
            ("world/intention", pt(colors=[c["intention"]], radii=[-5.0])),
            ("world/forecast", ln(colors=[c["forecast"]], radii=[-4.0])),
            ("world/trail/tip", ln(colors=[c["tip"]], radii=[-1.0])),
            ("world/trail/nominal", ln(colors=[c["nominal"]], radii=[-1.0])),
            ("world/trail/intention", ln(colors=[c["intention"]], radii=[-1.0])),
        ]
        for path, arch in static:
            self.stream.log(path, arch, static=True)
        self.stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        # The column builders the flushes use, once (their first call imports modules).
        rr.TimeColumn("t", duration=np.zeros(1))
        rr.Scalars.columns(scalars=np.zeros(1))
        rr.Points3D.columns(positions=np.zeros((1, 3)))
        rr.LineStrips3D.columns(strips=np.zeros((1, 2, 3))).partition([1])
        rr.TextLog.columns(text=[""])

    # ------------------------------------------------------------------ set-up
    def _setup(self, x: np.ndarray) -> None:
        """Buffers, series names and the layout, at the first step (its tip position x)."""
        m, dof = self.flush_every, x.shape[0]
        self.dof = dof
        self._t = np.zeros(m)
        self._step = np.zeros(m, dtype=np.int64)
        self._x = np.zeros((m, 3))
        self._ref = np.zeros((m, 3))
        self._fc = np.zeros((m, 0, 3))  # (m, N, 3) once the first forecast fixes N
        self._xh = np.zeros((m, 3))
        self._uh = np.zeros((m, dof))
        self._ur = np.zeros((m, dof))
        self._alpha = np.zeros(m)
        self._has = {k: np.zeros(m, dtype=bool) for k in ("fc", "xh", "ur", "alpha")}
        self._trails = {
            k: _Trail(self.trail, self.trail_every) for k in ("tip", "nominal", "intention")
        }
        names = list(axis_names(dof))
        rr = self.rr
        lines = rr.SeriesLines
        series = [
            (
                "plots/force/human",
                lines(names=[f"u_h {a}" for a in names], colors=_cycle(_HUMAN, dof)),
            ),
            (
                "plots/force/robot",
                lines(names=[f"u_r {a}" for a in names], colors=_cycle(_ROBOT, dof)),
            ),
            ("plots/alpha", lines(names=["alpha"], colors=[_COLORS["intention"]])),
        ]
        for path, arch in series:
            self.stream.log(path, arch, static=True)
        start = np.zeros(3)
        self._pos(x, start)
        self.stream.send_blueprint(self._blueprint(dof, start))

    def _blueprint(self, dof: int, start: np.ndarray) -> Any:
        """The layout: the scene beside the forces and alpha; a planar task seen from above.

        Args:
            dof: Axes of the data.
            start: (3,) the first tip position (m), where a planar task's eye looks.
        """
        rrb = self.rr.blueprint
        eye = None
        if dof <= 2:  # straight down on the plane z = 0, following the tip
            target = [float(start[0]), float(start[1]), 0.0]
            eye = rrb.EyeControls3D(
                kind=rrb.Eye3DKind.Orbital,
                position=[target[0], target[1] - 1e-3, EYE_HEIGHT],
                look_target=target,
                eye_up=[0.0, 1.0, 0.0],
                tracking_entity="/world/tip",
            )
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial3DView(origin="/world", name="tip, forecast, nominal", eye_controls=eye),
                rrb.Vertical(
                    rrb.TimeSeriesView(origin="/plots/force", name="forces (N)"),
                    rrb.TimeSeriesView(origin="/plots/alpha", name="alpha"),
                ),
                column_shares=[3, 2],
            ),
            rrb.TimePanel(timeline="t", state="collapsed"),
            rrb.BlueprintPanel(state="collapsed"),
            rrb.SelectionPanel(state="collapsed"),
        )

    @staticmethod
    def _pos(a: np.ndarray, out: np.ndarray) -> None:
        """The first three axes of ``a`` (..., dof) into ``out`` (..., 3), zero-padded."""
        k = min(a.shape[-1], 3)
        out[..., :k] = a[..., :k]
        out[..., k:] = 0.0

    # ------------------------------------------------------------------ per step
    def log_step(
        self,
        t: float,
        x: np.ndarray,
        forecast: np.ndarray | None,
        x_ref_r: np.ndarray,
        u_h: np.ndarray,
        u_r: np.ndarray | None = None,
        alpha: float | None = None,
        x_ref_h: np.ndarray | None = None,
    ) -> None:
        """Store one step; every ``flush_every`` steps the stored ones are sent.

        Args:
            t: Sample time (s). A time before the last step's starts a new episode.
            x: (dof,) tip position (m).
            forecast: (N, dof) forecast positions (m), or None (none at this step).
            x_ref_r: (dof,) nominal reference (m).
            u_h: (dof,) human force (N).
            u_r: (dof,) robot effort (N), or None / NaN where unknown.
            alpha: Assistance level, or None where unknown.
            x_ref_h: (dof,) the person's intended position (m), or None / NaN (unknown).

        Raises:
            ValueError: Arrays of another dof than the first step's, or a forecast of another
                shape than the first one's.
            RuntimeError: The view is closed.
        """
        if self._closed:
            raise RuntimeError("the view is closed")
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        if self.dof is None:
            self._setup(x)
        d = self.dof
        if x.shape[0] != d:
            raise ValueError(f"x has {x.shape[0]} axes; this view logs dof={d}")
        if self._last_t is not None and t < self._last_t:
            self.new_episode()
        self._last_t = float(t)
        i = self._n
        self._t[i] = t
        self._step[i] = self.steps
        self._pos(x, self._x[i])
        self._pos(np.asarray(x_ref_r, dtype=np.float64).reshape(d), self._ref[i])
        self._uh[i] = np.asarray(u_h, dtype=np.float64).reshape(d)
        has = self._has
        has["fc"][i] = forecast is not None
        if forecast is not None:
            fc = np.asarray(forecast, dtype=np.float64)
            if self.horizon is None and fc.ndim == 2:
                self.horizon = fc.shape[0]
                self._fc = np.zeros((self.flush_every, fc.shape[0], 3))
            if fc.shape != (self.horizon, d):
                raise ValueError(
                    f"forecast has shape {fc.shape}; this view logs (N, dof) = {(self.horizon, d)}"
                )
            self._pos(fc, self._fc[i])
        has["ur"][i] = False
        if u_r is not None:
            ur = np.asarray(u_r, dtype=np.float64).reshape(d)
            has["ur"][i] = bool(np.isfinite(ur).all())
            self._ur[i] = ur
        has["alpha"][i] = alpha is not None
        if alpha is not None:
            self._alpha[i] = alpha
        has["xh"][i] = False
        if x_ref_h is not None:
            xh = np.asarray(x_ref_h, dtype=np.float64).reshape(d)
            if np.isfinite(xh).all():
                has["xh"][i] = True
                self._pos(xh, self._xh[i])
                self._trails["intention"].add(self._xh[i])
        self._trails["tip"].add(self._x[i])
        self._trails["nominal"].add(self._ref[i])
        self._n += 1
        self.steps += 1
        if self._n >= self.flush_every:
            self.flush()

    def new_episode(self, name: str | None = None) -> None:
        """Send what is stored and start a new episode (the trails start afresh)."""
        self.flush()
        self._last_t = None
        self._episode_name = name
        self.episodes += 1
        if self.dof is not None:
            for tr in self._trails.values():
                tr.reset()

    def log_episode(
        self,
        ep: Episode,
        forecasts: tuple[np.ndarray, np.ndarray] | None = None,
        alpha: float | np.ndarray | None = None,
    ) -> None:
        """Log a finished episode step by step, as a new episode named by its id.

        Args:
            ep: The episode (its ``u_r`` and ``x_ref_h`` are logged where finite).
            forecasts: ``(step (W,), pred (W, N, dof))``: the sample index each forecast
                was made at and the forecast (m), e.g. of
                :func:`phri_intent.predict.evaluate.predict_episodes`; None: none.
            alpha: A fixed alpha, (T,) per sample, or None.
        """
        self.new_episode(ep.meta.episode_id)
        at: dict[int, np.ndarray] = {}
        if forecasts is not None:
            steps, pred = forecasts
            at = {int(s): p for s, p in zip(np.asarray(steps), np.asarray(pred), strict=True)}
        a = None if alpha is None else np.broadcast_to(np.asarray(alpha, dtype=float), (len(ep),))
        has_xh = ep.has_intention
        for i in range(len(ep)):
            self.log_step(
                float(ep.t[i]),
                ep.x[i],
                at.get(i),
                ep.x_ref_r[i],
                ep.u_h[i],
                u_r=ep.u_r[i],
                alpha=None if a is None else float(a[i]),
                x_ref_h=ep.x_ref_h[i] if has_xh else None,
            )

    # ------------------------------------------------------------------ sending
    def flush(self) -> None:
        """Send the stored steps to rerun (one batch per entity) and the trails."""
        n = self._n
        if n == 0 or self.dof is None:
            return
        rr, send = self.rr, self.stream.send_columns
        # Boolean indexing copies: rerun may keep a reference to what it is handed (zero-copy
        # into Arrow) past this call, and the buffers are refilled at once.
        every = np.ones(n, dtype=bool)

        def build(m: np.ndarray) -> list[Any]:
            t, s = self._t[:n][m], self._step[:n][m]
            return [rr.TimeColumn("t", duration=t), rr.TimeColumn("step", sequence=s)]

        full = build(every)

        def idx(m: np.ndarray) -> list[Any]:  # most entities have every row: built once
            return full if m.all() else build(m)

        if self._episode_name is not None:
            first = np.arange(n) == 0
            text = rr.TextLog.columns(text=[self._episode_name])
            send("episode", indexes=idx(first), columns=text)
            self._episode_name = None
        points: dict[str, tuple[np.ndarray, np.ndarray]] = {
            "world/tip": (self._x, every),
            "world/nominal": (self._ref, every),
        }
        points["world/intention"] = (self._xh, self._has["xh"][:n])
        for path, (arr, m) in points.items():
            if m.any():
                send(path, indexes=idx(m), columns=rr.Points3D.columns(positions=arr[:n][m]))
        m = self._has["fc"][:n]
        if m.any():
            strips = rr.LineStrips3D.columns(strips=self._fc[:n][m]).partition([1] * int(m.sum()))
            send("world/forecast", indexes=idx(m), columns=strips)
        scalars: dict[str, tuple[np.ndarray, np.ndarray]] = {
            "plots/force/human": (self._uh, every),
            "plots/force/robot": (self._ur, self._has["ur"][:n]),
            "plots/alpha": (self._alpha, self._has["alpha"][:n]),
        }
        for path, (arr, m) in scalars.items():
            if m.any():
                send(path, indexes=idx(m), columns=rr.Scalars.columns(scalars=arr[:n][m]))
        last = idx(np.arange(n) == n - 1)
        for key, tr in self._trails.items():
            if tr.seen >= 2:
                strip = rr.LineStrips3D.columns(strips=tr.points()[None]).partition([1])
                send(f"world/trail/{key}", indexes=last, columns=strip)
        self._n = 0

    def close(self) -> None:
        """Send what is stored and close the sink (a ``.rrd`` file gets its footer)."""
        if self._closed:
            return
        self.flush()
        self._closed = True
        try:
            self.stream.flush(timeout_sec=_CLOSE_TIMEOUT_S)
        except Exception as e:  # a viewer closed meanwhile: the command's work is done
            log.warning("the view did not take its last steps: %s", e)
        finally:
            self.stream.disconnect()

    def __enter__(self) -> ForecastView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
