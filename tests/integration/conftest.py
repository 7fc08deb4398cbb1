"""Helpers for integration tests: real processes, real zenoh on loopback, bounded time.

    port = free_port()
    with Processes() as procs:                      # kills every process group it started
        learner = procs.start("learner", ["learner", "--listen", loopback(port), ...], log_dir)
        with StatsProbe(loopback(port), run_id) as probe:   # a zenoh client in the test
            probe.wait_for(lambda: probe.latest("learner", "learner").get("learner/updates", 0) > 0, 60)

Every wait is a poll with a deadline (never a fixed sleep); every process runs in its own
process group and is SIGKILLed, group and descendants, when the ``Processes`` closes.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Self, TypeVar

import psutil
from scenaug.common.monitor.stats_history import StatsHistory
from scenaug.common.wire.topics import Topics

T = TypeVar("T")
CLI = [sys.executable, "-m", "scenaug.deploy.cli"]
"""The ``scenaug`` console script, run by the interpreter that runs the tests."""
SMALL_NETS = ["--set", "network.hidden_units=16", "--set", "sac.batch_size=32"]
"""Networks too small to learn anything, for the fleets that test the runtime (credit, exactly
once, crashes, identities) and not learning: a learner's update is most of a fleet's CPU, and
these make it 3x cheaper (1.6 ms against 4.5 ms per update, one thread), so a budget is spent
sooner. The limiter counts updates per inserted row, whatever the batch size."""


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago (bind port 0, read it, release it)."""
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def loopback(port: int, host: str = "127.0.0.1") -> str:
    return f"tcp/{host}:{port}"


def wait_for(
    predicate: Callable[[], T],
    timeout_s: float,
    what: str = "condition",
    interval_s: float = 0.05,
) -> T:
    """Poll ``predicate`` until it returns something truthy; raise AssertionError at the deadline."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(
                f"timed out after {timeout_s:.0f} s waiting for {what}"
            )
        time.sleep(interval_s)


def read_json(path: Path) -> Any:
    """The JSON in ``path``, or None while it is missing or half written."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def pid_running(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie."""
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


class Proc:
    """One CLI child in its own process group, its output in a log file."""

    def __init__(
        self,
        name: str,
        argv: list[str],
        log_path: Path,
        prefix: list[str] | None = None,
    ) -> None:
        self.name, self.log_path = name, log_path
        log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(log_path, "ab", buffering=0)  # noqa: SIM115 - closed in kill()
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.popen = subprocess.Popen(
            [*(prefix or []), *CLI, *argv],
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env=env,
        )
        self.pid = self.popen.pid
        self.adopted: set[int] = set()
        """Further pids to kill at cleanup (e.g. the launcher's children, which live in their own sessions)."""

    def output(self) -> str:
        return self.log_path.read_text(errors="replace")

    def running(self) -> bool:
        return self.popen.poll() is None

    def send(self, sig: int) -> None:
        if self.running():
            os.kill(self.pid, sig)

    def wait(self, timeout_s: float) -> int:
        return self.popen.wait(timeout=timeout_s)

    def kill(self) -> None:
        """SIGKILL the group, every descendant and every adopted pid; reap."""
        pids = set(self.adopted)
        try:
            pids |= {p.pid for p in psutil.Process(self.pid).children(recursive=True)}
        except psutil.NoSuchProcess:
            pass
        try:
            os.killpg(self.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        try:
            self.popen.wait(timeout=10)
        except subprocess.TimeoutExpired:  # pragma: no cover - unkillable child
            pass
        self._log.close()


class Processes:
    """Starts CLI children and kills all of them (groups and descendants) on close."""

    def __init__(self) -> None:
        self.procs: list[Proc] = []

    def start(
        self, name: str, argv: list[str], log_dir: Path, prefix: list[str] | None = None
    ) -> Proc:
        proc = Proc(name, argv, log_dir / f"{name}-{len(self.procs)}.log", prefix)
        self.procs.append(proc)
        return proc

    def close(self) -> None:
        for proc in reversed(self.procs):
            proc.kill()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


class StatsProbe(StatsHistory):
    """A zenoh client that records every ``stats/<role>/<id>`` message of a run, with
    wall-clock arrival times (compared with kill times in the tests).

    It also serves as the test's raw publisher (``publish``) for injected payloads.
    """

    def __init__(self, endpoint: str, run_id: str, connect_timeout_s: float = 60.0) -> None:
        from scenaug.common.transport.zenoh import ZenohTransport

        super().__init__(clock=time.time)
        self.topics = Topics(run_id)
        self.transport = ZenohTransport.open("client", connect=[endpoint], connect_timeout_s=connect_timeout_s)
        self.transport.subscribe(self.topics.all_stats, self.on_stats)

    def learner(self, since: float = 0.0) -> dict[str, Any]:
        return self.latest("learner", "learner", since)

    def publish(self, key: str, payload: bytes) -> None:
        self.transport.publish(key, payload)

    def close(self) -> None:
        self.transport.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
