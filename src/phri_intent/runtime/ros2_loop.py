"""The ROS 2 node's own loop: its inputs taken straight from rclpy's wait set, raw.

rclpy's ``SingleThreadedExecutor`` rebuilds its wait set from every entity of the node,
wraps each callback in a task and converts each message into Python message objects, for
each message: about 0.1 ms a message here, four messages a step, and a step's last
message queues behind the work on the first three. :class:`RawInputs` instead waits on
the input subscriptions only, with one wait set made once, and takes every message that
is ready as its serialized bytes (read by :func:`~phri_intent.runtime.ros2_cdr.read_stamped`);
:func:`spin` runs it, and once per control period (right after a step where one is due)
the node's tick and one ``spin_once(timeout_sec=0)`` of the executor, which serves the
rest: the tare topic and service, the parameter services.

The input subscriptions are kept out of the executor by a callback group that never lets
it run them (:class:`NotInExecutor`). The wait set is rclpy's own
(``rclpy.impl.implementation_singleton.rclpy_implementation.WaitSet``, the calls rclpy's
executors make, unchanged from Humble to Kilted); where an rclpy differs,
``executor:=single-threaded`` runs everything in rclpy's executor as before.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any


class RawInputsUnavailableError(RuntimeError):
    """This rclpy lacks the wait-set calls the loop uses (use ``executor:=single-threaded``)."""


def not_in_executor() -> Any:
    """A callback group whose entities no rclpy executor takes (the loop takes them)."""
    from rclpy.callback_groups import CallbackGroup

    class NotInExecutor(CallbackGroup):
        """Never executable: the entities are waited on and taken by :class:`RawInputs`."""

        def can_execute(self, entity: Any) -> bool:
            del entity
            return False

    return NotInExecutor()


class RawInputs:
    """Raw subscriptions waited on with one wait set of their own.

    Args:
        node: The rclpy node.
        subscriptions: Subscriptions created with ``raw=True`` in the
            :func:`not_in_executor` group.

    Raises:
        RawInputsUnavailableError: This rclpy has no such wait set.
    """

    def __init__(self, node: Any, subscriptions: Sequence[Any]) -> None:
        try:
            from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

            self._ws = _rclpy.WaitSet(len(subscriptions), 0, 0, 0, 0, 0, node.context.handle)
        except (ImportError, AttributeError, TypeError) as e:
            raise RawInputsUnavailableError(
                f"this rclpy has no usable wait set ({e}): set executor:=single-threaded"
            ) from e
        self.context = node.context
        self.subs = list(subscriptions)

    def wait(self, timeout_s: float) -> list[tuple[int, bytes]]:
        """Wait up to ``timeout_s`` for input; every message then ready, in order.

        Returns:
            ``(subscription index, serialized message)`` pairs, per subscription in
            arrival order ([] on a timeout).
        """
        ws = self._ws
        ws.clear_entities()
        for s in self.subs:
            ws.add_subscription(s.handle)
        ws.wait(max(0, int(timeout_s * 1e9)))
        ready = ws.get_ready_entities("subscription")
        out: list[tuple[int, bytes]] = []
        if not ready:
            return out
        for i, s in enumerate(self.subs):
            if s.handle.pointer in ready:
                while (got := s.handle.take_message(s.msg_type, True)) is not None:
                    out.append((i, got[0]))
        return out


def spin(
    inputs: RawInputs,
    executor: Any,
    on_inputs: Callable[[list[tuple[int, bytes]]], bool],
    on_tick: Callable[[], None],
    period_s: float,
) -> None:
    """Run the node until its context shuts down (Ctrl-C: rclpy's signal handler).

    Args:
        inputs: The input subscriptions.
        executor: rclpy's executor holding the node (everything but the inputs).
        on_inputs: Takes the messages of one wake-up; True when a forecast went out.
        on_tick: The node's once-a-period work (watchdog, diagnostics).
        period_s: The control period (s).
    """
    from rclpy.executors import ExternalShutdownException

    context = inputs.context
    next_tick = time.monotonic() + period_s
    while context.ok():
        try:
            msgs = inputs.wait(next_tick - time.monotonic())
        except Exception:
            if not context.ok():
                break  # shut down while waiting
            raise
        stepped = on_inputs(msgs) if msgs else False
        now = time.monotonic()
        # The tick is due, or soon and a step just went out: do it now, while the next
        # step's messages are most of a period away.
        if now >= next_tick or (stepped and next_tick - now < 0.5 * period_s):
            on_tick()
            try:
                executor.spin_once(timeout_sec=0)
            except ExternalShutdownException:
                break
            except Exception:
                # Ctrl-C between the check above and this call: rclpy's signal handler has
                # shut the context down, and the executor cannot build its wait set.
                if not context.ok():
                    break
                raise
            next_tick = max(next_tick + period_s, now + 0.5 * period_s)


__all__ = ["RawInputs", "RawInputsUnavailableError", "not_in_executor", "spin"]
