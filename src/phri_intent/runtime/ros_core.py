"""The ROS-free core of the ``phri-intent ros`` node: messages in, one forecast per period out.

Everything that does not need a ROS client library lives here, so that the ROS 1 node
(:mod:`phri_intent.runtime.ros`) is a thin adapter and a ROS 2 one would be another:

* **Configuration**: :class:`~phri_intent.runtime.ros_config.NodeConfig` (frozen,
  validated), from ROS parameters and/or the ``[ros]`` table of a TOML file.
* **Conversion**: :mod:`phri_intent.runtime.ros_messages` reads a message by the dotted
  field names of the project's :class:`~phri_intent.data.mapping.TopicMapping`.
* **Output**: :class:`~phri_intent.runtime.ros_output.NodeOutput` per period.
* **Scheduling** (:class:`NodeCore`): the pose topic (``/current_pose``) drives the
  loop. Each pose message is one control step, and one forecast is made per step once
  every other topic has caught up with its stamp. The other topics come at their own
  rates (a force sensor at 100 Hz to 1 kHz, not in step with the pose): each is
  linearly interpolated at the pose stamp between its messages around it
  (:class:`~phri_intent.runtime.topic_sync.TopicBuffer`, the arithmetic of the log
  readers' :func:`~phri_intent.data.alignment.align_onto`), so a replayed recording gives
  exactly the offline forecasts. A topic slower than the pose makes a step wait for its
  next message (up to one of its periods). A step whose other topics have not caught up
  within ``sync_timeout_s`` (receive time) takes their latest value, or NaN when that is
  older than ``stale_after_s`` (so a wrench topic silent past the limit gives the
  counted fallback). The authors' controllers publish one pose per control cycle, so by
  default every pose is a step; for a faster driver ``min_period_s`` skips poses stamped
  closer than that to the last step (not by default: the recordings' stamps are 2.5 ms
  to 18.6 ms apart around the 8 ms period).
* **Faults**, none of which raises, each dropped and counted (:class:`NodeStats`, on the
  diagnostics): a message in the wrong frame (``wrong_frame``); one with a non-finite
  value (``non_finite``; the step at its stamp uses the neighbouring messages); one
  without a usable stamp or field (``bad_message``); a duplicate stamp (``duplicates``);
  a stamp out of sequence (``bad_stamp``: back, or forward past ``jump_limit_s``), which
  is held aside and dropped once the stream goes on from its accepted stamps
  (:class:`~phri_intent.runtime.topic_sync.StampGate`), so one bad stamp costs no
  history and no warm-up. Only :data:`CONFIRM_JUMP` poses in a row on a new timeline
  (a looping bag, a restarted simulator) reset the history (``time_jumps``), and then
  they are the first samples of the new episode.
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

import gc
import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from phri_intent.data.mapping import MAPPED_FIELDS
from phri_intent.data.wrench import WrenchConditioner, WrenchFrameError
from phri_intent.runtime.online import OnlineInputError, OnlinePredictor
from phri_intent.runtime.ros_config import NodeConfig
from phri_intent.runtime.ros_messages import (
    MessageError,
    channel_value,
    field_or,
    frame_of,
    stamp_of,
    stamp_seconds,
)
from phri_intent.runtime.ros_output import NodeOutput, NodeStats
from phri_intent.runtime.topic_sync import Stamped, StampGate, TopicBuffer
from phri_intent.runtime.view import ForecastView

#: Modes the node reports.
MODES: tuple[str, ...] = ("waiting", "model", "fallback", "watchdog")
#: Most messages kept per topic for the alignment onto the pose stamps (1 s of a 1 kHz
#: sensor); messages before the last step's stamp are pruned, so normally a few are kept.
_HISTORY = 1000
#: Poses waiting for the other topics before the oldest is forced through (a memory
#: bound; steps are normally forced by ``sync_timeout_s``, in receive time, so a burst of
#: queued callbacks after a stall does not force them).
_MAX_PENDING = 125
#: Messages in a row on a new timeline before a stamp jump is believed (see
#: :class:`~phri_intent.runtime.topic_sync.StampGate`).
CONFIRM_JUMP = 3
_OTHERS = ("xd", "u_h", "x_ref_r")


@dataclass
class _Pose:
    t: float
    stamp: tuple[int, int]
    value: np.ndarray
    recv: float
    position: np.ndarray
    orientation: np.ndarray
    frame_id: str


class NodeCore:
    """Turns input messages into forecasts, one per control period (see the module).

    Args:
        online: The online predictor (its fallback, gap filling and warm-up are used).
        config: The node's settings (topics, watchdog, frames, wrench conditioning).
        view: A live view (:mod:`.view`) given each step's forecast (``--view``), or None.

    Not thread-safe: an adapter whose callbacks run in several threads holds one lock
    around every call.
    """

    def __init__(
        self, online: OnlinePredictor, config: NodeConfig, view: ForecastView | None = None
    ) -> None:
        if online.layout.dof != config.mapping.dof:
            raise ValueError(
                f"parameter 'mapping': gives {config.mapping.dof} axes, the model "
                f"{online.predictor.name!r} needs dof={online.layout.dof}"
            )
        self.online = online
        self.config = config
        self.view = view
        self.dt = online.layout.dt
        #: Largest believed step between two stamps of a stream (s): past it the online
        #: predictor would restart its history anyway (``max_fill`` lost samples).
        self.jump_limit_s = (config.max_fill + 1.5) * self.dt
        self.wrench = WrenchConditioner(config.wrench, config.mapping.dof)
        self.stats = NodeStats()
        self.mode = "waiting"
        self._events: list[str] = []
        self._start: float | None = None
        self._reported_missing: set[str] = set()
        self._gates = {c: StampGate(self.jump_limit_s, CONFIRM_JUMP) for c in MAPPED_FIELDS}
        self._reset_streams()

    # ------------------------------------------------------------------ state
    def _reset_streams(self) -> None:
        dof = self.config.mapping.dof
        self._hist: dict[str, TopicBuffer] = {
            c: TopicBuffer(self.topic(c), dof, _HISTORY) for c in _OTHERS
        }
        for gate in self._gates.values():
            gate.reset()
        self._pending: deque[_Pose] = deque()
        self._last_pose: _Pose | None = None  # last scheduled pose
        self._last_done: _Pose | None = None  # last finite pose a forecast was made at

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
    def reject(self, channel: str, why: str) -> None:
        """Count a message of ``channel`` that could not even be read (``bad_message``)."""
        self.stats.bad_message += 1
        self._event(f"{self.topic(channel)}: unusable message dropped: {why}")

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
            if not math.isfinite(t):
                raise MessageError(f"header.stamp {sec}.{nsec:09d} is not a finite time")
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
        except (MessageError, TypeError, ValueError, OverflowError) as e:
            self.stats.bad_message += 1
            self._event(f"{spec.topic}: unusable message dropped: {e}")
            return []
        if not np.all(np.isfinite(value)):
            # Dropped before it can reach the alignment: the step at its stamp uses the
            # neighbouring messages, as for a lost message.
            self.stats.non_finite += 1
            self._event(f"{spec.topic}: non-finite value {value.tolist()} at t={t:.4f} s: dropped")
            return []
        if channel == "x":
            pos = np.array([field_or(msg, f"pose.position.{a}", 0.0) for a in "xyz"])
            ori = np.array(
                [field_or(msg, f"pose.orientation.{a}", 1.0 if a == "w" else 0.0) for a in "xyzw"]
            )
            return self._on_pose(_Pose(t, (sec, nsec), value, now, pos, ori, frame), now)
        verdict, run = self._gates[channel].check(Stamped(t, value, now))
        hist = self._hist[channel]
        if verdict == "duplicate":
            self.stats.duplicates += 1
            return []
        if verdict == "held":
            self._count_dropped(spec.topic, run)
            return []
        if verdict == "switch":
            self.stats.time_jumps += 1
            last = hist.messages[-1].t if hist else math.nan
            self._event(
                f"{spec.topic}: stamps jumped from {last:.4f} s to {run[0].t:.4f} s "
                f"({len(run)} messages in a row): its history restarts there"
            )
            hist.replace(run)
        else:
            self._count_dropped(spec.topic, run)
            hist.push(Stamped(t, value, now))
        return self._complete(now, force=False)

    def _count_dropped(self, topic: str, dropped: list[Stamped]) -> None:
        if dropped:
            self.stats.bad_stamp += len(dropped)
            self._event(
                f"{topic}: {len(dropped)} message(s) with a stamp out of sequence "
                f"({', '.join(f'{m.t:.4f}' for m in dropped[:3])} s) dropped"
            )

    def _on_pose(self, pose: _Pose, now: float) -> list[NodeOutput]:
        verdict, run = self._gates["x"].check(Stamped(pose.t, pose.value, now, pose))
        if verdict == "duplicate":
            self.stats.duplicates += 1
            return []
        if verdict == "held":
            self._count_dropped(self.topic("x"), run)
            return []
        if verdict == "accept":
            self._count_dropped(self.topic("x"), run)
            return self._schedule(pose, now)
        # A confirmed jump (back: a new episode, a looping bag, a restarted simulator;
        # forward past jump_limit_s: a long pause): the history is void.
        out = self._complete(now, force=True)
        last = self._last_pose.t if self._last_pose is not None else math.nan
        self.stats.time_jumps += 1
        self._event(
            f"{self.topic('x')}: time jumped from {last:.4f} s to {run[0].t:.4f} s "
            f"({len(run)} poses in a row): history reset (new episode)"
        )
        self.online.reset()
        self.wrench.reset_filter()
        self._pending.clear()
        self._last_pose = None
        self._last_done = None
        t_new = run[0].t
        for c in _OTHERS:  # keep what each topic has on the new timeline, if anything
            gate, hist = self._gates[c], self._hist[c]
            if gate.held and abs(gate.held[0].t - t_new) <= self.jump_limit_s:
                hist.replace(gate.held)
                gate.reset(gate.held[-1].t)
            elif not (hist and abs(hist.messages[-1].t - t_new) <= self.jump_limit_s):
                hist.replace([])
                gate.reset()
        for m in run:
            out += self._schedule(m.payload, now)
        return out

    def _schedule(self, pose: _Pose, now: float) -> list[NodeOutput]:
        out: list[NodeOutput] = []
        last = self._last_pose
        if last is not None and pose.t - last.t < self.config.min_period_s:
            self.stats.decimated += 1
            return out
        self._last_pose = pose
        self._pending.append(pose)
        while len(self._pending) > _MAX_PENDING:
            out += self._step(self._pending.popleft(), now, force=True) or []
        out += self._complete(now, force=False)
        return out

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
        stale = self.config.stale_after_s
        for c in _OTHERS:
            ready, v, note = self._hist[c].value_at(pose.t, force=force, stale_after_s=stale)
            if not ready:
                return None
            assert v is not None
            vals[c] = v
            if note:
                notes.append(note)
        for c in _OTHERS:
            self._hist[c].prune(pose.t)  # keep the last message at or before this step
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
        if self.view is not None:
            try:
                x, ref, u_h = vals["x"], vals["x_ref_r"], vals["u_h"]
                self.view.log_step(pose.t, x, fc.horizon, ref, u_h, alpha=self.config.alpha)
            except Exception as e:  # the view must never cost the robot its forecast
                self._event(f"the view failed ({type(e).__name__}: {e}); running on without it")
                self.view = None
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


# ------------------------------------------------------------------------ building
def freeze_heap() -> None:
    """Collect once, then keep every object alive now out of the garbage collector's scans.

    Called by the ROS 2 node once started: a full collection of that heap (~300k objects:
    model, ONNX Runtime, ROS) costs ~145 ms here. Frozen (:func:`gc.freeze`), only what the
    node allocates while it runs is scanned: in the core's replay of a trial the p99.9
    step went from 2.1 to 0.74 ms and the slowest from 7.0 to 1.8 ms.
    """
    gc.collect()
    gc.freeze()


def build_core(config: NodeConfig, view: ForecastView | None = None) -> NodeCore:
    """Load the model of ``config`` and build the core (the node's start-up, ROS-free).

    ``view``: a live view given each step's forecast (``--view``), or None.

    Raises:
        ValueError: A parameter is wrong (the message names it), or the model does not
            load (named ``model``).
    """
    # Lazy: the core itself runs on any predictor object without torch (the ROS adapter and
    # the tests build it so); only a node that loads its model from a file needs torch.
    import torch

    from phri_intent.predict.load import load_predictor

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
    return NodeCore(online, config, view)


__all__ = ["CONFIRM_JUMP", "MODES", "NodeCore", "build_core", "freeze_heap"]
