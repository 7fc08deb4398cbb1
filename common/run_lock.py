"""One writer per run directory: the lock a learner or serial trainer holds on ``runs/<run>/``.

Two learners started with the same ``--run-id`` used to both run and both
write ``runs/<id>/`` (checkpoints, eval.jsonl, replay marks), each undoing the
other. The writer now holds an exclusive ``flock`` on ``runs/<run>/.lock`` for
its whole life; the file names the holder, so the second is refused with one
line that says who has the run. The kernel drops a flock when its process
dies, kill -9 included, so a crashed run never leaves a stale lock behind.

    with RunLock(paths.root, "learner"):
        ...  # the only process writing runs/<run>/
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from pathlib import Path
from types import TracebackType

from scenaug.common.errors import RunDirError

LOCK_NAME = ".lock"


class RunInUse(RunDirError):
    """Another live process holds the run directory."""


class RunLock:
    """An exclusive, non-blocking flock on ``<root>/.lock``, released on exit or death."""

    def __init__(self, root: Path, role: str) -> None:
        self.path = Path(root) / LOCK_NAME
        self.role = role
        self._fd: int | None = None

    def _holder(self) -> str:
        try:
            who = json.loads(self.path.read_text())
            return f"{who['role']} pid {who['pid']} on {who['host']}"
        except (OSError, ValueError, KeyError, TypeError):
            return "another process"

    def __enter__(self) -> RunLock:
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise RunInUse(
                f"run directory {self.path.parent} is in use: {self._holder()} holds {self.path}; "
                "stop that run first, or choose another --run-id"
            ) from None
        record = {"role": self.role, "pid": os.getpid(), "host": socket.gethostname(), "since": time.time()}
        os.ftruncate(fd, 0)
        os.write(fd, json.dumps(record).encode())
        self._fd = fd
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None
