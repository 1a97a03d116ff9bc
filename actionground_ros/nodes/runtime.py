"""What both lifecycle nodes share: autostart and the process main loop."""

from __future__ import annotations

import faulthandler
import signal
import sys
import threading
from typing import Callable

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.signals import SignalHandlerOptions

from actionground_ros.core import ConfigError

#: Longest wait of the main thread's executor [s]: how soon a Ctrl-C or SIGTERM is taken.
SIGNAL_LATENCY = 0.1


class AutostartMixin:
    """Configure at startup, then try to activate once a second until it succeeds.

    Call :meth:`_start_autostart` from ``__init__``; the lifecycle still works by hand
    (``ros2 lifecycle set``) when the ``autostart`` parameter is false.
    """

    def _LifecycleNodeMixin__change_state(self, transition_id: int) -> TransitionCallbackReturn:
        # rclpy's change_state service passes any id to rcl, which raises for a transition the
        # current state does not have; the exception escapes the service callback and ends the
        # process (a bad request from `ros2 lifecycle set` must be refused, not kill the node).
        # Checked here, where every transition (service, trigger_*, autostart) passes.
        available = {t[0] for t in self._state_machine.available_transitions}
        if transition_id not in available:
            self.get_logger().warning(
                f"lifecycle transition {transition_id} refused: not available from state "
                f"'{self.lifecycle_state()}' (available: {sorted(available)})")
            return TransitionCallbackReturn.FAILURE
        return super()._LifecycleNodeMixin__change_state(transition_id)

    def lifecycle_state(self) -> str:
        """Current lifecycle state label (unconfigured, inactive, active, finalized)."""
        return self._state_machine.current_state[1]

    def destroy_node(self) -> None:
        # rclpy's LifecycleNode (Jazzy, 7.1.6) does not destroy its state machine, which owns
        # the lifecycle services (change_state, get_state, ...) and the transition_event
        # publisher and holds the node, and through it the context's DDS participant: a
        # destroyed node stayed on the graph with those services until the garbage collector
        # freed the Python object. In one test process, bridge after bridge, a new bridge's
        # clients met 1-33 dead /piper_can_bridge/get_state servers besides the live one, and
        # each closed rig kept its participant (8 threads); see test_runtime.
        super().destroy_node()
        self._state_machine.destroy_when_not_in_use()

    def shutdown_on_exit(self) -> None:
        """The lifecycle shutdown transition, from inactive or active (what the process does
        before it exits on a signal): a node that streams brakes to rest through its limiter
        first, as a ``ros2 lifecycle set ... shutdown`` would, rather than stop at speed."""
        if self.lifecycle_state() not in ("inactive", "active"):
            return  # unconfigured (nothing to stop), finalized, or interrupted mid-transition
        try:
            self.trigger_shutdown()
        except Exception as exc:  # noqa: BLE001 - the process exits anyway: say why, go on
            self.get_logger().error(f"exit: the shutdown transition failed ({type(exc).__name__}: {exc})")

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


