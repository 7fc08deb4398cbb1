"""bench/chaos.py's fleet: a learner, actors and an evaluator as a user starts them, and their stats.

Every role is the real ``scenaug`` CLI in its own process group (a SIGKILL of the group
takes the process and nothing else); a restart runs the same command again, the
learner's with ``--resume``. A zenoh client beside them records every stats message
and the evaluator's liveliness, so that the bench can wait on events, never on sleeps::

    fleet = ChaosFleet(run_dir, "chaos", common_argv, actor_ids=("a0", "a1"), budget=10**9)
    fleet.start_all()
    fleet.wait(fleet.whole, 120, "the fleet")   # every process streaming (stats, liveliness)
    fleet.kill("a0"); fleet.restart("a0")       # SIGKILL, then the same command again
    fleet.kill_in_checkpoint()                  # SIGKILL the learner between temp file and rename
    fleet.incarnations("a0")                    # every incarnation a0 has had, in order
    fleet.close()                               # SIGKILL whatever is left, close the client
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
from typing import Any, TypeVar

from chaos_checks import digest
from scenaug.common.errors import CheckpointError
from scenaug.common.monitor.stats_history import StatsHistory
from scenaug.common.transport.zenoh import ZenohTransport
from scenaug.common.wire.topics import Topics
from scenaug.common.checkpoint import HOLD_ENV, load_checkpoint

T = TypeVar("T")
CLI = [sys.executable, "-m", "scenaug.deploy.cli"]
LEARNER, EVALUATOR = "learner", "evaluator"
STARTUP_S = 1.0
"""No role says anything within a second of its start (its imports alone take longer), so a
message that arrives earlier is its killed predecessor's, delivered late."""


