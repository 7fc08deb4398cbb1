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
    for end in sup.stop().values():     # ChildExit: code, how it ended, where its log starts
        if end.failed: ...

An exit the launcher caused is not a failure: a child that stops after its
SIGTERM (0, 130, or killed by SIGTERM itself) was *stopped*, and one still
running when the grace period ends is SIGKILLed and reported as *killed*, for
the launcher to say so in words, not as a failed exit code -9.
"""

from __future__ import annotations

import enum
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
from scenaug.deploy.launch.child_logs import error_lines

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
    expendable: bool = False
    """Killing it on a stop loses nothing (the evaluator: an evaluation cut short is only
    a score not yet reported), so a kill after the grace period is not worth a warning."""


class Ending(enum.StrEnum):
    """How a child's last process ended."""

    EXITED = "exited"
    """On its own, before the launcher asked (0: the learner told it to stop)."""
    STOPPED = "stopped"
    """After the launcher's SIGTERM."""
    KILLED = "killed"
    """SIGKILLed by the launcher: still running when the grace period ended."""


CLEAN_STOP_CODES = frozenset({0, int(Status.INTERRUPTED), -signal.SIGTERM, -signal.SIGINT})
"""Exit codes of a child that obeyed a stop: its own status, or the signal's default action."""


@dataclass(frozen=True)
class ChildExit:
    """The end of one child: its exit code, how it came about, and where in its log
    file (byte offset) the output of that last start begins."""

    name: str
    code: int
    ending: Ending
    log_path: Path
    log_offset: int
    restarts: int
    expendable: bool = False

    @property
    def failed(self) -> bool:
        """A failure is the child's own doing: a kill or stop by the launcher is not."""
        if self.ending is Ending.KILLED:
            return False
        if self.ending is Ending.STOPPED:
            return self.code not in CLEAN_STOP_CODES
        return self.code != 0

    def error_lines(self) -> list[str]:
        """The lines of its log that say why it failed (see :mod:`scenaug.deploy.launch.child_logs`)."""
        return error_lines(self.log_path, self.log_offset)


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
    log_offset: int = 0
    """Size of the log file when the current process started: its output begins there."""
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
        # Unbuffered, so a log shows what a child printed before it died, and the
        # launcher can quote it.
        self.env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        self._children: dict[str, _Child] = {}
        self._stopped = False

    def add(self, spec: ChildSpec) -> None:
        self._children[spec.name] = _Child(spec)

    def _start(self, child: _Child) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        if child.log_file is None:
            child.log_file = open(self.log_path(child.spec.name), "ab", buffering=0)
        child.log_offset = child.log_file.seek(0, os.SEEK_END)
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

    def log_path(self, name: str) -> Path:
        return self.log_dir / f"{name}.log"

    def last_error(self, name: str) -> str:
        """The last error line of the child's current (or last) process, or ''."""
        lines = error_lines(self.log_path(name), self._children[name].log_offset, max_lines=1)
        return lines[-1] if lines else ""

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

    def finished(self) -> dict[str, int]:
        """The children that ended for good (not to be restarted), with their last exit code;
        ``add`` then ``poll`` starts a child later, so a caller can run a queue of them."""
        return {n: c.exit_codes[-1] for n, c in self._children.items() if c.finished and c.exit_codes}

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
                log.error("%s exited with %d (a config or input error): not restarted: %s",
                          child.spec.name, code, self.last_error(child.spec.name))  # fmt: skip
            elif child.spec.restart and not self._stopped and code != 0:
                # A child that ran for a while earns a fresh backoff.
                if now - child.started_at > 30.0:
                    child.backoff_level = 0
                delay = min(self.max_backoff_s, self.backoff_s * 2 ** min(child.backoff_level, 10))
                child.backoff_level += 1
                child.restarts += 1
                child.next_start = now + delay
                log.warning("%s exited with %d; restarting in %.1fs; its last error: %s",
                            child.spec.name, code, delay, self.last_error(child.spec.name) or "-")  # fmt: skip
                child.proc = None
            else:
                child.finished = True
                log.info("%s exited with %d", child.spec.name, code)
        return None

    def stop(self, timeout_s: float = 4.5) -> dict[str, ChildExit]:
        """SIGTERM every child at once, wait until ``timeout_s``, then SIGKILL what is left.

        All at once, not in order: each role stops on its own (the learner drains and
        checkpoints, actors flush, the evaluator leaves), so a sequence would only add
        the grace periods up. Idempotent. A child waiting to be restarted is reported
        with its last exit code.
        """
        self._stopped = True
        signalled: set[str] = set()
        for name, child in self._children.items():
            if child.proc is not None and child.proc.poll() is None:
                try:
                    child.proc.send_signal(signal.SIGTERM)
                    signalled.add(name)
                except ProcessLookupError:  # pragma: no cover - raced with exit
                    pass
        deadline = time.monotonic() + timeout_s
        ends: dict[str, ChildExit] = {}
        for name, child in self._children.items():
            ending = Ending.STOPPED if name in signalled else Ending.EXITED
            if child.proc is None:
                if child.exit_codes:
                    ends[name] = self._exit(child, child.exit_codes[-1], Ending.EXITED)
                continue
            try:
                code = child.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                ending = Ending.KILLED
                how = log.info if child.spec.expendable else log.warning
                how("%s did not stop within %.1f s: killing it", name, timeout_s)
                child.proc.kill()
                code = child.proc.wait()
            ends[name] = self._exit(child, code, ending)
        for child in self._children.values():
            if child.log_file is not None:
                child.log_file.close()
                child.log_file = None
        return ends

    def _exit(self, child: _Child, code: int, ending: Ending) -> ChildExit:
        name = child.spec.name
        return ChildExit(name, code, ending, self.log_path(name), child.log_offset, child.restarts, child.spec.expendable)
