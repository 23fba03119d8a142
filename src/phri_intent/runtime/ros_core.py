"""The ROS-free core of the ``phri-intent ros`` node: messages in, one forecast per period out.

Everything that does not need a ROS client library lives here, so that the ROS 1 node
(:mod:`phri_intent.runtime.ros`) is a thin adapter and a ROS 2 one would be another:

* **Configuration**: :class:`NodeConfig` (frozen, validated), from ROS parameters and/or
  the ``[ros]`` table of a TOML file (:meth:`NodeConfig.from_dict`, :meth:`from_toml`).
* **Conversion**: a message is read by the dotted field names of the project's
  :class:`~phri_intent.data.csv_logs.TopicMapping` (``pose.position.x``, ...), the same
  names the CSV and bag readers use, with plain ``getattr``: any object with those
  attributes works (rospy and rclpy messages alike; ``header.stamp`` may have
  ``secs / nsecs`` (ROS 1) or ``sec / nanosec`` (ROS 2)).
* **Scheduling** (:class:`NodeCore`): the pose topic (``/current_pose``) drives the
  loop. Each pose message is one control step, and one forecast is made per step once
  every other topic has caught up with its stamp: a message with the same stamp is used
  as it is, otherwise the topic is linearly interpolated at the pose stamp (as the log
  readers align topics, :func:`~phri_intent.data.csv_logs.align_onto`), so a replayed
  recording gives exactly the offline forecasts. A step whose other topics have not
  caught up within ``sync_timeout_s`` (receive time) takes their latest value, or NaN
  when that is older than ``stale_after_s``. The authors' controllers publish one pose
  per control cycle, so by default every pose is a step; for a faster driver
  ``min_period_s`` skips poses stamped closer than that to the last step (not by
  default: the recordings' stamps are 2.5 ms to 18.6 ms apart around the 8 ms period).
* **Faults**, none of which raises: a message in the wrong frame is dropped; a
  non-finite wrench (or any non-finite input) is handed on as NaN, so the
  :class:`~phri_intent.runtime.online.OnlinePredictor` drops the sample and answers
  with its fallback; a pose stamp that goes back resets the history (a new episode,
  e.g. a looping bag or a restarted simulator); duplicate stamps are ignored.
* **Watchdog** (:meth:`NodeCore.tick`, called once per control period by the adapter):
  when no pose has been received for more than ``stale_after_s`` (default 50 ms, about
  6 periods) the node switches to the *watchdog* mode and publishes a hold-position
  forecast (the last measured position over the whole horizon) every period, until
  poses come back. Topics that never published are reported while the node waits.
  Every switch of mode (``waiting``, ``model``, ``fallback``, ``watchdog``) is an event
  in :attr:`NodeOutput.events` / :meth:`NodeCore.drain_events`, which the adapter logs
  and publishes as diagnostics.
"""

from __future__ import annotations

import math
import tomllib
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from phri_intent.data.csv_logs import MAPPED_FIELDS, ChannelSpec, TopicMapping, quaternion_to_rpy
from phri_intent.runtime.online import Forecast, OnlineInputError, OnlinePredictor
from phri_intent.runtime.wrench import WrenchConditioner, WrenchConfig, WrenchFrameError

#: Modes the node reports.
MODES: tuple[str, ...] = ("waiting", "model", "fallback", "watchdog")
BACKENDS: tuple[str, ...] = ("torch", "onnx")
#: Most messages kept per topic for the alignment onto the pose stamps (8 s at 125 Hz);
#: messages before the last step's stamp are pruned, so normally 1 or 2 are kept.
_HISTORY = 1000
#: Poses waiting for the other topics before the oldest is forced through (a memory
#: bound; steps are normally forced by ``sync_timeout_s``, in receive time, so a burst of
#: queued callbacks after a stall does not force them).
_MAX_PENDING = 125


class MessageError(ValueError):
    """A message lacks a mapped field or a usable header stamp."""


