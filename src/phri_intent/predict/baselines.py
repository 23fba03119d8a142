"""Physical baselines behind the same :class:`~phri_intent.predict.base.Predictor` interface.

- ``hold``: the person stays where they are, ``x_T``.
- ``constant-velocity``: ``x_T + xd_T * j * dt`` (j = 1..N); very strong at short horizons.
- ``nominal``: the paper's "no model" case (II-C): the robot takes its own plan as the
  person's, shifted to the current position: ``x_T + x_ref_r[T+j] - x_ref_r[T]``.
- ``constant-acceleration``: ``x_T + xd_T t_j + a_T t_j^2 / 2``, with ``a_T`` a backward
  difference of the velocity over ``acc_samples`` samples.
- ``impedance``: the robot's own model (eq. 1-2, K = 0) rolled forward with the current
  total force ``F = M a_T + C xd_T`` held constant: ``v(t) = F/C + (xd_T - F/C) e^{-t/tau}``
  with ``tau = M/C``, integrated for the positions. No learned parameter.
- ``human-target``: the authors' own non-learned estimate of where the person wants the tip
  (their ``human_traj_estimator``): ``x_T + K u_h,T`` with ``K = 1e-4 m/N``
  (:data:`HUMAN_TARGET_GAIN`), held over the whole horizon.

Every rollout here is linear in ``(xd_T, a_T)``: ``x_T + xd_T * g_j + a_T * c_j`` with
coefficients from :func:`rollout_coefficients`, which the learned models' ``base`` shares
(:func:`phri_intent.predict.model.base_prediction`), so an untrained residual model *is*
its baseline, to the float.

Also :func:`intention_errors`, scoring any forecast against the ground-truth intention
that simulated episodes carry.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout, Windows
from phri_intent.metrics import HORIZONS, horizon_errors
from phri_intent.predict.base import Predictor, check_windows
from phri_intent.robot import PAPER_DAMPING, PAPER_MASS

#: Names accepted by :func:`make_baseline`.
BASELINES: tuple[str, ...] = (
    "hold",
    "constant-velocity",
    "nominal",
    "constant-acceleration",
    "impedance",
    "human-target",
)

#: Rollouts :func:`rollout_coefficients` knows (the physical bases of a residual model).
ROLLOUTS: tuple[str, ...] = ("hold", "constant-velocity", "constant-acceleration", "impedance")

#: Samples of the backward velocity difference that estimates the acceleration by default:
#: ``a_T = (xd_T - xd_{T-3}) / (3 dt)``. On the shared recordings 1 and 2 samples give a
#: slightly lower rollout error (davide H50 1.92 / 1.96 mm against 1.99 mm, adriano 5.85 /
#: 5.99 against 6.12 mm); 3 is kept because it is the rollout the project is judged against.
ACC_SAMPLES = 3


@dataclass(frozen=True)
class RolloutRobot:
    """The impedance a rollout integrates: diagonal inertia and damping, K = 0 (eq. 1).

    Attributes:
        mass: Inertia per axis (kg), > 0; one value is broadcast to every axis.
        damping: Damping per axis (Ns/m), > 0; one value is broadcast to every axis.
    """

    mass: tuple[float, ...] = (PAPER_MASS,)
    damping: tuple[float, ...] = (PAPER_DAMPING,)

    def __post_init__(self) -> None:
        for name in ("mass", "damping"):
            raw = getattr(self, name)
            values = tuple(float(v) for v in np.atleast_1d(np.asarray(raw, dtype=np.float64)))
            if not values or not all(np.isfinite(v) and v > 0 for v in values):
                unit = "kg" if name == "mass" else "Ns/m"
                raise ValueError(
                    f"robot.{name} must be positive and finite ({unit}), one value or one per "
                    f"axis, got {raw!r}"
                )
            object.__setattr__(self, name, values)
        if len(self.mass) != len(self.damping) and 1 not in (len(self.mass), len(self.damping)):
            raise ValueError(
                f"robot.mass has {len(self.mass)} values and robot.damping {len(self.damping)}; "
                "give one value or one per axis for both"
            )

    def tau(self, dof: int) -> np.ndarray:
        """(dof,) time constants M/C (s)."""
        m, c = np.asarray(self.mass), np.asarray(self.damping)
        for name, a in (("mass", m), ("damping", c)):
            if a.size not in (1, dof):
                raise ValueError(f"robot.{name} has {a.size} values for a {dof}-DoF layout")
        return np.broadcast_to(m / c, (dof,)).astype(np.float64)

    def damping_vector(self, dof: int) -> np.ndarray:
        """(dof,) damping C (Ns/m)."""
        self.tau(dof)  # validates the sizes
        return np.broadcast_to(np.asarray(self.damping), (dof,)).astype(np.float64)

    @classmethod
    def of_episode(cls, ep: Episode, default: RolloutRobot | None = None) -> RolloutRobot:
        """The robot an episode was recorded with (its metadata), else ``default``.

        Simulated episodes store their robot's M and C (randomised robots included); real
        logs carry none, and get ``default`` (the paper's M = 10 kg, C = 100 Ns/m if None).
        """
        m, c = ep.meta.robot_mass, ep.meta.robot_damping
        if m is None or c is None:
            return default if default is not None else cls()
        return cls(mass=tuple(m), damping=tuple(c))


def rollout_coefficients(
    rollout: str,
    layout: FeatureLayout,
    *,
    robot: RolloutRobot | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients of ``x_{T+j} = x_T + xd_T * g_j + a_T * c_j`` for a physical rollout.

    Args:
        rollout: ``hold`` (g = c = 0), ``constant-velocity`` (g = t_j, c = 0),
            ``constant-acceleration`` (g = t_j, c = t_j^2 / 2) or ``impedance``.
        layout: Horizon N and sample period dt (t_j = j * dt, j = 1..N).
        robot: Inertia and damping of the ``impedance`` rollout (None: the paper's).

    Returns:
        ``(g, c)``, each (N, dof) in s and s^2. For ``impedance`` (eq. 1 with K = 0 and the
        total force ``F = M a_T + C xd_T`` held): ``g = t`` and
        ``c = tau * (t - tau * (1 - exp(-t / tau)))``, ``tau = M / C`` per axis, which is
        ``x(t) = x_T + F/C t + (xd_T - F/C) tau (1 - e^{-t/tau})`` rearranged.
    """
    if rollout not in ROLLOUTS:
        raise ValueError(f"unknown rollout {rollout!r}; allowed: {list(ROLLOUTS)}")
    n, d = layout.horizon, layout.dof
    t = np.arange(1, n + 1, dtype=np.float64)[:, None] * layout.dt  # (N, 1) s
    zeros = np.zeros((n, d))
    if rollout == "hold":
        return zeros, zeros.copy()
    g = np.broadcast_to(t, (n, d)).copy()
    if rollout == "constant-velocity":
        return g, zeros
    if rollout == "constant-acceleration":
        return g, np.broadcast_to(t**2 / 2.0, (n, d)).copy()
    tau = (robot or RolloutRobot()).tau(d)[None, :]  # (1, d) s
    return g, tau * (t - tau * (1.0 - np.exp(-t / tau)))


def check_acc_samples(acc_samples: int, layout: FeatureLayout, where: str) -> int:
    """``acc_samples`` if it fits the window (1 <= L < k), else ValueError naming ``where``."""
    if not isinstance(acc_samples, int) or isinstance(acc_samples, bool):
        raise ValueError(f"{where}: acc_samples must be an integer, got {acc_samples!r}")
    if not 1 <= acc_samples < layout.window:
        raise ValueError(
            f"{where}: acc_samples must be in [1, {layout.window - 1}] (the window has "
            f"{layout.window} samples), got {acc_samples}"
        )
    return acc_samples


def check_features(name: str, layout: FeatureLayout, features: np.ndarray) -> np.ndarray:
    """Deprecated name: :func:`phri_intent.predict.base.check_windows` as float64."""
    return check_windows(name, layout, features, np.float64)


class _Extrapolation:
    """A baseline from the window's last sample: x_T, or x_T + xd_T * j * dt (``velocity``)."""

    velocity: bool = False

    def __init__(self, layout: FeatureLayout, name: str):
        self.name = name
        self.layout = layout

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        """(B, k, 4*dof) windows -> (B, N, dof) extrapolated positions (m)."""
        features = check_windows(self.name, self.layout, features, np.float64)
        x_t = features[:, -1, self.layout.group("x")]  # (B, d)
        if not self.velocity:
            return np.repeat(x_t[:, None, :], self.layout.horizon, axis=1)
        xd_t = features[:, -1, self.layout.group("xd")]  # (B, d) m/s
        steps = np.arange(1, self.layout.horizon + 1) * self.layout.dt  # (N,) s
        return x_t[:, None, :] + xd_t[:, None, :] * steps[None, :, None]


class HoldPosition(_Extrapolation):
    """Predicts that the person holds the current position x_T."""

    def __init__(self, layout: FeatureLayout):
        super().__init__(layout, "hold")


class ConstantVelocity(_Extrapolation):
    """Extrapolates the current velocity: ``x_T + xd_T * j * dt``."""

    velocity = True

    def __init__(self, layout: FeatureLayout):
        super().__init__(layout, "constant-velocity")


class NominalReference:
    """The paper's "no model" forecast: the robot's plan, shifted to the current position.

    ``x_T + x_ref_r[T+j] - x_ref_r[T]``. Without ``ref_future`` the plan's last step
    ``x_ref_r[T] - x_ref_r[T-1]`` is extrapolated instead.
    """

    def __init__(self, layout: FeatureLayout):
        self.name = "nominal"
        self.layout = layout

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        """(B, k, 4*dof) windows (+ (B, N, dof) future plan) -> (B, N, dof) positions (m)."""
        features = check_windows(self.name, self.layout, features, np.float64)
        n, d = self.layout.horizon, self.layout.dof
        x_t = features[:, -1, self.layout.group("x")]  # (B, d)
        ref = features[:, :, self.layout.group("x_ref_r")]  # (B, k, d)
        ref_t = ref[:, -1, :]
        if ref_future is None:
            step = ref[:, -1, :] - ref[:, -2, :]  # (B, d) plan motion per sample
            future = ref_t[:, None, :] + step[:, None, :] * np.arange(1, n + 1)[None, :, None]
        else:
            future = np.asarray(ref_future, dtype=np.float64)
            if future.shape != (features.shape[0], n, d):
                raise ValueError(
                    f"{self.name}: ref_future must have shape ({features.shape[0]}, {n}, {d}), "
                    f"got {future.shape}"
                )
        return x_t[:, None, :] + future - ref_t[:, None, :]


#: K of the authors' human target estimate ``x + K F`` (m/N), their ``human_traj_estimator``.
HUMAN_TARGET_GAIN = 1e-4


class HumanTargetEstimate:
    """The authors' non-learned target of the person: ``x_T + K u_h,T``, held over the horizon.

    The measured force read as a spring's stretch (eq. 12 with a stiffness of 1 / K), the
    estimate their package ``human_traj_estimator`` hands the controller.

    Args:
        layout: Feature layout.
        gain: K (m/N), > 0 and finite; the authors' 1e-4 by default.
    """

    def __init__(self, layout: FeatureLayout, gain: float = HUMAN_TARGET_GAIN) -> None:
        if (
            isinstance(gain, bool)
            or not isinstance(gain, int | float)
            or not (np.isfinite(gain) and gain > 0)
        ):
            raise ValueError(f"human-target: gain must be a positive number of m/N, got {gain!r}")
        self.name = "human-target"
        self.layout = layout
        self.gain = float(gain)

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        """(B, k, 4*dof) windows -> (B, N, dof) positions, all ``x_T + K u_h,T`` (m)."""
        features = check_windows(self.name, self.layout, features, np.float64)
        x_t = features[:, -1, self.layout.group("x")]  # (B, d) m
        u_t = features[:, -1, self.layout.group("u_h")]  # (B, d) N
        target = x_t + self.gain * u_t
        return np.repeat(target[:, None, :], self.layout.horizon, axis=1)


class _SampleHistory:
    """The last ``L + 1`` samples of B streams: O(1) per step, for the rollouts' ``step``."""

    def __init__(self, layout: FeatureLayout, depth: int) -> None:
        self.layout = layout
        self.depth = depth
        self.buf = np.zeros((1, depth, layout.n_features))
        self.count = 0

    def reset(self, batch: int) -> None:
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        self.buf = np.zeros((batch, self.depth, self.layout.n_features))
        self.count = 0

    def push(self, features_t: np.ndarray, name: str) -> np.ndarray:
        """Append (B, 4*dof) samples and return the (B, depth, 4*dof) history.

        The first sample stands in for the missing ones while fewer than ``depth`` have
        arrived, so streaming equals the window form once ``depth`` samples came.
        """
        s = np.asarray(features_t, dtype=np.float64)
        if s.shape != (self.buf.shape[0], self.layout.n_features):
            raise ValueError(
                f"{name}: features_t must have shape ({self.buf.shape[0]}, "
                f"{self.layout.n_features}) after reset({self.buf.shape[0]}), got {s.shape}"
            )
        if self.count == 0:
            self.buf[:] = s[:, None, :]
        else:
            self.buf = np.roll(self.buf, -1, axis=1)
            self.buf[:, -1] = s
        self.count += 1
        return self.buf


class PhysicalRollout:
    """``x_T + xd_T * g_j + a_T * c_j``: constant acceleration or the impedance rollout.

    ``a_T = (xd_T - xd_{T-L}) / (L dt)``, L = ``acc_samples``. Also a streaming predictor
    (``reset`` / ``step``): it keeps only the last L + 1 samples, O(1) per step, and equals
    the window form once L + 1 samples have arrived.

    With ``force="human"`` (impedance only) the held force is the measured human force
    ``u_h`` alone instead of the kinematic ``M a_T + C xd_T``: exact when the robot adds no
    effort of its own (MG); under CGT the kinematic estimate carries the robot's effort u_r
    too, which the window's features do not hold.
    """

    def __init__(
        self,
        rollout: str,
        layout: FeatureLayout,
        *,
        robot: RolloutRobot | None = None,
        acc_samples: int = ACC_SAMPLES,
        force: str = "kinematic",
    ) -> None:
        if rollout not in ("constant-acceleration", "impedance"):
            raise ValueError(
                f"PhysicalRollout: rollout must be 'constant-acceleration' or 'impedance', "
                f"got {rollout!r}"
            )
        if force not in ("kinematic", "human"):
            raise ValueError(f"{rollout}: force must be 'kinematic' or 'human', got {force!r}")
        if force == "human" and rollout != "impedance":
            raise ValueError("force='human' needs the impedance rollout (it divides by C)")
        self.name = rollout
        self.layout = layout
        self.rollout = rollout
        self.robot = robot or RolloutRobot()
        self.acc_samples = check_acc_samples(acc_samples, layout, rollout)
        self.force = force
        self.g, self.c = rollout_coefficients(rollout, layout, robot=self.robot)
        if force == "human":
            tau = self.robot.tau(layout.dof)[None, :]
            t = np.arange(1, layout.horizon + 1)[:, None] * layout.dt
            decay = tau * (1.0 - np.exp(-t / tau))  # (N, d) s
            self._g_v = decay  # coefficient of xd_T
            self._g_f = (t - decay) / self.robot.damping_vector(layout.dof)[None, :]
        self._history = _SampleHistory(layout, self.acc_samples + 1)

    def for_episode(self, ep: Episode) -> PhysicalRollout:
        """The same rollout with the episode's own robot (its metadata), if it stores one."""
        if self.rollout != "impedance" or ep.meta.robot_mass is None:
            return self
        return PhysicalRollout(
            self.rollout,
            self.layout,
            robot=RolloutRobot.of_episode(ep, self.robot),
            acc_samples=self.acc_samples,
            force=self.force,
        )

    def _from_history(self, h: np.ndarray) -> np.ndarray:
        """(B, >= L + 1, 4*dof) most recent samples -> (B, N, dof) forecast (m)."""
        lay = self.layout
        x_t = h[:, -1, lay.group("x")][:, None, :]  # (B, 1, d)
        v_t = h[:, -1, lay.group("xd")][:, None, :]
        if self.force == "human":
            u_t = h[:, -1, lay.group("u_h")][:, None, :]
            return x_t + v_t * self._g_v[None] + u_t * self._g_f[None]
        v_l = h[:, -1 - self.acc_samples, lay.group("xd")][:, None, :]
        a_t = (v_t - v_l) / (self.acc_samples * lay.dt)
        return x_t + v_t * self.g[None] + a_t * self.c[None]

    def predict(self, features: np.ndarray, ref_future: np.ndarray | None = None) -> np.ndarray:
        """(B, k, 4*dof) windows -> (B, N, dof) rolled-out positions (m)."""
        features = check_windows(self.name, self.layout, features, np.float64)
        return self._from_history(features)

    def reset(self, batch: int = 1) -> None:
        """Start ``batch`` new streams."""
        self._history.reset(batch)

    def step(self, features_t: np.ndarray) -> np.ndarray:
        """(B, 4*dof) current samples -> (B, N, dof) forecasts (m); O(1) per step."""
        return self._from_history(self._history.push(features_t, self.name))


def make_baseline(
    name: str,
    layout: FeatureLayout,
    *,
    robot: RolloutRobot | None = None,
    acc_samples: int = ACC_SAMPLES,
) -> Predictor:
    """A baseline by name (see :data:`BASELINES`).

    Args:
        name: ``hold``, ``constant-velocity``, ``nominal``, ``constant-acceleration``,
            ``impedance`` or ``human-target``.
        layout: Feature layout.
        robot: The ``impedance`` rollout's M and C (None: the paper's); an episode that
            stores its own robot overrides it in :func:`phri_intent.predict.evaluate.evaluate`.
        acc_samples: Samples of the acceleration estimate of the two rollouts.
    """
    if name == "hold":
        return HoldPosition(layout)
    if name == "constant-velocity":
        return ConstantVelocity(layout)
    if name == "nominal":
        return NominalReference(layout)
    if name in ("constant-acceleration", "impedance"):
        return PhysicalRollout(name, layout, robot=robot, acc_samples=acc_samples)
    if name == "human-target":
        return HumanTargetEstimate(layout)
    raise ValueError(f"unknown baseline {name!r}; allowed: {list(BASELINES)}")


def intention_errors(
    predictor: Predictor, windows: Windows, horizons: Sequence[int] = HORIZONS
) -> dict[int, tuple[float, float]]:
    """Score a predictor against the ground-truth intention (simulated data only).

    Args:
        predictor: Any predictor.
        windows: Windows whose ``intent_future`` is finite (simulated episodes).
        horizons: Horizons H (samples) to score.

    Returns:
        ``{H: (e_rms, e_max)}`` of the forecast against ``intent_future`` (m), pooled over
        the windows given.

    Raises:
        ValueError: The windows carry no ground-truth intention (real recordings).
    """
    if len(windows) == 0:
        raise ValueError("no windows to score")
    if not np.all(np.isfinite(windows.intent_future)):
        raise ValueError(
            "windows have no ground-truth intention (intent_future is NaN); only simulated "
            "episodes can be scored against the intention"
        )
    pred = predictor.predict(windows.features, windows.ref_future)
    return horizon_errors(pred, windows.intent_future, horizons)