def free_endpoint() -> str:
    """A loopback endpoint on a TCP port that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


class Child:
    """One role's process, restarted with the same command; its output appended to one log."""

    def __init__(self, name: str, argv: list[str], log_path: Path, env: dict[str, str]) -> None:
        self.name, self.argv, self.log_path, self.env = name, argv, log_path, env
        self.popen: subprocess.Popen[bytes] | None = None
        self.starts = 0
        self.started_at = 0.0
        """time.time() of the current process's start."""

    @property
    def since(self) -> float:
        """Messages from the current process arrive after this (see :data:`STARTUP_S`)."""
        return self.started_at + STARTUP_S

    def start(self, extra: list[str] | None = None) -> None:
        with open(self.log_path, "ab") as log:  # the child keeps its own copy of the descriptor
            log.write(f"\n===== start {self.starts} of {self.name} =====\n".encode())
            log.flush()
            self.popen = subprocess.Popen(
                [*CLI, *self.argv, *(extra or [])], stdin=subprocess.DEVNULL, stdout=log,
                stderr=subprocess.STDOUT, start_new_session=True, env={**os.environ, **self.env},
            )  # fmt: skip
        self.starts += 1
        self.started_at = time.time()

    @property
    def pid(self) -> int:
        assert self.popen is not None
        return self.popen.pid

    def running(self) -> bool:
        return self.popen is not None and self.popen.poll() is None

    def kill(self) -> int | None:
        """SIGKILL the process group and reap it; its exit code (None if never started)."""
        if self.popen is None:
            return None
        try:
            os.killpg(self.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        return self.popen.wait(timeout=30)

    def wait(self, timeout_s: float) -> int:
        assert self.popen is not None
        return self.popen.wait(timeout=timeout_s)

    def current_log(self) -> str:
        """The output of the current process (its log after the last start line)."""
        return self.log_path.read_text(errors="replace").rsplit("===== start", 1)[-1]

    def log_tail(self, chars: int = 2500) -> str:
        return self.log_path.read_text(errors="replace")[-chars:]


class FleetFeed(StatsHistory):
    """Every stats message of the run (wall-clock arrival times) and the evaluator's liveliness."""

    def __init__(self, endpoint: str, run_id: str) -> None:
        super().__init__(clock=time.time)
        topics = Topics(run_id)
        self.evaluator_joins: list[float] = []
        self.transport = ZenohTransport.open("client", connect=[endpoint], connect_timeout_s=120)
        self.transport.subscribe(topics.all_stats, self.on_stats)
        self.transport.watch_liveliness(topics.all_alive(EVALUATOR), self._joined, lambda _k: None)

    def _joined(self, _key: str) -> None:
        with self.changed:
            self.evaluator_joins.append(time.time())
            self.changed.notify_all()

    def close(self) -> None:
        self.transport.close()


class ChaosFleet:
    """The run's processes (see the module docstring)."""

    def __init__(
        self, run_dir: Path, run_id: str, common: list[str], actor_ids: tuple[str, ...], budget: int,
    ) -> None:  # fmt: skip
        self.run_dir, self.run_id, self.actor_ids = run_dir, run_id, actor_ids
        self.root = run_dir / run_id
        self.endpoint = free_endpoint()
        self.arm = run_dir / "hold-checkpoint"
        """Written to make the learner stop inside its next checkpoint.pt write (learner/checkpoint.py)."""
        logs = run_dir / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        base = [*common, "--run-dir", str(run_dir), "--run-id", run_id]
        learner = ["learner", "--listen", self.endpoint, "--steps", str(budget), *base]
        self.children = {LEARNER: Child(LEARNER, learner, logs / "learner.log", {HOLD_ENV: str(self.arm)})}
        for a in actor_ids:
            self.children[a] = Child(a, ["actor", "--connect", self.endpoint, "--actor-id", a, *base], logs / f"{a}.log", {})
        self.children[EVALUATOR] = Child(EVALUATOR, ["evaluator", "--connect", self.endpoint, *base],
                                         logs / "evaluator.log", {})  # fmt: skip
        self.feed: FleetFeed | None = None

    # ---- processes -------------------------------------------------------
    def start_all(self) -> None:
        for child in self.children.values():
            child.start()
        self.feed = FleetFeed(self.endpoint, self.run_id)

    def kill(self, name: str) -> None:
        self.children[name].kill()

    def restart(self, name: str, steps: int | None = None) -> None:
        """The same command again; the learner's with ``--resume`` (and ``--steps`` if given)."""
        extra = ["--resume"] if name == LEARNER else []
        if steps is not None:
            extra += ["--steps", str(steps)]
        self.children[name].start(extra)

    def kill_in_checkpoint(self) -> tuple[str, list[str]]:
        """SIGKILL the learner inside a checkpoint.pt write: arm the hold (learner/checkpoint.py),
        wait until the learner has stopped itself between the temp file and the rename, kill it.
        Returns what happened, and the problems: the temp file missing or not loading (the kill
        was not between the write and the rename), checkpoint.pt not the one before."""
        held = self.arm.with_name(self.arm.name + ".held")
        held.unlink(missing_ok=True)
        self.arm.write_text("checkpoint.pt")
        t = time.monotonic()
        self.wait(held.exists, 180, "the learner held inside a checkpoint write")
        info = json.loads(held.read_text())
        target, temp = Path(info["target"]), Path(info["temp"])
        before = digest(target) if target.exists() else None  # the learner is stopped: nothing moves
        self.kill(LEARNER)
        problems = []
        try:
            load_checkpoint(temp)
        except CheckpointError as err:
            problems.append(f"the held temp file after the kill: {err}")
        if before is None or digest(target) != before:
            problems.append("checkpoint.pt changed or vanished although the rename never ran")
        return f"held in a write {time.monotonic() - t:.1f} s after arming, killed: {temp.name} left", problems

    def died(self) -> list[str]:
        """Processes that ended although the bench did not kill them."""
        return [n for n, c in self.children.items() if not c.running()]

    # ---- what the feed says ----------------------------------------------
    @property
    def stats(self) -> FleetFeed:
        assert self.feed is not None
        return self.feed

    def learner(self, since: float = 0.0) -> dict[str, Any]:
        return self.stats.latest("learner", "learner", since)

    def incarnations(self, actor_id: str) -> list[str]:
        """The incarnations of ``actor_id`` its stats named, oldest first."""
        seen: list[str] = []
        for m in self.stats.metrics("actor", actor_id):
            inc = str(m.get("actor/incarnation", ""))
            if inc and inc not in seen:
                seen.append(inc)
        return seen

    def sent(self, actor_id: str, incarnation: str) -> int:
        """The highest ``actor/sent`` that incarnation reported."""
        values = [int(m["actor/sent"]) for m in self.stats.metrics("actor", actor_id)
                  if m.get("actor/incarnation") == incarnation]  # fmt: skip
        return max(values, default=0)

    def current(self, actor_id: str) -> str | None:
        """The running process's incarnation, once its stats have arrived."""
        since = self.children[actor_id].since
        latest = self.stats.latest("actor", actor_id, since)
        return str(latest["actor/incarnation"]) if latest else None

    def whole(self) -> bool:
        """Every process runs and is heard from since its start: the learner's stats, each
        actor's stats with transitions sent, the evaluator's liveliness token."""
        learner = self.learner(self.children[LEARNER].since)
        actors = all(self.stats.latest("actor", a, self.children[a].since).get("actor/sent", 0) > 0
                     for a in self.actor_ids)  # fmt: skip
        evaluator = any(t >= self.children[EVALUATOR].since for t in self.stats.evaluator_joins)
        return bool(learner) and actors and evaluator and all(c.running() for c in self.children.values())

    def wait(self, predicate: Callable[[], T], timeout_s: float, what: str) -> T:
        """Re-check ``predicate`` as stats arrive; RuntimeError as soon as a process has ended
        on its own (none should while the rounds run), TimeoutError at the deadline."""

        def checked() -> T:
            if dead := self.died():
                raise RuntimeError(f"{', '.join(dead)} ended on its own while waiting for {what}")
            return predicate()

        return self.stats.wait_for(checked, timeout_s, what)

    def close(self) -> None:
        if self.feed is not None:
            self.feed.close()
        for child in self.children.values():
            child.kill()
