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


#: ROS domain ids whose DDS ports stay clear of Linux's ephemeral port range (ROS 2's
#: "Domain ID" guide: 0-101 and 215-232); 0 is everyone's default and never chosen here.
SAFE_DOMAIN_IDS = tuple(range(1, 102)) + tuple(range(215, 233))
_DDS_PORT_BASE, _DDS_DOMAIN_GAIN = 7400, 250  # the RTPS port mapping: 7400 + 250 * domain + ...


def domains_in_use() -> set:
    """Domain ids some process on this machine has DDS ports bound in (read from
    /proc/net/udp{,6}: every participant binds ports in its domain's block of 250);
    empty where /proc is not there."""
    used = set()
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            with open(table) as f:
                rows = f.read().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            try:
                port = int(row.split()[1].rsplit(":", 1)[1], 16)
            except (IndexError, ValueError):
                continue
            if port >= _DDS_PORT_BASE:
                used.add((port - _DDS_PORT_BASE) // _DDS_DOMAIN_GAIN)
    return used


def free_domain_id(seed: Optional[int] = None) -> int:
    """A ROS domain id no other process here uses now, for a run that must hear only itself
    (tests, the demo, benchmarks): a pid-derived or random one alone collides now and then
    with another run on the same machine, and two runs on one domain hear each other's
    commands. The search starts at a place given by ``seed`` (default: this pid), so runs
    starting at the same moment, before either has bound its ports, still differ."""
    used = domains_in_use()
    start = (os.getpid() if seed is None else int(seed)) % len(SAFE_DOMAIN_IDS)
    for k in range(len(SAFE_DOMAIN_IDS)):
        d = SAFE_DOMAIN_IDS[(start + k) % len(SAFE_DOMAIN_IDS)]
        if d not in used:
            return d
    return SAFE_DOMAIN_IDS[start]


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
            # Hung: ask for its threads' stacks first (the nodes register SIGUSR1 with
            # faulthandler), so that its log says where, then kill it.
            self._log.write(f"\n[processes] {self.name} did not exit within {timeout} s: SIGUSR1 (stacks), then SIGKILL\n")
            self._log.flush()
            self.proc.send_signal(signal.SIGUSR1)
            try:
                self.proc.wait(timeout=1.0)
            except subprocess.TimeoutExpired:
                pass
            if self.proc.poll() is None:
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
