"""Conditioning of the human wrench from a force/torque sensor: tare, deadband, low-pass.

A raw F/T sensor reads a bias (the tool's weight, drift) even when nobody touches the
handle, noise around zero, and high-frequency content from the robot's own vibration.
The authors' CGT node conditions the wrench before the controller uses it (offset,
deadband, low-pass); :class:`WrenchConditioner` does the same, one sample at a time (the
node), and :func:`condition_wrench` / :func:`condition_episode` over whole arrays (the
log readers). Both run the same arithmetic in the same order, so they agree exactly.

Per sample, in this order:

1. **Frame check**: with :attr:`WrenchConfig.frame_id` set, a message whose frame differs
   (a leading ``/`` ignored, as tf2 does) raises :class:`WrenchFrameError`; the caller
   drops it and reports it.
2. **Tare** (bias removal): the mean of the first :attr:`WrenchConfig.tare_samples`
   finite samples is the bias, subtracted from every later sample. While the bias is
   being measured at start the output is 0 N (nobody may push the handle then); a tare
   requested later (:meth:`WrenchConditioner.request_tare`) keeps the old bias until
   the new one is complete, so the force never drops to 0 N mid-run.
3. **Deadband** of half-width ``d`` (N), continuous: ``y = sign(f) * max(|f| - d, 0)``
   per axis, so the output has no jump at ``|f| = d`` (a plain cut ``f if |f| > d else
   0`` would jump by ``d``).
4. **First-order low-pass** with cut-off ``f_c`` (Hz), exact discretisation of
   ``tau y' + y = f`` (``tau = 1 / (2 pi f_c)``) for an input held over one control
   period ``dt``: ``y[n] = a y[n-1] + (1 - a) f[n]`` with ``a = exp(-dt / tau)``. Its
   unit-step response is ``1 - a^(n+1) = 1 - exp(-(n + 1) dt / tau)``. The filter starts
   from its first input (no start-up transient from 0 N).

A non-finite sample (NaN wrench) is returned as NaN and leaves every state untouched,
so one bad message cannot poison the filter.

Defaults: identity. The shared UR5 recordings (``/work/shared/data/real``, all 8 trials)
are already conditioned upstream, as measured over their ``u_h`` (read by
:func:`phri_intent.data.io.load_episodes`): (i) already tared: the first second of every
trial has mean ``|u_h|`` below 0.026 N (5 trials: exactly 0 N to 1e-150 N); (ii) already
deadbanded: 9 % to 63 % of the samples per axis are below 1e-6 N; (iii) already
low-passed: where the input sits in the upstream deadband the force decays geometrically
with the same ratio 0.52908 per 8 ms sample in all 8 trials (10 075 steps; a first-order
pole with ``tau = 12.57 ms``, ``f_c = 12.7 Hz``). Any tare, deadband or low-pass changes
those arrays, so :class:`WrenchConfig` defaults to none of the three and the readers
return the recordings unchanged. For a raw sensor, :meth:`WrenchConfig.raw_sensor` gives
the conditioning the recordings went through (the upstream deadband's width cannot be
measured from conditioned data; 0.5 N is a typical figure, set your own).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from phri_intent.data.episode import Episode


class WrenchFrameError(ValueError):
    """A wrench message is expressed in another frame than the configured one."""


@dataclass(frozen=True)
class WrenchConfig:
    """Settings of the wrench conditioning (defaults: the identity, see the module).

    Attributes:
        tare_samples: Samples averaged into the bias at start and on each tare request
            (0: no tare at start; a request then tares over one sample).
        deadband_n: Half-width of the continuous deadband (N, >= 0; 0: off).
        cutoff_hz: Cut-off of the first-order low-pass (Hz, > 0), or None: off. Must
            stay below the Nyquist frequency ``1 / (2 dt)``.
        dt: Control period the filter is discretised for (s, > 0); samples are taken
            one period apart (the 8 ms loop).
        frame_id: Frame the wrench must be expressed in (e.g. ``"tool0"``), or None: no
            check. An empty frame in a message does not match a configured frame.
    """

    tare_samples: int = 0
    deadband_n: float = 0.0
    cutoff_hz: float | None = None
    dt: float = 0.008
    frame_id: str | None = None

    def __post_init__(self) -> None:
        if isinstance(self.tare_samples, bool) or not isinstance(self.tare_samples, int):
            raise ValueError(f"tare_samples must be an int >= 0, got {self.tare_samples!r}")
        if self.tare_samples < 0:
            raise ValueError(f"tare_samples must be >= 0 samples, got {self.tare_samples!r}")
        if not (math.isfinite(self.deadband_n) and self.deadband_n >= 0):
            raise ValueError(f"deadband_n must be a finite force >= 0 N, got {self.deadband_n!r}")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a finite period > 0 s, got {self.dt!r}")
        if self.cutoff_hz is not None:
            nyquist = 0.5 / self.dt
            if not (math.isfinite(self.cutoff_hz) and 0 < self.cutoff_hz < nyquist):
                raise ValueError(
                    f"cutoff_hz must be in (0, {nyquist:g}) Hz (below Nyquist for dt={self.dt} "
                    f"s) or None, got {self.cutoff_hz!r}"
                )
        if self.frame_id is not None and not isinstance(self.frame_id, str):
            raise ValueError(f"frame_id must be a string or None, got {self.frame_id!r}")

    @property
    def tau_s(self) -> float | None:
        """Time constant of the low-pass, ``1 / (2 pi f_c)`` (s), or None when off."""
        return None if self.cutoff_hz is None else 1.0 / (2.0 * math.pi * self.cutoff_hz)

    @property
    def pole(self) -> float:
        """Discrete pole ``a = exp(-dt / tau)`` of the low-pass (0 when off: no memory)."""
        tau = self.tau_s
        return 0.0 if tau is None else math.exp(-self.dt / tau)

    @property
    def is_identity(self) -> bool:
        """True when the conditioning changes nothing (the default)."""
        return self.tare_samples == 0 and self.deadband_n == 0 and self.cutoff_hz is None

    @classmethod
    def raw_sensor(cls, *, frame_id: str | None = None, dt: float = 0.008) -> WrenchConfig:
        """Conditioning for a raw F/T sensor, like the recordings' upstream one.

        Tare over the first 0.5 s, a 0.5 N deadband (a typical figure: the recordings'
        own cannot be measured), and the recordings' measured low-pass (pole 0.52908 per
        8 ms, f_c = 12.7 Hz).
        """
        return cls(
            tare_samples=int(round(0.5 / dt)),
            deadband_n=0.5,
            cutoff_hz=12.665,
            dt=dt,
            frame_id=frame_id,
        )

    @classmethod
    def from_dict(cls, d: dict[str, object], *, where: str = "wrench") -> WrenchConfig:
        """Build from a dict (a TOML table ``[wrench]``); unknown keys are an error."""
        allowed = {"tare_samples", "deadband_n", "cutoff_hz", "dt", "frame_id"}
        unknown = sorted(set(d) - allowed)
        if unknown:
            raise ValueError(f"{where}: unknown keys {unknown}; allowed: {sorted(allowed)}")
        try:
            return cls(**d)  # type: ignore[arg-type]
        except (TypeError, ValueError) as e:
            raise ValueError(f"{where}: {e}") from e


def _same_frame(a: str, b: str) -> bool:
    return a.lstrip("/") == b.lstrip("/")


class WrenchConditioner:
    """Streaming wrench conditioning, one sample per control period.

    Args:
        config: The settings.
        dof: Axes of the wrench (e.g. 2 for planar force x, y; 6 for force and torque).

    Raises:
        ValueError: dof < 1.
    """

    def __init__(self, config: WrenchConfig, dof: int) -> None:
        if dof < 1:
            raise ValueError(f"dof must be >= 1, got {dof}")
        self.config = config
        self.dof = dof
        self._a = config.pole
        self.bias = np.zeros(dof)
        self.reset()

    def reset(self) -> None:
        """Forget the filter state and the bias; tare again at start if configured."""
        self.bias = np.zeros(self.dof)
        self._y: np.ndarray | None = None
        self._tare_sum = np.zeros(self.dof)
        self._tare_n = 0
        self._tare_target = self.config.tare_samples
        self._tared = self.config.tare_samples == 0  # True once a bias is in use

    def reset_filter(self) -> None:
        """Forget the low-pass state only (e.g. after a time jump); the bias is kept."""
        self._y = None

    def request_tare(self) -> None:
        """Measure the bias again over the next ``max(tare_samples, 1)`` finite samples."""
        self._tare_sum = np.zeros(self.dof)
        self._tare_n = 0
        self._tare_target = max(self.config.tare_samples, 1)

    @property
    def taring(self) -> bool:
        """True while a bias is being measured."""
        return self._tare_n < self._tare_target

    def check_frame(self, frame_id: str | None) -> None:
        """Raise :class:`WrenchFrameError` if ``frame_id`` is not the configured frame."""
        want = self.config.frame_id
        if want is None:
            return
        if frame_id is None or not _same_frame(frame_id, want):
            raise WrenchFrameError(
                f"wrench in frame {frame_id!r}, expected frame_id {want!r}: message dropped"
            )

    def step(self, force: np.ndarray, frame_id: str | None = None) -> np.ndarray:
        """Condition one sample.

        Args:
            force: (dof,) raw wrench (N, N m).
            frame_id: The message's frame, checked against the configuration.

        Returns:
            (dof,) conditioned wrench (N, N m); all NaN when the input is not finite (the
            state is then left as it was).

        Raises:
            WrenchFrameError: Wrong frame (nothing is updated).
            ValueError: Wrong shape.
        """
        self.check_frame(frame_id)
        f = np.asarray(force, dtype=np.float64)
        if f.shape != (self.dof,):
            raise ValueError(f"force must have shape ({self.dof},), got {f.shape}")
        if not np.all(np.isfinite(f)):
            return np.full(self.dof, np.nan)
        if self._tare_n < self._tare_target:
            self._tare_sum = self._tare_sum + f
            self._tare_n += 1
            if self._tare_n == self._tare_target:
                self.bias = self._tare_sum / self._tare_n
                self._tared = True
        if not self._tared:
            return np.zeros(self.dof)  # the bias is not known yet: report no force
        g = f - self.bias
        d = self.config.deadband_n
        if d > 0:
            g = np.sign(g) * np.maximum(np.abs(g) - d, 0.0)
        if self.config.cutoff_hz is not None:
            if self._y is None:
                self._y = g.copy()  # start at the first input: no transient from 0 N
            else:
                self._y = self._a * self._y + (1.0 - self._a) * g
            g = self._y.copy()
        return g


def condition_wrench(
    u: np.ndarray,
    config: WrenchConfig,
    *,
    frame_ids: list[str | None] | None = None,
    tare_at: tuple[int, ...] = (),
) -> np.ndarray:
    """Condition a whole wrench array, sample by sample (exactly as the streaming form).

    Args:
        u: (T, dof) raw wrench (N, N m), one row per control period.
        config: The settings.
        frame_ids: Optional frame of each row, checked against ``config.frame_id``.
        tare_at: Rows at which a tare is requested (before the row is conditioned).

    Returns:
        (T, dof) conditioned wrench; ``u`` itself (a copy) when the config is the identity.

    Raises:
        WrenchFrameError: A row's frame is wrong (the message names the row).
        ValueError: ``u`` is not 2-D or ``frame_ids`` has the wrong length.
    """
    u = np.asarray(u, dtype=np.float64)
    if u.ndim != 2:
        raise ValueError(f"u must have shape (T, dof), got {u.shape}")
    if frame_ids is not None and len(frame_ids) != len(u):
        raise ValueError(f"frame_ids has {len(frame_ids)} entries for {len(u)} rows")
    cond = WrenchConditioner(config, u.shape[1])
    out = np.empty_like(u)
    requests = set(tare_at)
    for i, row in enumerate(u):
        if i in requests:
            cond.request_tare()
        try:
            out[i] = cond.step(row, None if frame_ids is None else frame_ids[i])
        except WrenchFrameError as e:
            raise WrenchFrameError(f"row {i}: {e}") from e
    return out


def condition_episode(episode: Episode, config: WrenchConfig) -> Episode:
    """The episode with its human force ``u_h`` conditioned (other fields untouched).

    Meant as the log readers' option (``data.csv_logs`` / ``data.bags`` / ``data.io``):
    call it on each episode they return. The identity config returns the episode itself.

    Args:
        episode: A recorded or simulated episode.
        config: The settings (its ``frame_id`` is not checked: episodes carry no frame).
    """
    if config.is_identity:
        return episode
    return replace(episode, u_h=condition_wrench(episode.u_h, replace(config, frame_id=None)))


__all__ = [
    "WrenchConditioner",
    "WrenchConfig",
    "WrenchFrameError",
    "condition_episode",
    "condition_wrench",
]
