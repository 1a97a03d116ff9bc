"""The demo's process launcher: each node in a process of its own, as ``ros2 run`` starts it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Sequence


class NodeProcesses:
    """Node processes (``python -m <module> --ros-args ...``), their logs, kill / restart for
    fault injection, and a clean SIGINT shutdown."""

    def __init__(self, log_dir: Path):
        self.log_dir = log_dir
        self.procs: list[tuple[str, subprocess.Popen]] = []
        self.logs: list = []
        self._specs: dict[str, tuple[str, list]] = {}  # name -> (module, ros_args): restart()

    def start(self, name: str, module: str, ros_args: Sequence[str], append: bool = False) -> None:
        log = open(self.log_dir / f"{name}.log", "a" if append else "w")
        self.logs.append(log)
        self._specs[name] = (module, list(ros_args))
        cmd = [sys.executable, "-m", module, "--ros-args", *ros_args]
        self.procs.append((name, subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=os.environ.copy())))

    def popen(self, name: str) -> subprocess.Popen:
        return next(p for n, p in self.procs if n == name)

    def kill(self, name: str) -> int:
        """SIGKILL one process (fault injection) and forget it (check() no longer reports it);
        returns its exit code. :meth:`restart` starts it again with the same arguments."""
        p = self.popen(name)
        p.kill()
        code = p.wait(timeout=10)
        self.procs = [(n, q) for n, q in self.procs if q is not p]
        return code

    def restart(self, name: str) -> None:
        """Start a process that :meth:`kill` ended again, its log appended to."""
        module, ros_args = self._specs[name]
        self.start(name, module, ros_args, append=True)

    def check(self) -> None:
        for name, p in self.procs:
            if p.poll() is not None:
                tail = (self.log_dir / f"{name}.log").read_text().splitlines()[-15:]
                raise RuntimeError(f"{name} exited with {p.returncode}:\n  " + "\n  ".join(tail))

    def stop(self) -> None:
        for _, p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGCONT)  # a stopped process (fault injection) cannot take SIGINT
                p.send_signal(signal.SIGINT)
        for _, p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)
        for log in self.logs:
            log.close()


_Processes = NodeProcesses  # the name the runner and the reliability campaign knew
