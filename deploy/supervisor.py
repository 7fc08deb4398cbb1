"""Child-process supervision for `scenaug launch`.

The launcher only supervises: it starts each role as a child process, restarts
crashed actors with exponential backoff, and on Ctrl-C or SIGTERM stops every
child within a bounded time. Children run in their own session (so the
terminal's Ctrl-C reaches only the launcher, which then stops them in order)
and carry PR_SET_PDEATHSIG, so even a SIGKILLed launcher leaves no orphans.

    sup = Supervisor(log_dir)
    sup.add(ChildSpec("learner", argv, restart=False))
    sup.start_all()
    while sup.poll() is None: ...
    sup.stop()
"""

from __future__ import annotations

import functools
import logging
import os
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from scenaug.common.lifecycle import Status, die_with_parent

log = logging.getLogger(__name__)


@dataclass
class ChildSpec:
    name: str
    argv: list[str]
    restart: bool = False
    """Restart on a failed exit (non-zero code, a signal) while the run goes on (actors).
    Exit code 0 means the learner told the child to stop: it is not restarted."""
    essential: bool = False
    """The run ends when this child exits (the learner)."""


@dataclass
class _Child:
    spec: ChildSpec
    proc: subprocess.Popen[bytes] | None = None
    log_file: IO[bytes] | None = None
    restarts: int = 0
    """Total restarts (reported in launch.json)."""
    backoff_level: int = 0
    """Consecutive quick failures: the exponent of the restart delay."""
    finished: bool = False
    next_start: float = 0.0
    started_at: float = 0.0
    exit_codes: list[int] = field(default_factory=list)




class Supervisor:
    """Start, watch, restart and stop child processes."""

    def __init__(
        self,
        log_dir: Path,
        backoff_s: float = 0.5,
        max_backoff_s: float = 15.0,
        env: dict[str, str] | None = None,
    ) -> None:
        self.log_dir = log_dir
        self.backoff_s = backoff_s
        self.max_backoff_s = max_backoff_s
        self.env = {**os.environ, **(env or {})}
        self._children: dict[str, _Child] = {}
        self._stopped = False

    def add(self, spec: ChildSpec) -> None:
        self._children[spec.name] = _Child(spec)

    def _start(self, child: _Child) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        if child.log_file is None:
            child.log_file = open(self.log_dir / f"{child.spec.name}.log", "ab", buffering=0)
        child.proc = subprocess.Popen(
            child.spec.argv,
            stdin=subprocess.DEVNULL,
            stdout=child.log_file,
            stderr=subprocess.STDOUT,
            env=self.env,
            start_new_session=True,
            preexec_fn=functools.partial(die_with_parent, os.getpid(), signal.SIGTERM),
        )
        child.started_at = time.monotonic()
        log.info("started %s (pid %d)", child.spec.name, child.proc.pid)

    def start_all(self) -> None:
        for child in self._children.values():
            self._start(child)

    def pid(self, name: str) -> int | None:
        proc = self._children[name].proc
        return proc.pid if proc is not None and proc.poll() is None else None

    def alive(self) -> dict[str, bool]:
        return {n: c.proc is not None and c.proc.poll() is None for n, c in self._children.items()}

    def restarts(self) -> dict[str, int]:
        return {n: c.restarts for n, c in self._children.items()}

    def poll(self) -> int | None:
        """Restart what should be restarted; return an essential child's exit
        code once it has exited, else None."""
        now = time.monotonic()
        for child in self._children.values():
            proc = child.proc
            if child.finished:
                continue
            if proc is None:
                if now >= child.next_start and not self._stopped:
                    self._start(child)
                continue
            code = proc.poll()
            if code is None:
                continue
            child.exit_codes.append(code)
            if child.spec.essential:
                return code
            if code == Status.USER_ERROR:
                # A config or input error (the CLI's exit 2) does not go away on a restart.
                child.finished = True
                log.error("%s exited with %d (a config or input error; see its log): not restarted", child.spec.name, code)
            elif child.spec.restart and not self._stopped and code != 0:
                # A child that ran for a while earns a fresh backoff.
                if now - child.started_at > 30.0:
                    child.backoff_level = 0
                delay = min(self.max_backoff_s, self.backoff_s * 2 ** min(child.backoff_level, 10))
                child.backoff_level += 1
                child.restarts += 1
                child.next_start = now + delay
                log.warning("%s exited with %d; restarting in %.1fs", child.spec.name, code, delay)
                child.proc = None
            else:
                child.finished = True
                log.info("%s exited with %d", child.spec.name, code)
        return None

    def stop(self, timeout_s: float = 4.5) -> dict[str, int | None]:
        """SIGTERM every child, wait, then SIGKILL what is left. Idempotent."""
        self._stopped = True
        procs = {n: c.proc for n, c in self._children.items() if c.proc is not None}
        for proc in procs.values():
            if proc.poll() is None:
                try:
                    proc.send_signal(signal.SIGTERM)
                except ProcessLookupError:  # pragma: no cover - raced with exit
                    pass
        deadline = time.monotonic() + timeout_s
        codes: dict[str, int | None] = {}
        for name, proc in procs.items():
            try:
                codes[name] = proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("%s did not stop in time: killing", name)
                proc.kill()
                codes[name] = proc.wait()
        for child in self._children.values():
            if child.log_file is not None:
                child.log_file.close()
                child.log_file = None
        return codes
