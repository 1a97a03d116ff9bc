"""The reliability campaign (issue 9): prints the table of figures.

    scripts/reliability            # short form (about a minute; CI runs it)
    scripts/reliability --full     # 10^5 policy steps per robot, longer soak (by hand; docs/reliability.md)
    scripts/reliability --full --write docs/reliability.md

Sections, each against docs/fault_cases.md ("Figures to set"):

1. Property run: random policy steps, states, chunks, stamps, stalls and service calls
   through the node's execution path (ExecutionSupervisor), every command checked by
   MotionLimitChecker (position, |dq| <= v dt, |d2q| <= a dt^2, jerk on the Panda, first
   command = measured).
2. Detection on an injected clock (exact): stale joint states -> hold / fault, action
   stream stopped -> halt, policy silent mid-chunk -> halt.
3. The node over real DDS (in-process, wall clock): the same detections measured from the
   outside, over several trials.
4. Load and soak over DDS: actions at 10x the policy rate and joint states at 1 kHz for a
   bounded time: memory, refinement latency and counters.
5. piper_can_bridge on the simulated Piper over the virtual CAN bus
   (benchmarks/reliability_piper.py): commands stop, feedback frames lost, bus-off, feedback
   frozen, random feedback payloads.
6. Process-level fault injection on the MuJoCo sim (benchmarks/reliability_process.py).
7. Safety round 3 on injected clocks: clock steps, late ticks, the workspace, a second sender.

Each section is a ``run(table, full)`` adding its rows to one ``campaign.CampaignTable``
(:data:`SECTIONS`: this module's sections 1-4 and 7, then 5 and 6); the table module imports no
section and no section imports another.

Exit status 1 when a gating figure is not met (a violation, unbalanced counters, a
detection on the injected clock beyond its figure); wall-clock figures over DDS are
reported in the table but do not fail the run.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "test" / "support"), str(ROOT / "test" / "core")]  # the helpers; test_piper_sim
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
if not os.environ.get("ROS_DOMAIN_ID"):
    from actionground_ros.processes import free_domain_id  # noqa: E402

    os.environ["ROS_DOMAIN_ID"] = str(free_domain_id())

import reliability_piper  # noqa: E402  (sections 5 and 6: they import campaign, never this module)
import reliability_process  # noqa: E402
from campaign import CampaignTable  # noqa: E402

ACTION = [0.4, 0.6, -0.4, 0.0, 0.0, 0.0, -1.0]


# ------------------------------------------------------------------ 1. property run
def property_section(row, steps: int, seeds) -> None:
    from supervisor_world import property_run
    print(f"1. property run: {steps} policy steps per robot and seed", flush=True)
    for robot in ("piper", "panda"):
        for seed in seeds:
            t = time.perf_counter()
            r = property_run(robot, steps, seed)
            wall = time.perf_counter() - t
            met = r["violations"] == 0 and r["unbalanced"] == 0
            row("property", f"{robot} seed {seed}: {r['policy_steps']} steps, {r['ticks']} ticks, "
                f"{r['commands']} commands, {r['streams']} streams ({wall:.0f} s)",
                "0 violations of q, dq, ddq (dddq Panda); counters balanced",
                f"{r['violations']} violations, {r['unbalanced']} unbalanced ticks; peak |dq| "
                f"{r['peak_velocity']:.2f}, |ddq| {r['peak_acceleration']:.2f} of the limit", met)


# ------------------------------------------------------------------ 2. injected clock
def detection_section(row) -> None:
    from supervisor_world import World
    print("2. detection on an injected clock", flush=True)
    for robot in ("piper", "panda"):
        w = World(robot)
        w.activate()
        w.run(20, action=ACTION, every=10)
        wd, dt = w.sup.watchdog, w.period
        t_last = w.t
        hold = fault = None
        while fault is None and w.t - t_last < 1.0:
            w.k += 1
            w.tick()
            if hold is None and w.sup.state_stale:
                hold = w.t - t_last
            if w.sup.fault is not None:
                fault = w.t - t_last
        row("clock", f"{robot}: joint_states stop -> hold", f"> {wd.hold_window * 1e3:g} ms, <= +1 period",
            f"{hold * 1e3:.1f} ms", wd.hold_window < hold <= wd.hold_window + dt + 1e-9)
        row("clock", f"{robot}: joint_states stop -> fault", f"> {wd.joint_state_fault_timeout * 1e3:g} ms, <= +1 period",
            f"{fault * 1e3:.1f} ms", wd.joint_state_fault_timeout < fault <= wd.joint_state_fault_timeout + dt + 1e-9)
        # Action stream stops: halt starts within one control period after action_timeout.
        w = World(robot)
        w.activate()
        w.run(1)
        w.act(ACTION)
        t_act = w.t
        halt = None
        while halt is None and w.t - t_act < 1.0:
            w.run(1)
            if w.sup.halted:
                halt = w.t - t_act
        late = halt - wd.action_timeout
        row("clock", f"{robot}: action stream stops -> halt starts", "<= 1 T_ctrl after action_timeout",
            f"{late * 1e3:+.1f} ms after {wd.action_timeout * 1e3:g} ms", -1e-9 < late <= dt + 1e-9)
        violations = len(w.checker.violations)
        row("clock", f"{robot}: commands of these runs", "0 violations", f"{violations}", violations == 0)


# ------------------------------------------------------------------ 3. DDS
def dds_section(row, trials: int) -> None:
    from rclpy.lifecycle import TransitionCallbackReturn

    from node_harness import Harness
    print(f"3. actionground_node over DDS ({trials} trials each, wall clock, polled at 1 ms)", flush=True)
    holds, faults, halts = [], [], []
    for _ in range(trials):
        h = Harness(lenient=False, overrides={"action_timeout": 0.1})
        try:
            assert h.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
            h.wait_matched()
            h.start_feeding()
            assert h.wait_for(lambda: h.node.joint_state is not None and h.node.object_position is not None)
            assert h.node.trigger_activate() == TransitionCallbackReturn.SUCCESS
            # Policy stops: halt start measured from the last action published.
            for _ in range(5):
                h.act(ACTION)
                time.sleep(0.05)
            t_last = time.monotonic()
            h.act(ACTION)
            assert h.wait_for(lambda: not h.node.sup.halted, 1.0)
            halt = _first_time(lambda: h.node.sup.halted, 1.0) - t_last
            halts.append(halt)
            # Joint states stop: hold and fault measured from the last sample published.
            h.stop_feeding()
            t_stop = time.monotonic()
            h.publish_state()
            hold = _first_time(lambda: h.node.sup.state_stale or h.node.sup.fault is not None, 1.0) - t_stop
            fault = _first_time(lambda: h.node.sup.fault is not None, 1.0) - t_stop
            holds.append(hold)
            faults.append(fault)
        finally:
            h.close()
    wd = (0.015, 0.05, 0.1, 0.005)
    row("dds", "piper: action stream stops -> halt starts", f"<= {wd[2] * 1e3:g} ms + 1 T_ctrl + transport",
        _stats(halts), max(halts) <= wd[2] + wd[3] + 0.01, gating=False)
    row("dds", "piper: joint_states stop -> hold", f"{wd[0] * 1e3:g} ms + 1 T_ctrl + transport",
        _stats(holds), max(holds) <= wd[0] + wd[3] + 0.01, gating=False)
    row("dds", "piper: joint_states stop -> fault", f"{wd[1] * 1e3:g} ms + 1 T_ctrl + transport",
        _stats(faults), max(faults) <= wd[1] + wd[3] + 0.01, gating=False)


def _first_time(pred, timeout: float) -> float:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return time.monotonic()
        time.sleep(0.001)
    return float("inf")


def _stats(xs) -> str:
    ms = [1e3 * x for x in xs]
    return f"median {statistics.median(ms):.1f} ms, max {max(ms):.1f} ms (n={len(ms)})"


# ------------------------------------------------------------------ 4. load and soak
def soak_section(row, seconds: float) -> None:
    from rclpy.lifecycle import TransitionCallbackReturn

    from actionground_ros.core import MotionLimitChecker
    from node_harness import Harness
    print(f"4. load and soak over DDS: actions at 200 Hz (10x), joint states at 1 kHz, {seconds:g} s", flush=True)
    h = Harness(overrides={"action_timeout": 0.5})
    try:
        assert h.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        # Every command the node emits, checked as it goes (nothing kept: the memory figure is
        # the node's, not a recording's); stamped, so a stall re-seat is judged from the hold.
        checker = MotionLimitChecker(h.node.corrector.envelope, h.node.command_period,
                                     hold_gap=h.node._p("max_command_gap"))
        emit = h.node._emit

        def checked(out):
            if out is not None and out.command is not None:
                if out.first:
                    checker.restart()
                checker.check(np.array(out.command), measured=h.q[:6], stamp=h.node.now() if out.stamp is None else out.stamp)
            return emit(out)

        h.node._emit = checked
        h.wait_matched()
        h.start_feeding(period=0.001)
        assert h.wait_for(lambda: h.node.joint_state is not None and h.node.object_position is not None)
        assert h.node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        rss = []
        compute = []
        stop = threading.Event()
        rng = np.random.default_rng(0)

        def policy():
            while not stop.is_set():
                a = np.array(ACTION) * rng.uniform(-1.0, 1.0, 7)
                h.act(a)
                time.sleep(0.005)

        t = threading.Thread(target=policy, daemon=True)
        t.start()
        t0 = time.monotonic()
        page_mb = os.sysconf("SC_PAGE_SIZE") / 2 ** 20
        while time.monotonic() - t0 < seconds:
            time.sleep(min(1.0, seconds / 10))
            with h._lock:  # the harness's own recordings would grow: drop them
                for store in (h.refined, h.commands, h.command_arrays, h.debug, h.diagnostics):
                    store.clear()
            with open("/proc/self/statm") as fh:
                rss.append(int(fh.read().split()[1]) * page_mb)  # resident now, not the peak
            with h.node._lock:
                compute.append(list(h.node.sup.compute_us))
        stop.set()
        t.join()
        time.sleep(0.3)
        with h.node._lock:
            c = h.node.sup.counters
            balanced, counts = c.balanced(), c.as_dict()
        first_half = [x for s in compute[: len(compute) // 2] for x in s]
        second_half = [x for s in compute[len(compute) // 2:] for x in s]
        p99 = (np.percentile(first_half, 99), np.percentile(second_half, 99)) if first_half and second_half else (0, 0)
        row("soak", f"counters after {counts['actions_received']} actions", "balanced",
            f"executed {counts['actions_executed']}, superseded {counts['actions_superseded']}, "
            f"rejected {counts['actions_rejected']}", balanced)
        row("soak", f"{checker.checked} commands", "0 violations", f"{len(checker.violations)}"
            + (f" (first: {checker.violations[0]})" if checker.violations else ""), checker.ok)
        growth = rss[-1] - rss[len(rss) // 2] if len(rss) > 2 else 0.0
        row("soak", "resident memory, first sample -> last", "flat (< 20 MB growth over the second half)",
            f"{rss[0]:.0f} -> {rss[-1]:.0f} MB (second half +{growth:.1f} MB)", growth < 20.0, gating=False)
        row("soak", "refinement p99, first half vs second half", "flat (within 2x)",
            f"{p99[0]:.0f} us vs {p99[1]:.0f} us", p99[1] <= 2.0 * max(p99[0], 1.0), gating=False)
    finally:
        h.close()


def round3_section(row) -> None:
    """7. Safety round 3 (issue 20), on injected clocks (exact, gating): a clock step while moving,
    late ticks judged at the stamps, the workspace attacks, a second sender on the Piper bus."""
    from actionground_ros.core import MotionLimitChecker
    from supervisor_world import START_Q, World
    print("7. safety round 3 on injected clocks: clock steps, late ticks, the workspace, a second sender", flush=True)
    for robot in ("piper", "panda"):
        for step in (0.2, -0.5):
            w = World(robot)
            w.activate()
            mono = [50.0]
            every = int(round(0.05 / w.period))
            n0 = 0
            for i in range(100):
                if i == 60:
                    w.t0 += step  # the clock steps; the process ticks on
                    n0 = len(w.commands)
                w.k += 1
                w.feed()
                if i % every == 0:
                    w.act(ACTION)
                mono[0] += w.period
                out = w.sup.tick(w.t, monotonic=mono[0])
                w.record(out)
            cmds = [q for _, q in w.commands]
            c = MotionLimitChecker(w.corrector.envelope, w.period)
            c.check_stream(cmds, measured=cmds[0])
            v_before = float(np.max(np.abs(cmds[n0 - 1] - cmds[n0 - 2]))) / w.period
            v_after = float(np.max(np.abs(cmds[n0] - cmds[n0 - 1]))) / w.period
            row("round3", f"{robot}: clock step {step:+g} s while moving (driver's view, one command per period)",
                "0 violations, no stall restart, the motion goes on",
                f"{len(c.violations)} violations, peak acceleration {c.peak_acceleration:.2f} of the limit, "
                f"{v_before:.2f} -> {v_after:.2f} rad/s, clock_steps {w.sup.clock_steps}",
                not c.violations and w.sup.stall_restarts == 0 and v_after > 0.5 * v_before)
        w = World(robot)
        w.activate()
        rng = np.random.default_rng(1)
        k_float, t_last = float(w.k), -1e9
        every = int(round(0.05 / w.period))
        for i in range(2000):
            k_float += 1.0
            w.k = int(k_float)
            t = w.t + float(rng.choice([0.0, 0.0, 0.0, 0.3, 0.7, 1.4, 2.6])) * w.period
            if t <= t_last:
                continue
            t_last = t
            w.feed()
            if i % every == 0:
                w.record(w.sup.take_actions(np.atleast_2d(ACTION), t))
            w.record(w.sup.tick(t))
        row("round3", f"{robot}: late ticks (up to 2.6 periods), the stream judged at its stamps", "0 violations",
            f"{len(w.checker.violations)} violations over {w.checker.checked} commands, "
            f"{w.sup.catch_up_steps} periods caught up", not w.checker.violations)
        # The workspace attacks through the execution path: an object reported 0.3 m under the
        # table below the tool point (idle policy), and a policy pushing down for 20 s.
        for attack in ("object below the table", "policy pushes down"):
            w = World(robot, params={"mode": "actionground_el"})
            w.activate()
            p0 = w.sup.ee_pose(w.q[: w.n])[0]
            a = [0.0] * 6 + [-1.0] if attack.startswith("object") else [0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0]
            for i in range(int(round(20.0 / w.period))):
                w.k += 1
                w.feed()
                if i % every == 0:
                    if attack.startswith("object"):
                        w.sup.take_scene(np.array([p0[0], p0[1], -0.3]), None, stamp=w.t, now=w.t)
                    w.act(a)
                w.tick()
            z = min(float(w.sup.ee_pose(q)[0][2]) for _, q in w.commands)
            row("round3", f"{robot}: {attack} for 20 s (mode actionground_el)", "no command below the table plane (z 0)",
                f"lowest commanded tool point z = {z * 1e3:.1f} mm; rejected poses "
                f"{w.sup.counters.state_rejected['object_below_table']}, workspace_clamped {w.sup.workspace_clamped}",
                z > 0.0 and not w.checker.violations)
        # Scrubbing along the table at full speed (dz -1, dx +-1): every target is clamped above
        # the floor; the commands between them went 2.9-4.4 cm below it until the stream checked
        # its own (core.workspace).
        for flip, how in ((4, "dx flipping every 4 steps"), (None, "dx +1 throughout")):
            w = World(robot, params={"mode": "baseline"})
            w.activate()
            for i in range(int(round(6.0 / w.period))):
                w.k += 1
                w.feed()
                if i % every == 0:
                    sign = 1.0 if flip is None or (i // every // flip) % 2 == 0 else -1.0
                    w.act([sign, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0])
                w.tick()
            z = min(float(w.sup.ee_pose(q)[0][2]) for _, q in w.commands)
            row("round3", f"{robot}: a policy scrubbing along the table for 6 s ({how}, mode baseline)",
                "no command below the table plane (z 0)",
                f"lowest commanded tool point z = {z * 1e3:.1f} mm; workspace_clamped {w.sup.workspace_clamped}, "
                f"workspace_brakes {w.sup.workspace_brakes} of {len(w.commands)} periods",
                z > 0.0 and not w.checker.violations)
    _second_sender_rows(row)


def _second_sender_rows(row) -> None:
    from actionground_ros.piper.sim import SimulatedPiper  # noqa: F401 (the simulated arm's module)
    try:
        from test_piper_sim import second_sender_detection  # the sim test's scenario, when it offers one
    except ImportError:
        second_sender_detection = None
    if second_sender_detection is None:
        return
    for offset, rate in ((0.4, 0.0), (0.0, 1.0)):
        t_fault, worst = second_sender_detection(offset, rate)
        row("round3", f"piper: a second sender on 0x2A5-0x2A7 ({offset:g} rad off, drifting {rate:g} rad/s)",
            "driver faults naming it within 0.1 s of bus time; no state 0.05 rad off the arm",
            f"fault after {t_fault * 1e3:.0f} ms, worst accepted state {worst:.2g} rad off",
            t_fault is not None and t_fault <= 0.1 and worst < 0.05)


def run(table: CampaignTable, full: bool) -> None:
    """Sections 1-4 and 7 (the execution path on injected clocks and over DDS)."""
    steps, seeds, trials, soak = (100_000, (0,), 5, 120.0) if full else (3000, (0,), 2, 5.0)
    property_section(table.row, steps, seeds)
    detection_section(table.row)
    dds_section(table.row, trials)
    soak_section(table.row, soak)
    round3_section(table.row)


#: The campaign, in the order its sections run: each a ``run(table, full)``.
SECTIONS = (run, reliability_piper.run, reliability_process.run)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--full", action="store_true", help="10^5 policy steps per robot, 5 DDS trials, a 120 s soak")
    ap.add_argument("--write", type=Path, help="also write the table as Markdown to this file")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    campaign = CampaignTable()
    for section in SECTIONS:
        section(campaign, args.full)
    table = campaign.markdown()
    print()
    print(table)
    print(f"\n{'full' if args.full else 'short'} form, {time.perf_counter() - t0:.0f} s")
    if args.write:
        header = (f"# Reliability campaign ({'full' if args.full else 'short'} form)\n\n"
                  f"`scripts/reliability{' --full' if args.full else ''}` on {time.strftime('%Y-%m-%d')}, "
                  f"this machine (2 cores, Python {sys.version.split()[0]}). See `benchmarks/reliability.py` "
                  "for what each row measures.\n\n")
        args.write.parent.mkdir(parents=True, exist_ok=True)
        args.write.write_text(header + table + "\n")
    if campaign.failed_gates:
        print(f"NOT MET: {'; '.join(campaign.failed_gates)}")
    return 1 if campaign.failed_gates else 0


if __name__ == "__main__":
    sys.exit(main())
