"""Helpers of the robot tests: CLI processes on loopback zenoh, a fake robot, the test policy.

Every wait polls with a deadline; every process runs in its own group and is
SIGKILLed (group and descendants) when the ``Procs`` closes, so nothing outlives a test.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Self, TypeVar

import psutil

T = TypeVar("T")
DATA = Path(__file__).resolve().parents[1] / "data"
CHECKPOINT = DATA / "env3_sac_sr.pt"
"""A small SAC policy made by `scenaug train` (see tests/deploy/data/README.md)."""
START = (1.0, 1.2, 0.0)
GOAL = (2.5, 1.2)
"""A start pose (env3/task1's) and a goal 1.5 m ahead that the shipped policy reaches."""
NO_TORCH = (
    "import sys\n"
    "for m in ('torch', 'pymunk', 'gymnasium', 'rerun', 'msgpack'): sys.modules[m] = None\n"
    "from scenaug.deploy.cli import console\n"
    "console()\n"
)
"""Runs the CLI with torch, pymunk, gymnasium, rerun and msgpack unimportable: the robot install
(through ``console``, the ``scenaug`` script's entry point, as a robot runs it)."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def loopback(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def wait_for(predicate: Callable[[], T], timeout_s: float, what: str, interval_s: float = 0.05) -> T:
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        time.sleep(interval_s)


class Proc:
    """One ``scenaug`` child, output in a log file."""

    def __init__(self, argv: list[str], log_path: Path, robot_install: bool = False) -> None:
        self.log_path = log_path
        self._log = open(log_path, "ab", buffering=0)  # noqa: SIM115 - closed in kill()
        cmd = [sys.executable, "-c", NO_TORCH] if robot_install else [sys.executable, "-m", "scenaug.deploy.cli"]
        self.popen = subprocess.Popen(
            [*cmd, *argv], stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT,
            start_new_session=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )

    def output(self) -> str:
        return self.log_path.read_text(errors="replace")

    def wait_output(self, text: str, timeout_s: float) -> str:
        return wait_for(lambda: text in self.output() and self.output(), timeout_s, f"{text!r} in {self.log_path.name}")

    def interrupt(self, timeout_s: float = 20.0) -> int:
        self.popen.send_signal(signal.SIGINT)
        return self.popen.wait(timeout=timeout_s)

    def kill(self) -> None:
        try:
            pids = {p.pid for p in psutil.Process(self.popen.pid).children(recursive=True)}
        except psutil.NoSuchProcess:
            pids = set()
        try:
            os.killpg(self.popen.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        self.popen.wait(timeout=10)
        self._log.close()


class Procs:
    def __init__(self, log_dir: Path) -> None:
        self.log_dir, self.procs = log_dir, []  # type: ignore[var-annotated]

    def start(self, name: str, argv: list[str], robot_install: bool = False) -> Proc:
        proc = Proc(argv, self.log_dir / f"{name}.log", robot_install)
        self.procs.append(proc)
        return proc

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc: object) -> None:
        for proc in reversed(self.procs):
            proc.kill()
