"""Process lifecycle shared by every role: stop signals and exit statuses.

Each entry point calls :func:`install_stop_handlers` once; SIGINT and SIGTERM
then set one :class:`threading.Event` that every loop checks, so shutdown runs
in order (stop producing, flush, undeclare, close) instead of dying mid-write.
A second signal exits at once for a user who really wants out.
"""

from __future__ import annotations

import enum
import logging
import os
import signal
import threading
from types import FrameType

log = logging.getLogger(__name__)


class Status(enum.IntEnum):
    """Exit status of a role's ``run()``; also its process exit code."""

    SUCCESS = 0
    FAILURE = 1
    INTERRUPTED = 130


def install_stop_handlers(stop: threading.Event | None = None) -> threading.Event:
    """Route SIGINT/SIGTERM to ``stop``; a second signal exits immediately."""
    event = stop or threading.Event()

    def handler(signum: int, _frame: FrameType | None) -> None:
        if event.is_set():
            log.warning("second %s: exiting now", signal.Signals(signum).name)
            os._exit(int(Status.INTERRUPTED))
        log.info("%s received: stopping", signal.Signals(signum).name)
        event.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return event


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """Ask Linux to send ``sig`` when our parent exits (no orphans even if the
    launcher is SIGKILLed). A no-op where prctl is unavailable."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, int(sig), 0, 0, 0)
    except OSError:  # pragma: no cover - non-Linux
        pass