# ------------------------------------------------------------------------ configuration
@dataclass(frozen=True)
class NodeConfig:
    """Settings of the ROS node (ROS parameters ``~name`` or TOML ``[ros]`` keys).

    Attributes:
        model: Checkpoint (``.pt``) of a window or streaming predictor.
        backend: ``torch`` or ``onnx`` (exported to ONNX Runtime at start, one thread).
        threads: Threads of the backend (>= 1).
        mapping: Input topics and message fields (the log readers' mapping; the four
            inputs default to ``/current_pose``, ``/current_velocity``,
            ``/human_wrench``, ``/robot_ref_pos``). ROS remapping works on top of it.
        target_topic: PoseArray of the forecast over the horizon (the authors' MPC reads
            ``/human_target``).
        point_topic: PoseStamped of the point the CGT controller uses
            (``horizon[reference_index]``).
        alpha_topic: Float32 topic of the assistance level, published when ``alpha`` is
            set.
        alpha: The assistance level to publish each period (in [0, 1]), or None: none.
        diagnostics_topic: ``diagnostic_msgs/DiagnosticArray`` topic.
        fallback: Baseline of the OnlinePredictor (``hold``, ``constant-velocity``).
        reference_index: 0-based horizon index of the CGT point (19: the 20th).
        gap_factor: Gaps above ``gap_factor * dt`` are lost samples (filled in). 2.5 (20
            ms): the shared recordings have gaps up to 18.6 ms with consecutive
            ``header.seq``, i.e. jitter, not loss.
        max_fill: Most lost samples filled in before the history restarts.
        stale_after_s: Watchdog limit (s): a pose older than this trips the watchdog; an
            other topic older than this at a step is handed on as NaN.
        sync_timeout_s: How long (s, receive time) a step waits for the other topics.
        min_period_s: Poses stamped closer than this to the last step are skipped (s;
            0: every pose is a step).
        input_frame: Frame the pose, velocity and reference messages must be in, or None.
        wrench: Wrench conditioning (tare, deadband, low-pass, frame check).
    """

    model: str
    backend: str = "torch"
    threads: int = 1
    mapping: TopicMapping = field(default_factory=TopicMapping)
    target_topic: str = "/human_target"
    point_topic: str = "/human_target_point"
    alpha_topic: str = "/alpha"
    alpha: float | None = None
    diagnostics_topic: str = "/diagnostics"
    fallback: str = "constant-velocity"
    reference_index: int = 19
    gap_factor: float = 2.5
    max_fill: int = 25
    stale_after_s: float = 0.05
    sync_timeout_s: float = 0.02
    min_period_s: float = 0.0
    input_frame: str | None = None
    wrench: WrenchConfig = field(default_factory=WrenchConfig)

    def __post_init__(self) -> None:
        def bad(name: str, want: str) -> ValueError:
            return ValueError(f"parameter {name!r}: expected {want}, got {getattr(self, name)!r}")

        if not isinstance(self.model, str) or not self.model:
            raise bad("model", "a checkpoint path")
        if self.backend not in BACKENDS:
            raise bad("backend", f"one of {list(BACKENDS)}")
        if isinstance(self.threads, bool) or not isinstance(self.threads, int) or self.threads < 1:
            raise bad("threads", "an int >= 1")
        for name in ("target_topic", "point_topic", "alpha_topic", "diagnostics_topic"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise bad(name, "a non-empty topic name")
        if self.alpha is not None and not (
            isinstance(self.alpha, int | float) and 0.0 <= self.alpha <= 1.0
        ):
            raise bad("alpha", "a number in [0, 1] or none")
        if self.fallback not in ("hold", "constant-velocity", "nominal"):
            raise bad("fallback", "'hold', 'constant-velocity' or 'nominal'")
        if isinstance(self.reference_index, bool) or not isinstance(self.reference_index, int):
            raise bad("reference_index", "an int")
        if self.reference_index < 0:
            raise bad("reference_index", "an int >= 0")
        for name in ("gap_factor", "stale_after_s", "sync_timeout_s", "min_period_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise bad(name, "a finite number")
        if not self.gap_factor > 1.0:
            raise bad("gap_factor", "a number > 1 (a multiple of dt)")
        if not self.stale_after_s > 0:
            raise bad("stale_after_s", "a time > 0 s")
        if not self.sync_timeout_s >= 0:
            raise bad("sync_timeout_s", "a time >= 0 s")
        if not self.min_period_s >= 0:
            raise bad("min_period_s", "a time >= 0 s")
        if isinstance(self.max_fill, bool) or not isinstance(self.max_fill, int):
            raise bad("max_fill", "an int >= 0")
        if self.max_fill < 0:
            raise bad("max_fill", "an int >= 0")
        if self.input_frame is not None and not isinstance(self.input_frame, str):
            raise bad("input_frame", "a frame name or none")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, where: str = "ros parameters") -> NodeConfig:
        """Build from flat parameters; ``mapping`` and ``wrench`` may be nested tables.

        Unknown keys are an error naming them. ROS-style empty strings mean None for
        ``alpha`` and ``input_frame``.
        """
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"{where}: unknown parameter(s) {unknown}; allowed: {sorted(names)}")
        kw: dict[str, Any] = dict(d)
        for opt in ("alpha", "input_frame"):
            if kw.get(opt) == "":
                kw[opt] = None
        if "model" not in kw:
            raise ValueError(f"{where}: parameter 'model' (a checkpoint path) is required")
        if "mapping" in kw and not isinstance(kw["mapping"], TopicMapping):
            kw["mapping"] = TopicMapping.from_dict(kw["mapping"], where=f"{where}: mapping")
        if "wrench" in kw and not isinstance(kw["wrench"], WrenchConfig):
            w = dict(kw["wrench"])
            if w.get("cutoff_hz") in ("", 0, 0.0):
                w["cutoff_hz"] = None
            if w.get("frame_id") == "":
                w["frame_id"] = None
            kw["wrench"] = WrenchConfig.from_dict(w, where=f"{where}: wrench")
        try:
            return cls(**kw)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{where}: {e}") from e

    @classmethod
    def from_toml(cls, path: str | Path, overrides: Mapping[str, Any] | None = None) -> NodeConfig:
        """Read the ``[ros]`` table of a TOML file, then apply ``overrides`` (ROS params).

        A nested override (``wrench``, ``mapping``) is merged key by key into the table.
        """
        path = Path(path)
        try:
            doc = tomllib.loads(path.read_text())
        except FileNotFoundError as e:
            raise ValueError(f"parameter 'config': {path}: no such file") from e
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"{path}: not valid TOML: {e}") from e
        table = dict(doc.get("ros", {}))
        for k, v in (overrides or {}).items():
            if isinstance(v, Mapping) and isinstance(table.get(k), Mapping):
                table[k] = {**table[k], **v}
            else:
                table[k] = v
        return cls.from_dict(table, where=f"{path} [ros] + ROS parameters")


