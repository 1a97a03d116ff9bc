"""Child processes of the demo, the benchmarks and the tests: one launcher for all of them.

A node runs in a process of its own, as ``ros2 run`` starts it (``python -m <module>
--ros-args ...``), its output in a log file; it is stopped the way a user stops it (SIGINT,
then SIGKILL after a timeout), and a process that died is reported with the tail of its log.
No ROS import: the children import rclpy, this process need not.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Optional, Sequence


class NodeProcess:
    """One child process with its log (stdout and stderr).

    Args:
        name: Label (log file ``<name>.log`` when ``log`` is a folder).
        argv: The command line.
        log: Log file, or a folder for ``<name>.log``.
        env: Environment (default: a copy of this process's, read now).
        cwd: Working folder (default: this process's).
        append: Append to the log (a restart) instead of starting it afresh.
    """

    def __init__(self, name: str, argv: Sequence[str], log: Path, env: Optional[dict] = None,
                 cwd: Optional[Path] = None, append: bool = False):
        self.name = name
        self.argv = list(argv)
        log = Path(log)
        self.log_path = log / f"{name}.log" if log.is_dir() else log
        self._log = open(self.log_path, "a" if append else "w")
        self.proc = subprocess.Popen(self.argv, stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=os.environ.copy() if env is None else env, cwd=cwd)

    @classmethod
    def module(cls, name: str, module: str, ros_args: Sequence[str], log: Path, **kwargs) -> "NodeProcess":
        """``python -m <module> --ros-args <ros_args>`` with this interpreter."""
        return cls(name, [sys.executable, "-m", module, "--ros-args", *ros_args], log, **kwargs)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def tail(self, n: int = 15) -> str:
        """The last ``n`` lines of the log."""
        try:
            with open(self.log_path, errors="replace") as f:
                return "".join(f.readlines()[-n:])
        except OSError:
            return ""

    def interrupt(self) -> None:
        """SIGINT, as Ctrl-C (SIGCONT first: a stopped process, fault injection, cannot take it)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGCONT)
            self.proc.send_signal(signal.SIGINT)

    def wait(self, timeout: float = 10.0) -> int:
        """Wait for the exit (SIGKILL after ``timeout`` s); closes the log; returns the exit code."""
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=5)
        self._log.close()
        return self.proc.returncode

    def stop(self, timeout: float = 10.0) -> int:
        """Ctrl-C, then wait (:meth:`wait`)."""
        self.interrupt()
        return self.wait(timeout)

    def kill(self) -> int:
        """SIGKILL (fault injection); returns the exit code."""
        self.proc.kill()
        return self.wait(10.0)


class NodeProcesses:
    """Several node processes in one log folder: started by module, checked, killed and
    restarted for fault injection, stopped together with SIGINT."""

    def __init__(self, log_dir: Path):
        self.log_dir = Path(log_dir)
        self.procs: list[NodeProcess] = []
        self._specs: dict[str, tuple[str, list]] = {}  # name -> (module, ros_args): restart()

    def start(self, name: str, module: str, ros_args: Sequence[str], append: bool = False) -> NodeProcess:
        self._specs[name] = (module, list(ros_args))
        p = NodeProcess.module(name, module, ros_args, self.log_dir, append=append)
        self.procs.append(p)
        return p

    def popen(self, name: str) -> subprocess.Popen:
        return next(p.proc for p in self.procs if p.name == name)

    def kill(self, name: str) -> int:
        """SIGKILL one process (fault injection) and forget it (check() no longer reports it);
        returns its exit code. :meth:`restart` starts it again with the same arguments."""
        p = next(p for p in self.procs if p.name == name)
        code = p.kill()
        self.procs.remove(p)
        return code

    def restart(self, name: str) -> None:
        """Start a process that :meth:`kill` ended again, its log appended to."""
        module, ros_args = self._specs[name]
        self.start(name, module, ros_args, append=True)

    def check(self) -> None:
        """Raise if a process has exited, with the tail of its log."""
        for p in self.procs:
            if not p.alive():
                raise RuntimeError(f"{p.name} exited with {p.proc.returncode}:\n  " + "\n  ".join(p.tail().splitlines()))

    def stop(self) -> None:
        """SIGINT to all, then wait for each (SIGKILL after 10 s)."""
        for p in self.procs:
            p.interrupt()
        for p in self.procs:
            p.wait(10.0)
