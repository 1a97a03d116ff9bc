"""What both lifecycle nodes share: autostart and the process main loop."""

from __future__ import annotations

import sys
from typing import Callable

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn


class AutostartMixin:
    """Configure at startup, then try to activate once a second until it succeeds.

    Call :meth:`_start_autostart` from ``__init__``; the lifecycle still works by hand
    (``ros2 lifecycle set``) when the ``autostart`` parameter is false.
    """

    def lifecycle_state(self) -> str:
        """Current lifecycle state label (unconfigured, inactive, active, finalized)."""
        return self._state_machine.current_state[1]

    def _start_autostart(self) -> None:
        self._autostart_timer = self.create_timer(0.01, self._autostart)

    def _autostart(self) -> None:
        if not self.context.ok():  # shutting down (Ctrl-C)
            self._autostart_timer.cancel()
            return
        state = self.lifecycle_state()
        if state == "unconfigured":
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                self._autostart_timer.cancel()  # the configuration errors were logged: fix them
                return
            self._autostart_timer.timer_period_ns = int(1e9)
        elif state == "inactive":
            if self.trigger_activate() == TransitionCallbackReturn.SUCCESS:
                self._autostart_timer.cancel()
        else:
            self._autostart_timer.cancel()


def run(make_node: Callable[[], LifecycleNode], args=None, on_exit: Callable[[LifecycleNode], None] = None) -> None:
    """rclpy init, spin ``make_node()`` on a single-threaded executor, clean exit on Ctrl-C."""
    # Nodes with a second executor thread share the GIL with it; the default 5 ms switch
    # interval would make one wait a whole control period for the other.
    sys.setswitchinterval(2e-4)
    rclpy.init(args=args)
    node = make_node()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # Ctrl-C shuts the context down between two waits of the executor; any other
        # RCL error is real.
        if node.context.ok():
            raise
    finally:
        if on_exit is not None:
            on_exit(node)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