# ------------------------------------------------------------------------ conversion
def stamp_of(msg: Any) -> tuple[int, int]:
    """``(sec, nsec)`` of a message's ``header.stamp`` (ROS 1 or ROS 2 field names)."""
    stamp = getattr(getattr(msg, "header", None), "stamp", None)
    if stamp is None:
        raise MessageError(f"message {type(msg).__name__} has no header.stamp")
    sec = getattr(stamp, "secs", getattr(stamp, "sec", None))
    nsec = getattr(stamp, "nsecs", getattr(stamp, "nanosec", None))
    if sec is None or nsec is None:
        raise MessageError(f"header.stamp {stamp!r} has no secs/nsecs (or sec/nanosec)")
    return int(sec), int(nsec)


def stamp_seconds(sec: int, nsec: int) -> float:
    """A stamp in seconds, computed as the log readers do (so times agree bit for bit)."""
    return float(sec) + 1e-9 * float(nsec)


def frame_of(msg: Any) -> str:
    """The message's ``header.frame_id`` ('' when it has none)."""
    return str(getattr(getattr(msg, "header", None), "frame_id", "") or "")


def _field(msg: Any, dotted: str) -> float:
    obj = msg
    for part in dotted.split("."):
        if not hasattr(obj, part):
            raise MessageError(f"message {type(msg).__name__} has no field {dotted!r}")
        obj = getattr(obj, part)
    return float(obj)


