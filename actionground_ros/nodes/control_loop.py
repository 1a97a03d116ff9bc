"""actionground_node's control loop: its inputs and its command timer on a wait set of their own.

Every topic input of the node (actions, joint states, scene poses, and ``/clock`` with
``use_sim_time``) and the command timer are handled here, on a thread of their own that waits on
just those entities and drains what is queued at each wake-up, as ros2_control and MoveIt Servo
keep their loops off the executor. rclpy's executor rebuilds a wait set of every entity in
Python at each wake-up (about 1 ms of CPU on the 2-core test machine), which at the robot rate
cost more than the refinement and made an action wait for the GIL.

Private rclpy API (checked against rclpy 7.1.x of ROS 2 Jazzy: the PyPI wheels ros-jazzy-rclpy
7.1.6 / rclpy 7.1.5 this package installs):

* ``rclpy.impl.implementation_singleton.rclpy_implementation.WaitSet`` (its constructor's entity
  counts, ``clear_entities``, ``add_subscription`` / ``add_timer`` / ``add_guard_condition``,
  ``wait`` [ns], ``get_ready_entities``);
* ``Subscription.handle.take_message(msg_type, raw)`` and ``.handle.pointer``;
  ``Timer.handle.is_timer_ready`` / ``call_timer`` / ``pointer``;
* QoS event handlers' ``add_to_wait_set`` / ``is_ready`` / ``take_data`` / ``callback``;
* in the node: ``TimeSource._clock_sub`` / ``_subscribe_to_clock_topic`` (``/clock`` moved here).

The public-API fallback, should these change: spin the helper node that owns these entities
(``actionground_node_control``) with a ``SingleThreadedExecutor`` in this thread
(``spin_once(timeout_sec=0.1)`` until stopped), the same callbacks and the tick as its timer
callback. It behaves the same and costs the executor's ~1 ms per wake-up.
"""

from __future__ import annotations

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

def run(node, drain: int) -> None:
    """The control loop of ``node`` (an ActionGroundNode), in its control thread, until
    ``node._control_stop`` is set or the context shuts down.

    Args:
        drain: Messages taken per subscription per wake-up, at most (the node's input queues'
            depth): a publisher faster than the loop must not starve the tick, which also runs
            the watchdogs.
    """
    # No signal guard condition: a Ctrl-C is the main thread's (nodes/runtime.run, which stops
    # this loop through _control_stop and _control_wake); rclpy's signal thread must not walk a
    # list this thread frees from.
    timer = node._control_timer
    subs = node._control_subs
    actions = (node._on_action, node._on_action_stamped, node._on_pose_target)
    states = [(sub, cb) for sub, cb in subs if cb not in actions and cb not in (node._on_object, node._on_target)]
    try:
        events = node._control_events
        wait_set = _rclpy.WaitSet(len(subs), 1, 1, 0, 0, len(events), node.context.handle)
        while not node._control_stop.is_set() and node.context.ok():
            wait_set.clear_entities()
            for sub, _ in subs:
                wait_set.add_subscription(sub.handle)
            wait_set.add_timer(timer.handle)
            wait_set.add_guard_condition(node._control_wake.handle)
            for handler in events:
                handler.add_to_wait_set(wait_set)
            wait_set.wait(int(0.1e9))
            if node._control_stop.is_set():
                break
            for handler in events:  # rare: a QoS event (taken, so the wait does not wake again)
                if handler.is_ready(wait_set):
                    data = handler.take_data()
                    if data is not None:
                        handler.callback(data)
            ready = wait_set.get_ready_entities("subscription")
            # Inputs first, so that a tick due at the same wake-up uses them.
            for sub, callback in subs:
                if sub.handle.pointer not in ready:
                    continue
                # Drain what is queued (at most a queue's depth: a publisher faster than
                # this loop must not starve the tick, which also runs the watchdogs).
                for _ in range(drain):
                    if node._control_stop.is_set():
                        break
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                    if taken is None:
                        break
                    if callback in actions:
                        # A burst of actions takes a while to refine: states (and /clock)
                        # that arrived meanwhile are taken before each, so the last one of
                        # the burst is not refined from a state the burst itself made old.
                        take_queued(states, drain)
                    callback(taken[0])
            if node._control_stop.is_set():
                break
            if timer.handle.pointer in wait_set.get_ready_entities("timer") and timer.handle.is_timer_ready():
                timer.handle.call_timer()
                node._on_tick()
            node._prepare_state()
    except Exception as exc:
        # Stopping (cleanup, Ctrl-C): entities may go away under the last wake-up. Otherwise
        # a control loop that stops must not look alive: end the process with the reason.
        if node.context.ok() and not node._control_stop.is_set():
            node._die(f"{type(exc).__name__}: {exc}")


def take_queued(subs, drain: int) -> None:
    """Take what is queued on ``subs`` now (non-blocking; at most ``drain`` each)."""
    for sub, callback in subs:
        for _ in range(drain):
            taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is None:
                break
            callback(taken[0])


def serve(context, subs, timers, stop, wake, drain: int, on_error) -> None:
    """A loop of the same kind for another node (piper_can_bridge): wait on just ``subs``
    (``(Subscription, callback)``) and ``timers`` (``(Timer, callback)``) of a node that is not
    spun, drain at most ``drain`` messages per subscription per wake-up, then run the due timers,
    until ``stop`` (a ``threading.Event``; set it and trigger the guard condition ``wake``) or the
    context shuts down. An exception from a callback ends the loop through ``on_error(exc)``
    (unless stopping). The same private rclpy API as :func:`run`."""
    try:
        wait_set = _rclpy.WaitSet(len(subs), 1, len(timers), 0, 0, 0, context.handle)
        while not stop.is_set() and context.ok():
            wait_set.clear_entities()
            for sub, _ in subs:
                wait_set.add_subscription(sub.handle)
            for timer, _ in timers:
                wait_set.add_timer(timer.handle)
            wait_set.add_guard_condition(wake.handle)
            wait_set.wait(int(0.1e9))
            if stop.is_set():
                break
            ready = wait_set.get_ready_entities("subscription")
            for sub, callback in subs:
                if sub.handle.pointer not in ready:
                    continue
                for _ in range(drain):
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                    if taken is None:
                        break
                    callback(taken[0])
            ready = wait_set.get_ready_entities("timer")
            for timer, callback in timers:
                if timer.handle.pointer in ready and timer.handle.is_timer_ready():
                    timer.handle.call_timer()
                    callback()
    except Exception as exc:  # noqa: BLE001 - handed to the node: a loop that stops must not look alive
        if context.ok() and not stop.is_set():
            on_error(exc)
