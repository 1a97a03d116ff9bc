"""nodes.runtime.SpinThread: an executor spun on a thread stops cleanly before it is shut down."""

import threading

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