def channel_value(msg: Any, spec: ChannelSpec) -> np.ndarray:
    """(n_axes,) values of one channel from one message (quaternion -> roll, pitch, yaw).

    Online there is no unwrapping over time (the offline readers unwrap roll/pitch/yaw),
    so a 6-DoF angle near +-pi can differ from the offline one by 2 pi.
    """
    vals = [_field(msg, f) for f in spec.fields]
    if spec.quaternion is not None:
        q = np.array([[_field(msg, f) for f in spec.quaternion]])
        vals.extend(quaternion_to_rpy(q)[0].tolist())
    return np.asarray(vals, dtype=np.float64)


def rpy_to_quaternion(rpy: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of fixed-axis XYZ roll, pitch, yaw (rad), the inverse of the readers'."""
    r, p, y = (0.5 * float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return np.array(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ]
    )


# ------------------------------------------------------------------------ scheduling
@dataclass(frozen=True, eq=False)
class NodeOutput:
    """What the adapter publishes for one control period.

    Attributes:
        stamp: ``(sec, nsec)`` of the pose the forecast was made at (the watchdog's:
            the last pose's plus the time elapsed), to stamp the messages.
        t: The same stamp in seconds.
        horizon: (N, dof) forecast positions (m); always finite.
        reference: (dof,) the CGT point, ``horizon[reference_index]`` (m).
        source: ``model``, ``fallback`` or ``watchdog``.
        reason: Why the fallback / watchdog was used, or a note; None when all is well.
        position: (3,) position of the last pose message (m): the axes not predicted.
        orientation: (4,) quaternion (x, y, z, w) of the last pose message.
        frame_id: Frame of the last pose message (the forecast's frame).
        events: Mode switches and dropped messages since the last output, as text.
        forecast: The OnlinePredictor's forecast (None for the watchdog's).
    """

    stamp: tuple[int, int]
    t: float
    horizon: np.ndarray
    reference: np.ndarray
    source: str
    reason: str | None
    position: np.ndarray
    orientation: np.ndarray
    frame_id: str
    events: tuple[str, ...] = ()
    forecast: Forecast | None = None


@dataclass
class _Msg:
    t: float
    value: np.ndarray
    recv: float


@dataclass
class _Pose:
    t: float
    stamp: tuple[int, int]
    value: np.ndarray
    recv: float
    position: np.ndarray
    orientation: np.ndarray
    frame_id: str


@dataclass
class NodeStats:
    """Counters reported in the diagnostics."""

    forecasts: int = 0
    model: int = 0
    fallback: int = 0
    watchdog: int = 0
    wrong_frame: int = 0
    bad_message: int = 0
    duplicates: int = 0
    decimated: int = 0
    time_jumps: int = 0
    forced_steps: int = 0
    input_errors: int = 0

    def as_dict(self) -> dict[str, int]:
        """The counters by name."""
        return {f.name: int(getattr(self, f.name)) for f in fields(self)}


class NodeCore:
    """Turns input messages into forecasts, one per control period (see the module).

    Args:
        online: The online predictor (its fallback, gap filling and warm-up are used).
        config: The node's settings (topics, watchdog, frames, wrench conditioning).

    Not thread-safe: an adapter whose callbacks run in several threads holds one lock
    around every call.
    """

    def __init__(self, online: OnlinePredictor, config: NodeConfig) -> None:
        if online.layout.dof != config.mapping.dof:
            raise ValueError(
                f"parameter 'mapping': gives {config.mapping.dof} axes, the model "
                f"{online.predictor.name!r} needs dof={online.layout.dof}"
            )
        self.online = online
        self.config = config
        self.dt = online.layout.dt
        self.wrench = WrenchConditioner(config.wrench, config.mapping.dof)
        self.stats = NodeStats()
        self.mode = "waiting"
        self._events: list[str] = []
        self._start: float | None = None
        self._reported_missing: set[str] = set()
        self._reset_streams()

    # ------------------------------------------------------------------ state
    def _reset_streams(self) -> None:
        self._hist: dict[str, deque[_Msg]] = {
            c: deque(maxlen=_HISTORY) for c in MAPPED_FIELDS if c != "x"
        }
        self._pending: deque[_Pose] = deque()
        self._last_pose: _Pose | None = None  # last accepted pose (scheduling)
        self._last_done: _Pose | None = None  # last pose a forecast was made at

    def topic(self, channel: str) -> str:
        """The input topic of a channel (``x``, ``xd``, ``u_h``, ``x_ref_r``)."""
        return self.config.mapping.channel(channel).topic

    def drain_events(self) -> list[str]:
        """Events (mode switches, dropped messages) not yet handed out; clears them."""
        out, self._events = self._events, []
        return out

    def _event(self, text: str) -> None:
        self._events.append(text)

    def _set_mode(self, mode: str, why: str | None) -> None:
        if mode != self.mode:
            self._event(f"mode {self.mode} -> {mode}" + (f": {why}" if why else ""))
            self.mode = mode

    def request_tare(self) -> None:
        """Measure the wrench bias again (a tare request from a topic or service)."""
        self.wrench.request_tare()
        n = max(self.config.wrench.tare_samples, 1)
        self._event(f"tare requested: bias measured over the next {n} wrench samples")

    # ------------------------------------------------------------------ input
    def on_message(self, channel: str, msg: Any, now: float) -> list[NodeOutput]:
        """Take one message of channel ``x``, ``xd``, ``u_h`` or ``x_ref_r``.

        Args:
            channel: Which input it is.
            msg: The message (any object with the mapped fields and ``header``).
            now: Receive time (s, monotonic or wall clock, as :meth:`tick` gets).

        Returns:
            The outputs of the steps this message completed (usually 0 or 1).
        """
        if self._start is None:
            self._start = now
        spec = self.config.mapping.channel(channel)
        try:
            sec, nsec = stamp_of(msg)
            t = stamp_seconds(sec, nsec)
            frame = frame_of(msg)
            if channel == "u_h":
                raw = channel_value(msg, spec)
                try:
                    value = self.wrench.step(raw, frame)
                except WrenchFrameError as e:
                    self.stats.wrong_frame += 1
                    self._event(f"{spec.topic}: {e}")
                    return []
            else:
                want = self.config.input_frame
                if want is not None and frame.lstrip("/") != want.lstrip("/"):
                    self.stats.wrong_frame += 1
                    self._event(
                        f"{spec.topic}: message in frame {frame!r}, expected input_frame "
                        f"{want!r}: dropped"
                    )
                    return []
                value = channel_value(msg, spec)
        except (MessageError, TypeError, ValueError) as e:
            self.stats.bad_message += 1
            self._event(f"{spec.topic}: unusable message dropped: {e}")
            return []
        if channel == "x":
            return self._on_pose(msg, t, (sec, nsec), value, frame, now)
        hist = self._hist[channel]
        if hist and t <= hist[-1].t:
            if t == hist[-1].t:
                self.stats.duplicates += 1
                return []
            hist.clear()  # time went back on this topic: its old messages are void
        hist.append(_Msg(t, value, now))
        return self._complete(now, force=False)

    def _on_pose(
        self, msg: Any, t: float, stamp: tuple[int, int], value: np.ndarray, frame: str, now: float
    ) -> list[NodeOutput]:
        out: list[NodeOutput] = []
        last = self._last_pose
        if last is not None:
            if t == last.t:
                self.stats.duplicates += 1
                return []
            if t < last.t:
                out += self._complete(now, force=True)
                self.stats.time_jumps += 1
                self._event(
                    f"{self.topic('x')}: time jumped back from {last.t:.4f} s to {t:.4f} s: "
                    "history reset (new episode)"
                )
                self.online.reset()
                self.wrench.reset_filter()
                self._reset_streams()
            elif t - last.t < self.config.min_period_s:
                self.stats.decimated += 1
                return out
        pos = np.array([_get(msg, f"pose.position.{a}", 0.0) for a in "xyz"])
        ori = np.array(
            [_get(msg, f"pose.orientation.{a}", 1.0 if a == "w" else 0.0) for a in "xyzw"]
        )
        pose = _Pose(t, stamp, value, now, pos, ori, frame)
        self._last_pose = pose
        self._pending.append(pose)
        while len(self._pending) > _MAX_PENDING:
            out += self._step(self._pending.popleft(), now, force=True) or []
        out += self._complete(now, force=False)
        return out

    def _value_at(self, channel: str, t: float, force: bool) -> tuple[bool, np.ndarray | None, str]:
        """(ready, value at t, note); value None while waiting; NaN when stale/missing."""
        hist = self._hist[channel]
        nan = np.full(self.config.mapping.dof, np.nan)
        if not hist:
            return (
                (True, nan, f"no message yet on {self.topic(channel)}")
                if force
                else (False, None, "")
            )
        newest = hist[-1]
        if newest.t < t:
            if not force:
                return False, None, ""
            if t - newest.t > self.config.stale_after_s:
                return (
                    True,
                    nan,
                    (
                        f"{self.topic(channel)} stale: last stamp {1e3 * (t - newest.t):.0f} ms "
                        f"before the pose (> stale_after_s={self.config.stale_after_s} s)"
                    ),
                )
            return True, newest.value.copy(), f"{self.topic(channel)} late: latest value held"
        prev: _Msg | None = None
        for m in hist:
            if m.t == t:
                return True, m.value.copy(), ""
            if m.t > t:
                if prev is None:
                    return True, m.value.copy(), ""  # before the first message: hold it
                w = (t - prev.t) / (m.t - prev.t)
                return True, prev.value + w * (m.value - prev.value), ""
            prev = m
        return True, newest.value.copy(), ""  # unreachable: newest.t >= t

    def _complete(self, now: float, force: bool) -> list[NodeOutput]:
        out: list[NodeOutput] = []
        while self._pending:
            pose = self._pending[0]
            timed_out = force or now - pose.recv >= self.config.sync_timeout_s
            step = self._step(pose, now, force=timed_out)
            if step is None:
                break
            self._pending.popleft()
            out += step
        return out

    def _step(self, pose: _Pose, now: float, *, force: bool) -> list[NodeOutput] | None:
        vals: dict[str, np.ndarray] = {"x": pose.value}
        notes: list[str] = []
        for c in ("xd", "u_h", "x_ref_r"):
            ready, v, note = self._value_at(c, pose.t, force)
            if not ready:
                return None
            assert v is not None
            vals[c] = v
            hist = self._hist[c]
            while len(hist) >= 2 and hist[1].t <= pose.t:
                hist.popleft()  # keep the last message at or before this step, for later ones
            if note:
                notes.append(note)
        if notes:
            self.stats.forced_steps += 1
        try:
            fc = self.online.step(pose.t, vals["x"], vals["xd"], vals["u_h"], vals["x_ref_r"])
        except OnlineInputError as e:
            self.stats.input_errors += 1
            self._event(
                f"step at t={pose.t:.4f} s skipped: {e}"
                + (f" ({'; '.join(notes)})" if notes else "")
            )
            return []
        self._last_done = pose
        reason = fc.reason
        if notes:
            reason = "; ".join(notes) + (f"; {reason}" if reason else "")
        self.stats.forecasts += 1
        if fc.source == "model":
            self.stats.model += 1
        else:
            self.stats.fallback += 1
        self._set_mode(fc.source, reason if fc.source == "fallback" else None)
        return [
            NodeOutput(
                stamp=pose.stamp,
                t=pose.t,
                horizon=fc.horizon,
                reference=fc.reference,
                source=fc.source,
                reason=reason,
                position=pose.position,
                orientation=pose.orientation,
                frame_id=pose.frame_id,
                events=tuple(self.drain_events()),
                forecast=fc,
            )
        ]

    # ------------------------------------------------------------------ watchdog
    def tick(self, now: float) -> list[NodeOutput]:
        """Once per control period: complete timed-out steps, run the watchdog.

        Args:
            now: The same clock as the ``now`` handed to :meth:`on_message` (s).

        Returns:
            Outputs of timed-out steps, or the watchdog's hold forecast when no pose has
            come for more than ``stale_after_s``.
        """
        if self._start is None:
            self._start = now
        out = self._complete(now, force=False)
        if out:
            return out
        limit = self.config.stale_after_s
        missing = [c for c in MAPPED_FIELDS if not self._has(c)]
        if missing and now - self._start > limit:
            names = [self.topic(c) for c in missing]
            new = sorted(set(names) - self._reported_missing)
            if new:
                self._event(
                    f"no message yet on {new} after {now - self._start:.2f} s: waiting "
                    "(forecasts need the pose; other topics count as NaN after the timeout)"
                )
                self._reported_missing.update(new)
        last = self._last_done
        if last is None or self._last_pose is None:
            return []
        silent = now - self._last_pose.recv
        if silent <= limit:
            return []
        why = f"{self.topic('x')} silent for {1e3 * silent:.0f} ms > stale_after_s={limit} s"
        self._set_mode("watchdog", why + ": holding the last position")
        self.stats.watchdog += 1
        d, n = self.config.mapping.dof, self.online.layout.horizon
        horizon = np.repeat(last.value[None, :d], n, axis=0)
        elapsed = now - last.recv
        t = last.t + elapsed
        sec = int(math.floor(t))
        return [
            NodeOutput(
                stamp=(sec, int(round((t - sec) * 1e9)) % 1_000_000_000),
                t=t,
                horizon=horizon,
                reference=horizon[self.online.reference_index].copy(),
                source="watchdog",
                reason=why,
                position=last.position,
                orientation=last.orientation,
                frame_id=last.frame_id,
                events=tuple(self.drain_events()),
            )
        ]

    def _has(self, channel: str) -> bool:
        return self._last_pose is not None if channel == "x" else bool(self._hist[channel])

    def status(self) -> dict[str, str]:
        """Key/value diagnostics: mode, counters, wrench bias, taring."""
        d = {"mode": self.mode, **{k: str(v) for k, v in self.stats.as_dict().items()}}
        d["wrench_bias_n"] = np.array2string(self.wrench.bias, precision=4)
        d["taring"] = str(self.wrench.taring)
        d["model"] = str(self.online.predictor.name)
        return d


def _get(msg: Any, dotted: str, default: float) -> float:
    try:
        return _field(msg, dotted)
    except (MessageError, TypeError, ValueError):
        return default


def output_poses(out: NodeOutput, dof: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N, 3) and quaternions (N, 4) of the horizon's poses.

    The predicted axes (x, y[, z]) come from the forecast; the others from the last pose
    message. With dof 6 the orientation is the predicted roll, pitch, yaw.
    """
    n = out.horizon.shape[0]
    pos = np.repeat(out.position[None], n, axis=0)
    pos[:, : min(dof, 3)] = out.horizon[:, : min(dof, 3)]
    if dof >= 6:
        quat = np.stack([rpy_to_quaternion(r) for r in out.horizon[:, 3:6]])
    else:
        quat = np.repeat(out.orientation[None], n, axis=0)
    return pos, quat


# ------------------------------------------------------------------------ building
def build_core(config: NodeConfig) -> NodeCore:
    """Load the model of ``config`` and build the core (the node's start-up, ROS-free).

    Raises:
        ValueError: A parameter is wrong (the message names it), or the model does not
            load (named ``model``).
    """
    import torch

    from phri_intent.predict.checkpoint import load_predictor

    torch.set_num_threads(config.threads)
    try:
        predictor: Any = load_predictor(config.model)
        if config.backend == "onnx":
            from phri_intent.runtime.onnx_backend import to_onnx

            predictor = to_onnx(predictor, threads=config.threads)
    except Exception as e:  # report any load failure as the bad parameter it is
        raise ValueError(f"parameter 'model': {config.model!r} does not load: {e}") from e
    if not config.reference_index < predictor.layout.horizon:
        raise ValueError(
            f"parameter 'reference_index': must be < horizon N={predictor.layout.horizon}, "
            f"got {config.reference_index}"
        )
    online = OnlinePredictor(
        predictor,
        fallback=config.fallback,
        reference_index=config.reference_index,
        gap_factor=config.gap_factor,
        max_fill=config.max_fill,
    )
    return NodeCore(online, config)


# ------------------------------------------------------------------------ replay source
@dataclass(frozen=True)
class ReplayMessage:
    """One message of a recorded trial, as its CSV row has it.

    Attributes:
        channel: ``x``, ``xd``, ``u_h`` or ``x_ref_r``.
        stamp: ``(sec, nsec)`` header stamp.
        receive_time: The recorder's ``Time`` (s).
        frame_id: ``header.frame_id``.
        fields: Every flattened message field of the row (``pose.position.x``, ...).
    """

    channel: str
    stamp: tuple[int, int]
    receive_time: float
    frame_id: str
    fields: dict[str, float]


def trial_messages(folder: str | Path, mapping: TopicMapping | None = None) -> list[ReplayMessage]:
    """The messages of a CSV trial folder, in header-stamp order (pose first on ties).

    Args:
        folder: A trial folder of per-topic CSVs (see :mod:`phri_intent.data.csv_logs`).
        mapping: Files per channel (default planar mapping).

    Raises:
        FileNotFoundError: A topic's CSV is missing.
        ValueError: A CSV lacks the header stamp columns.
    """
    import pandas as pd

    mapping = mapping or TopicMapping()
    folder = Path(folder)
    out: list[tuple[int, int, int, ReplayMessage]] = []
    for order, channel in enumerate(MAPPED_FIELDS):
        path = folder / mapping.channel(channel).file
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such file (channel {channel!r})")
        df = pd.read_csv(path, keep_default_na=False)
        for col in ("header.stamp.secs", "header.stamp.nsecs"):
            if col not in df.columns:
                raise ValueError(f"{path}: no column {col!r}")
        value_cols = [
            c
            for c in df.columns
            if c not in ("Time", "header.seq", "header.frame_id")
            and not c.startswith("header.stamp")
        ]
        secs = df["header.stamp.secs"].to_numpy(dtype=np.int64)
        nsecs = df["header.stamp.nsecs"].to_numpy(dtype=np.int64)
        recv = df["Time"].to_numpy(dtype=np.float64) if "Time" in df.columns else np.zeros(len(df))
        frames = df["header.frame_id"].astype(str).to_numpy() if "header.frame_id" in df else None
        vals = {c: pd.to_numeric(df[c]).to_numpy(dtype=np.float64) for c in value_cols}
        for i in range(len(df)):
            out.append(
                (
                    int(secs[i]),
                    int(nsecs[i]),
                    order,
                    ReplayMessage(
                        channel,
                        (int(secs[i]), int(nsecs[i])),
                        float(recv[i]),
                        "" if frames is None else str(frames[i]),
                        {c: float(v[i]) for c, v in vals.items()},
                    ),
                )
            )
    out.sort(key=lambda r: (r[0], r[1], r[2]))
    return [r[3] for r in out]


__all__ = [
    "MODES",
    "MessageError",
    "NodeConfig",
    "NodeCore",
    "NodeOutput",
    "NodeStats",
    "ReplayMessage",
    "build_core",
    "channel_value",
    "output_poses",
    "rpy_to_quaternion",
    "stamp_of",
    "stamp_seconds",
    "trial_messages",
]
