"""A deterministic world around the ROS-free ExecutionSupervisor: an injected clock
(integer ticks of the control period), a robot that follows its commands, and every
command emitted checked by the one MotionLimitChecker.

Used by test_supervisor.py, the property run and scripts/reliability.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np

from actionground_ros.core import ActionGroundCorrector, ExecutionSupervisor, MotionLimitChecker, WatchdogConfig
from actionground_ros.core.params import build_from_params, load_params
from actionground_ros.nodes.parameters import NODE_PARAMS
from actionground_ros.core import JointStateSample

ROOT = Path(__file__).resolve().parents[2]
START_Q = {"piper": np.array([0.0, 1.3, -0.9, 0.0, 1.0, 0.0]),
           "panda": np.array([0.0, -0.4, 0.0, -2.2, 0.0, 1.9, 0.785])}
OBJECT = np.array([0.30, 0.08, 0.0175])
TARGET = np.array([0.24, -0.12, 0.0])


class World:
    """One robot, one supervisor, one clock.

    Args:
        robot: "piper" or "panda" (its config/<robot>.yaml).
        overrides: node parameter values over the params file.
        tracking: fraction of the command-to-measured error the robot closes per tick
            (1.0: it is where it was commanded one tick later).
    """

    def __init__(self, robot: str = "piper", overrides: Optional[dict] = None, tracking: float = 1.0,
                 params: Optional[dict] = None):
        file_params = load_params(ROOT / "config" / f"{robot}.yaml")
        file_params.update(params or {})
        self.robot_model, config, _ = build_from_params(file_params)
        node = {p.name: p.default for p in NODE_PARAMS}
        node.update({k: v for k, v in file_params.items() if k in node})
        node.update(overrides or {})
        self.params = node
        self.corrector = ActionGroundCorrector(self.robot_model, config)
        self.period = 1.0 / self.robot_model.control_rate_hz
        self.sup = ExecutionSupervisor(self.corrector, self.period, WatchdogConfig.from_params(node))
        self.n = self.robot_model.n_arm
        self.k = 0
        self.t0 = 1000.0
        grip = [0.02, -0.02] if robot == "piper" else [0.04, 0.04]
        self.q = np.concatenate([START_Q[robot], grip[: len(self.robot_model.gripper_joint_names)]])
        self.tracking = tracking
        # A gap of the stream longer than max_command_gap is the driver holding the last command.
        self.checker = MotionLimitChecker(self.corrector.envelope, self.period, hold_gap=node["max_command_gap"])
        self.commands: list[tuple[float, np.ndarray]] = []
        self.stamp_offset = 0.0
        self.measured = self.q[: self.n].copy()
        self.streams_started = 0
        self.keep = True  # keep every command (tests); the property run only checks them
        self.sup.take_scene(OBJECT, TARGET)  # no receive time: never ages (scene tests feed their own)

    @property
    def t(self) -> float:
        return self.t0 + self.k * self.period

    # ------------------------------------------------------------------ inputs
    def sample(self, q=None, stamp=None) -> JointStateSample:
        pos = np.array(self.q if q is None else q, dtype=float)
        return JointStateSample(self.t + self.stamp_offset if stamp is None else stamp, pos,
                                np.zeros(pos.size), np.zeros(pos.size), pos.size > self.n)

    def feed(self, q=None, stamp=None) -> None:
        sample = self.sample(q, stamp)
        js = self.sup.js
        self.sup.take_joint_state(sample, self.t)
        if self.sup.js is not js:
            self.measured = sample.position[: self.n].copy()  # what the supervisor now knows

    def act(self, action, offsets=None, stamp=None) -> None:
        self.record(self.sup.take_actions(np.atleast_2d(np.asarray(action, dtype=float)), self.t,
                                          offsets=offsets, stamp=stamp))

    # ------------------------------------------------------------------ time
    def record(self, out) -> None:
        if out is None or out.command is None:
            return
        cmd = np.array(out.command)
        if out.first:
            self.checker.restart()  # a new stream: it must start at the measured position
            self.streams_started += 1
        self.checker.check(cmd, measured=self.measured, stamp=self.t if out.stamp is None else out.stamp)
        if self.keep:
            self.commands.append((self.t, cmd))
        # The robot moves toward its command (it was there one tick later with tracking 1).
        self.q[: self.n] += self.tracking * (cmd - self.q[: self.n])

    def tick(self) -> None:
        self.record(self.sup.tick(self.t))

    def run(self, ticks: int, feed: bool = True, action=None, every: int = 10) -> None:
        """``ticks`` control periods; with ``action``, one every ``every`` ticks."""
        for i in range(ticks):
            self.k += 1
            if feed:
                self.feed()
            if action is not None and i % every == 0:
                self.act(action)
            self.tick()

    def activate(self) -> None:
        self.feed()
        out, why = self.sup.activate(self.t)
        assert why is None, why
        self.record(out)

    def deactivate(self, max_ticks: int = 2000) -> int:
        self.sup.begin_deactivate()
        for i in range(max_ticks):
            if not self.sup.active:
                return i
            self.run(1)
        raise AssertionError("did not come to rest")

    def speed(self) -> float:
        """Largest joint speed of the last two commands [rad/s]."""
        if len(self.commands) < 2:
            return 0.0
        return float(np.max(np.abs(self.commands[-1][1] - self.commands[-2][1])) / self.period)


def property_run(robot: str, steps: int, seed: int = 0) -> dict:
    """Random policy steps through the supervisor, every command checked.

    Random start states, actions (sizes up to 10x the policy range), chunk sizes 1-16,
    stamped and unstamped; joint states with tracking lag, noise, dropouts of 1-8
    periods, repeated / future stamps and spikes; stalls of this process; shadow, hold,
    reset, mode changes and deactivate / activate interleaved. Stops after ``steps``
    policy steps (actions received). Returns the figures; ``violations`` must be 0 and
    ``unbalanced`` 0.
    """
    rng = np.random.default_rng(seed)
    w = World(robot, tracking=1.0)
    w.keep = False
    env = w.corrector.envelope
    w.q[: w.n] = rng.uniform(env.lower, env.upper)
    w.measured = w.q[: w.n].copy()
    w.activate()
    modes = ("baseline", "temporal", "actionground", "actionground_el")
    unbalanced = ticks = 0
    next_action = 0
    dropout = 0
    while w.sup.counters.received < steps:
        w.k += 1
        ticks += 1
        r = rng.random()
        if r < 0.001:  # this process stalls: time passes, the inputs queue and are taken before the tick
            w.k += int(rng.integers(2, 20))
        w.tracking = float(rng.uniform(0.3, 1.0)) if ticks % 500 == 0 else w.tracking
        if dropout > 0:
            dropout -= 1
        elif rng.random() < 0.01:
            dropout = int(rng.integers(1, 9))
        else:
            u = rng.random()
            q = w.q.copy()
            q[: w.n] += rng.normal(0.0, 1e-4, w.n)
            if u < 0.002:
                w.feed(q, stamp=w.t + 1e6 * rng.random())
            elif u < 0.004:
                w.feed(q, stamp=w.t - w.period)
            elif u < 0.005:
                spike = q.copy()
                spike[int(rng.integers(w.n))] += float(rng.choice([-1, 1])) * rng.uniform(0.3, 3.0)
                w.feed(spike)
            else:
                w.feed(q)
        if ticks >= next_action:
            next_action = ticks + int(rng.integers(1, 21))
            h = 1 if rng.random() < 0.85 else int(rng.integers(2, 17))
            scale = 10.0 if rng.random() < 0.05 else 1.0
            a = rng.uniform(-scale, scale, (h, 7))
            a[:, 6] = rng.choice([-1.0, 1.0], h)
            if rng.random() < 0.3:
                offsets = np.sort(rng.uniform(0, 0.05 * h, h))
                offsets[0] = 0.0
                w.act(a, offsets=offsets, stamp=w.t - rng.uniform(0, 0.02))
            else:
                w.act(a)
        e = rng.random()
        if e < 0.0005 or (w.sup.shadow and e < 0.002):
            w.sup.set_shadow(not w.sup.shadow)
        elif e < 0.0025 and (w.sup.hold or e < 0.001):
            w.sup.set_hold(not w.sup.hold)
        elif e < 0.005:
            w.sup.reset(w.t)
        elif e < 0.0055:
            w.corrector.configure(w.corrector.config.replace(mode=str(rng.choice(modes))))
        elif e < 0.006 and w.sup.active:
            w.sup.begin_deactivate()
        elif e < 0.02 and w.sup.fault is not None:
            w.sup.reset(w.t)  # the operator clears a fault after a while
        if not w.sup.active and not w.sup.deactivating and rng.random() < 0.02:
            out, _ = w.sup.activate(w.t)
            w.record(out)
        w.tick()
        if not w.sup.counters.balanced():
            unbalanced += 1
    c = w.sup.counters
    return {"robot": robot, "seed": seed, "policy_steps": c.received, "ticks": ticks,
            "commands": w.checker.checked, "streams": w.streams_started,
            "violations": len(w.checker.violations),
            "peak_velocity": w.checker.peak_velocity, "peak_acceleration": w.checker.peak_acceleration, "first_violations": w.checker.violations[:3],
            "unbalanced": unbalanced, "executed": c.executed, "superseded": c.superseded,
            "rejected": dict(c.rejected), "state_rejected": dict(c.state_rejected)}
