"""nodes.runtime: an executor spun on a thread stops cleanly before it is shut down; a destroyed
lifecycle node leaves the graph."""

import threading

import pytest

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from actionground_ros.nodes.runtime import SpinThread
from waiting import wait_until


def _rig():
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("spin_thread_test", context=ctx)
    ticks = []
    node.create_timer(0.001, lambda: ticks.append(1))  # always something ready: the race window is wide
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    return ctx, node, ex, ticks


def test_stop_leaves_spin_before_the_shutdown_and_no_thread_dies(monkeypatch):
    died = []
    monkeypatch.setattr(threading, "excepthook", lambda args: died.append(args.exc_value))
    for _ in range(20):
        ctx, node, ex, ticks = _rig()
        spin = SpinThread(ex).start()
        assert wait_until(lambda: ticks, 5.0)  # spinning: the timer ran
        assert spin.stop(timeout=5.0)
        assert not spin.is_alive()
        n = len(ticks)
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        assert len(ticks) == n  # nothing ran after stop()
    assert died == []


def test_a_callback_error_reaches_on_error_and_ends_the_spin():
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("spin_thread_error", context=ctx)

    def boom():
        raise ValueError("callback failed")

    node.create_timer(0.001, boom)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    errors = []
    got = threading.Event()
    spin = SpinThread(ex, on_error=lambda e: (errors.append(e), got.set())).start()
    try:
        assert got.wait(5.0)
        assert isinstance(errors[0], ValueError) and "callback failed" in str(errors[0])
        spin._thread.join(5.0)
        assert not spin.is_alive()  # an error ends the spin: it is reported, not retried
    finally:
        spin.stop()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_a_context_shut_down_under_the_spin_ends_it_quietly(monkeypatch):
    died = []
    monkeypatch.setattr(threading, "excepthook", lambda args: died.append(args.exc_value))
    ctx, node, ex, ticks = _rig()
    spin = SpinThread(ex).start()
    assert wait_until(lambda: ticks, 5.0)
    rclpy.shutdown(context=ctx)  # as a node under test may do
    try:
        spin._thread.join(5.0)
        assert not spin.is_alive()
        assert died == []
    finally:
        spin.stop()
        node.destroy_node()


def test_free_domain_id_avoids_a_domain_whose_dds_ports_are_bound():
    import os
    import socket

    from actionground_ros.processes import SAFE_DOMAIN_IDS, domains_in_use, free_domain_id

    # This test process runs on a domain of its own (conftest): once rclpy binds its ports
    # there, the chooser sees that domain as taken.
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("domain_probe", context=ctx)
    try:
        mine = int(os.environ["ROS_DOMAIN_ID"])
        assert mine in domains_in_use()
        # Seeded to start its search exactly at our domain, it must move on.
        seed = SAFE_DOMAIN_IDS.index(mine)
        other = free_domain_id(seed=seed)
        assert other != mine and other in SAFE_DOMAIN_IDS and other not in domains_in_use()
        # A plain socket in some domain's block counts as well (the check is by port).
        d = other
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(("127.0.0.1", 7400 + 250 * d + 11))
            assert d in domains_in_use() and free_domain_id(seed=SAFE_DOMAIN_IDS.index(d)) != d
        finally:
            s.close()
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_a_hung_child_leaves_its_thread_stacks_in_its_log_before_the_kill(tmp_path):
    import sys

    from actionground_ros.processes import NodeProcess

    code = ("import faulthandler, signal, threading, time\n"
            "faulthandler.register(signal.SIGUSR1, all_threads=True)\n"  # as runtime.run does
            "print('ready', flush=True)\n"
            "def stuck_in_here():\n    threading.Event().wait()\n"
            "stuck_in_here()\n")
    p = NodeProcess("hung", [sys.executable, "-c", code], tmp_path)
    assert wait_until(lambda: "ready" in p.log_path.read_text(), 10.0)
    assert p.wait(timeout=0.2) != 0  # it never exits by itself: killed
    log = p.log_path.read_text()
    assert "did not exit within 0.2 s" in log and "stuck_in_here" in log, log


def _piper_can_bridge(ctx):
    from rclpy.parameter import Parameter

    from actionground_ros.nodes.piper_can_bridge import PiperCanBridge

    return PiperCanBridge(context=ctx, parameter_overrides=[
        Parameter("simulated", value=True), Parameter("autostart", value=False)])


def _actionground_node(ctx):
    from rclpy.parameter import Parameter

    from actionground_ros.core.params import load_params
    from actionground_ros.nodes.actionground_node import ActionGroundNode
    from node_harness import ROOT

    p = load_params(ROOT / "config" / "piper.yaml")
    p.update(autostart=False)
    return ActionGroundNode(context=ctx, parameter_overrides=[
        Parameter(k, value=list(v) if isinstance(v, tuple) else v) for k, v in p.items()])


@pytest.mark.parametrize("make", [_piper_can_bridge, _actionground_node])
def test_a_destroyed_lifecycle_node_leaves_the_graph_with_its_lifecycle_services(make):
    # rclpy's LifecycleNode kept its state machine (the lifecycle services, the node) until
    # the garbage collector freed the node object: a test process's bridges piled up on the
    # graph, and a new bridge's clients saw the dead ones' get_state servers (1 run in 7 of
    # test_piper_safety failed "service ... not available"). The node object is held here,
    # as a collector that has not come round yet would.
    ctx = Context()
    rclpy.init(context=ctx)
    observer = rclpy.create_node("graph_observer", context=ctx)
    node = make(ctx)
    bare = node.get_name()
    name = f"/{bare}"
    lifecycle = lambda: sorted(s for s, _ in observer.get_service_names_and_types()  # noqa: E731
                               if s.startswith(f"{name}/") and s.rsplit("/", 1)[1] in LIFECYCLE_SERVICES)
    on_graph = lambda: bare in observer.get_node_names()  # noqa: E731
    try:
        assert wait_until(lambda: len(lifecycle()) == len(LIFECYCLE_SERVICES) and on_graph(), 5.0), lifecycle()
        node.destroy_node()
        assert wait_until(lambda: not lifecycle() and not on_graph(), 5.0), (lifecycle(), observer.get_node_names())
    finally:
        observer.destroy_node()
        rclpy.shutdown(context=ctx)


LIFECYCLE_SERVICES = ("change_state", "get_state", "get_available_states", "get_available_transitions",
                      "get_transition_graph")