class SpinThread:
    """Spin an executor on a thread of its own until :meth:`stop`, which takes the thread out
    of the executor before shutting it down.

    rclpy's ``Executor.shutdown()`` (checked on Jazzy's rclpy 7.1.5/7.1.6) neither stops nor
    waits for a ``spin()`` running on another thread: its wait for outstanding work is skipped
    (it tests ``_is_shutdown`` right after setting it), and it destroys the executor's guard
    conditions under the spinning thread, which then dies with ``AttributeError: 'NoneType'
    object has no attribute 'handle'``. Here the thread spins in short ``spin_once`` steps and
    checks a stop flag between them; ``stop`` sets it, wakes the wait, joins, then shuts down.

    Args:
        executor: The executor, with its nodes added.
        step: Longest wait of one ``spin_once`` [s] (how long ``stop`` may wait for it).
        on_error: Called with an exception a callback raised while the context is still ok
            (the default re-raises it on the thread, where the thread excepthook reports it).
    """

    def __init__(self, executor, step: float = 0.05, on_error: Callable[[BaseException], None] = None):
        self.executor = executor
        self.step = float(step)
        self.on_error = on_error
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="spin", daemon=True)

    def start(self) -> "SpinThread":
        self._thread.start()
        return self

    def is_alive(self) -> bool:
        return self._thread.is_alive()

    def _run(self) -> None:
        context = self.executor.context
        try:
            while not self._stop.is_set() and context.ok():
                self.executor.spin_once(timeout_sec=self.step)
        except ExternalShutdownException:
            pass  # the context was shut down under it: nothing more to spin
        except BaseException as exc:  # noqa: BLE001 - handed over or re-raised, never swallowed
            if not context.ok():
                return  # a shutdown from another thread surfaced as an error of rcl
            if self.on_error is None:
                raise
            self.on_error(exc)

    def stop(self, timeout: float = 5.0) -> bool:
        """Stop spinning and shut the executor down; False if the thread did not leave its
        callback within ``timeout`` [s] (the executor is then shut down anyway)."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            try:
                self.executor.wake()
            except Exception:  # noqa: BLE001 - already shut down: nothing to wake
                pass
            self._thread.join(timeout)
        left = not self._thread.is_alive()
        self.executor.shutdown(timeout_sec=0.0)
        return left


def run(make_node: Callable[[], LifecycleNode], args=None, on_exit: Callable[[LifecycleNode], None] = None) -> None:
    """rclpy init, spin ``make_node()`` on a single-threaded executor, clean exit on Ctrl-C
    (SIGINT) or SIGTERM (what ``ros2 launch`` sends after SIGINT).

    The signals are this function's own, not rclpy's (``rclpy.init`` installs none here).
    rclpy's handler wakes the executors from a C++ thread that walks its list of signal guard
    conditions without a lock, while every executor and wait loop that a Ctrl-C wakes
    unregisters its own guard condition from that list (which frees it): a use after free.
    Seen as a segfault (exit -11, in ``rclpy/signals.py`` ``unregister_sigint_guard_condition``)
    in about one in a few hundred Ctrl-Cs of the bridge, twice in CI. Here the signal raises
    KeyboardInterrupt in the main thread, which spins in steps of ``SIGNAL_LATENCY`` so that it
    runs bytecode often enough to take it; the node's threads are stopped by its own
    ``on_exit`` / ``destroy_node`` (their wait loops have no signal guard condition).

    On the way out a lifecycle node takes its shutdown transition while the context still
    works (:meth:`AutostartMixin.shutdown_on_exit`): a moving arm is braked to rest through the
    limiter, not left with the target it had at speed.
    """
    # Nodes with a second executor thread share the GIL with it; the default 5 ms switch
    # interval would make one wait a whole control period for the other.
    sys.setswitchinterval(2e-4)
    stopping = threading.Event()

    def on_signal(signum, frame):
        if stopping.is_set():
            # Already stopping (the node may be bringing the arm to rest): an interrupt in the
            # middle of that would leave it half done. SIGKILL ends the process at once.
            print(f"{signal.Signals(signum).name}: already stopping", file=sys.stderr, flush=True)
            return
        stopping.set()
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    # `kill -USR1 <pid>` writes every thread's stack to stderr (the node's log): how a node that
    # hangs on a robot, or in a test, tells where (NodeProcess.wait sends it before a SIGKILL).
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    # A crash in native code writes every thread's Python stack to stderr too.
    faulthandler.enable(all_threads=True)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node, executor = None, None
    config_error = None
    try:
        # Inside the try: Ctrl-C while a node is still being built (a MuJoCo scene takes about
        # a second) is a shutdown too, not a traceback.
        node = make_node()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not stopping.is_set():
            executor.spin_once(timeout_sec=SIGNAL_LATENCY)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigError as exc:
        # Bad parameters: every problem in one message, no traceback (nothing to debug).
        config_error = exc
    except (RCLError, RuntimeError):
        # A node's own thread may shut the context down (a fatal error): rclpy then fails the
        # next take or publish (RCLError, or a pybind11 RuntimeError). Otherwise it is real.
        if rclpy.ok() and not stopping.is_set():
            raise
    finally:
        stopping.set()  # a signal from here on does not interrupt the cleanup
        if node is not None and rclpy.ok() and isinstance(node, AutostartMixin):
            node.shutdown_on_exit()
        if node is not None and on_exit is not None:
            on_exit(node)
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    if config_error is not None:
        print(f"error: {config_error}", file=sys.stderr)
        sys.exit(2)
