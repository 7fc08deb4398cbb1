"""One writer per run directory: the lock a learner or serial trainer holds on ``runs/<run>/``.

Two learners started with the same ``--run-id`` used to both run and both
write ``runs/<id>/`` (checkpoints, eval.jsonl, replay marks), each undoing the
other. The writer now holds an exclusive ``flock`` on ``runs/<run>/.lock`` for
its whole life; the file names the holder, so the second is refused with one
line that says who has the run. The kernel drops a flock when its process
dies, kill -9 included, so a crashed run never leaves a stale lock behind: the
file may stay, but nobody holds it and the next writer takes it at once.

A writer that leaves normally deletes ``.lock`` while it still holds it, so a
finished run's directory holds only what the run wrote. Deleting a locked file
is the classic flock race (a second process that opened the old file before the
unlink would lock an inode nobody else sees, while a third creates and locks a
new one), so taking the lock checks, after the flock, that the path still names
the file it locked, and starts over when it does not.

    with RunLock(paths.root, "learner"):
        ...  # the only process writing runs/<run>/
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import socket
import time
from pathlib import Path
from types import TracebackType

from scenaug.common.errors import RunDirError

log = logging.getLogger(__name__)

LOCK_NAME = ".lock"


class RunInUse(RunDirError):
    """Another live process holds the run directory."""


def _same_file(fd: int, path: Path) -> bool:
    """Whether ``path`` still names the file open as ``fd`` (not unlinked or replaced meanwhile)."""
    try:
        on_disk = os.stat(path)
    except FileNotFoundError:
        return False
    held = os.fstat(fd)
    return (on_disk.st_dev, on_disk.st_ino) == (held.st_dev, held.st_ino)


class RunLock:
    """An exclusive, non-blocking flock on ``<root>/.lock``, released on exit or death;
    the file is deleted on a normal exit."""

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

    def _lock_once(self) -> int | None:
        """The locked fd of the file ``self.path`` names now; None when that file went away
        between the open and the flock (its holder deleted it on leaving: try again)."""
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise RunInUse(
                f"run directory {self.path.parent} is in use: {self._holder()} holds {self.path}; "
                "stop that run first, or choose another --run-id"
            ) from None
        if _same_file(fd, self.path):
            return fd
        os.close(fd)  # also drops the flock on the orphaned file
        return None

    def __enter__(self) -> RunLock:
        fd = self._lock_once()
        while fd is None:  # the file was deleted under us: the next open makes or finds the new one
            fd = self._lock_once()
        record = {"role": self.role, "pid": os.getpid(), "host": socket.gethostname(), "since": time.time()}
        os.ftruncate(fd, 0)
        os.write(fd, json.dumps(record).encode())
        self._fd = fd
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self._fd is not None:
            if _same_file(self._fd, self.path):  # delete it while it is still held (see the module doc)
                try:
                    self.path.unlink(missing_ok=True)
                except OSError as exc:  # a run directory turned read-only (or gone): a stale .lock is harmless
                    log.info("left %s in place: %s", self.path, exc.strerror or exc)
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None
